"""The house rules a reader relies on, checked on the source (docs/architecture.md, "Stages"):
no import cycle between modules, no private name imported across modules, imports at the top of
the module unless a ``# deferred:`` comment gives the reason, no harness function over 80 lines or
module over 600, and every repository file a doc or docstring cites exists.
(The stage contracts themselves are import-linter's, in pyproject.toml: ``make lint``.)"""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("harness", "ssct", "scenes")
MAX_FUNCTION_LINES = 80
MAX_MODULE_LINES = 600


def _sources(*packages):
    for pkg in packages:
        yield from sorted((ROOT / pkg).rglob("*.py"))


def _strongly_connected(graph, modules):
    """Tarjan's algorithm over the module graph: the components with more than one module."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in modules:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for m in sorted(modules):
        if m not in index:
            visit(m)
    return out


def test_no_import_cycles():
    graph = grimp.build_graph(*PACKAGES)
    modules = {m for m in graph.modules if m.split(".")[0] in PACKAGES}
    # a package's __init__ importing its own submodules is not a cycle a reader meets
    cycles = [
        c
        for c in _strongly_connected(graph, modules)
        if not any(a != b and b.startswith(a + ".") for a in c for b in c)
    ]
    assert not cycles, f"import cycles: {cycles}"


def test_no_private_name_is_imported_across_modules():
    bad = []
    for path in _sources(*PACKAGES, "tests"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        bad.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.module}.{a.name}")
    assert not bad, "private names imported across modules:\n" + "\n".join(bad)


# "# deferred: <the reason>": start-up time, an optional dependency, an import cycle (with which module).
_DEFERRED = re.compile(r"# deferred: \S")


def _inner_imports(tree):
    """The import statements inside a function or class body (a module-level ``if``, ``try`` or
    ``with``, ``if TYPE_CHECKING:`` among them, is the module's top)."""
    scopes = (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)

    def walk(node, inner):
        for child in ast.iter_child_nodes(node):
            if inner and isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child
            yield from walk(child, inner or isinstance(child, scopes))

    yield from walk(tree, False)


def _comments(text):
    """Line number -> (the comment on it, whether the line holds nothing else)."""
    out = {}
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type == tokenize.COMMENT:
            out[tok.start[0]] = (tok.string, not tok.line[: tok.start[1]].strip())
    return out


def test_imports_sit_at_the_top_unless_a_comment_says_why_not():
    """An import inside a function is deferred on purpose (start-up time, an optional dependency,
    an import cycle) and says so: ``# deferred: <the reason>`` on its own line or on a comment
    line just above it."""
    bad = []
    for path in _sources(*PACKAGES):
        text = path.read_text()
        comments = _comments(text)
        for node in _inner_imports(ast.parse(text)):
            own = [comments.get(n, ("", False))[0] for n in range(node.lineno, node.end_lineno + 1)]
            above, alone = comments.get(node.lineno - 1, ("", False))
            if not any(_DEFERRED.match(c) for c in own) and not (alone and _DEFERRED.match(above)):
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not bad, (
        "imports inside a function without a '# deferred: <reason>' comment (move them to the top, "
        "or say why they wait):\n" + "\n".join(bad)
    )


def test_functions_and_modules_stay_small():
    long_functions, long_modules = [], []
    for path in _sources("harness"):
        text = path.read_text()
        if text.count("\n") > MAX_MODULE_LINES:
            long_modules.append(f"{path.relative_to(ROOT)} ({text.count(chr(10))} lines)")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long_functions.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({n} lines)")
    assert not long_modules, f"modules over {MAX_MODULE_LINES} lines: {long_modules}"
    assert not long_functions, f"functions over {MAX_FUNCTION_LINES} lines: {long_functions}"


# A repository path as docs and docstrings cite it: a known top-level folder, then path parts,
# ending in a file name with an extension or a folder's slash.
_TOP = r"(?:docs|harness|ssct|scenes|tests|scripts|examples|references|reports|\.ci)"
_CITED = re.compile(rf"(?<![\w./-]){_TOP}/[\w./-]*[\w]")


def _cited_paths(text: str):
    for m in _CITED.finditer(text):
        p = m.group(0).rstrip(".")
        if any(c in p for c in "*{<"):
            continue
        yield p


def _doc_texts():
    for path in sorted(ROOT.glob("*.md")) + sorted((ROOT / "docs").glob("*.md")):
        yield path, path.read_text()
    for path in _sources(*PACKAGES, "tests", "scripts", "examples"):
        tree = ast.parse(path.read_text())
        docs = [
            ast.get_docstring(n)
            for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
        ]
        comments = [line for line in path.read_text().splitlines() if line.lstrip().startswith("#")]
        yield path, "\n".join([d for d in docs if d] + comments)


# Outputs the tools write (not in a clean checkout) may be cited as what a command produces.
_GENERATED = ("reports/", "references/cache")


# Sources outside the repository that a reader cannot open from it.
_OUTSIDE = re.compile(r"\bDESIGN\.md\b|(?<![\w/])notes/[\w.-]+|\bpitfall \d+")


@pytest.mark.parametrize("path,text", [pytest.param(p, t, id=str(p.relative_to(ROOT))) for p, t in _doc_texts()])
def test_cited_files_exist(path, text):
    missing = sorted({p for p in _cited_paths(text) if not p.startswith(_GENERATED) and not (ROOT / p).exists()})
    missing += sorted(set(_OUTSIDE.findall(text)))
    assert not missing, f"{path.relative_to(ROOT)} cites files that are not in this repository: {missing}"


# A reference page or a docstring states what is true now; how it got there is CHANGELOG.md's.
_HISTORY = re.compile(
    r"\bissues? #?\d+|\(#\d+\)|\b(?:first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth) round\b",
    re.IGNORECASE,
)
# The history itself.
_HISTORY_PAGES = ("CHANGELOG.md",)


@pytest.mark.parametrize(
    "path,text",
    [
        pytest.param(p, t, id=str(p.relative_to(ROOT)))
        for p, t in _doc_texts()
        if str(p.relative_to(ROOT)) not in _HISTORY_PAGES
    ],
)
def test_no_doc_gives_an_issue_or_a_round_as_its_reason(path, text):
    """Citing upstream code by its commit (the authors' shaders, FidelityFX) is a source and
    stays; this project's issue numbers and work rounds are not reasons a reader can check."""
    found = sorted({m.group(0) for m in _HISTORY.finditer(text)})
    assert not found, f"{path.relative_to(ROOT)} cites the project's history: {found}"


def _own_commits() -> set:
    """Every commit of this repository (abbreviations are checked against it); empty outside a
    git checkout, where the test has nothing to check."""
    import subprocess

    try:
        out = subprocess.run(
            ["git", "-C", str(ROOT), "rev-list", "--all"], capture_output=True, text=True, timeout=30, check=True
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return set()
    return set(out.split())


_HASH = re.compile(r"(?<![\w/.-])[0-9a-f]{7,40}(?![\w/-])")


def test_no_doc_gives_one_of_this_projects_commits_as_its_reason():
    """A commit of this project is history (CHANGELOG.md's); an upstream commit (ForkENGINE's,
    FidelityFX's) is a source a reader can check, and stays."""
    commits = _own_commits()
    if not commits:
        pytest.skip("not a git checkout")
    found = []
    for path, text in _doc_texts():
        if str(path.relative_to(ROOT)) in _HISTORY_PAGES:
            continue
        hashes = {h for h in _HASH.findall(text) if any(c.startswith(h) for c in commits)}
        found += [f"{path.relative_to(ROOT)}: {h}" for h in sorted(hashes)]
    assert not found, f"these cite the project's own commits: {found}"
