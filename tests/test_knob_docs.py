"""docs/methods.md's knob tables are generated from the settings classes (harness.report.knob_docs):
the page matches them, every knob documents itself, every published value that differs from the
default has a source, and every range or choice a doc shows is the one the class checks. No
kernels run."""

from __future__ import annotations

import dataclasses
import re

import pytest

from harness.report.knob_docs import METHOD_NAMES, PAGE, KnobDocError, main, render_page, render_table, rewrite
from ssct.knob import bounds_text, knob
from ssct.methods import METHODS, PAPER, HitValidation, SSLRSettings
from ssct.presets import PAPER_SOURCES

CLASSES = [HitValidation] + [METHODS[m].settings_cls for m in METHOD_NAMES]
REGENERATE = "python -m harness.report.knob_docs --write"


def test_the_page_is_what_the_settings_classes_write():
    text = PAGE.read_text(encoding="utf-8")
    assert render_page(text) == text, f"docs/methods.md's knob tables differ from ssct/methods.py: run {REGENERATE}"


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_every_knob_has_a_doc(cls):
    undocumented = [f.name for f in dataclasses.fields(cls) if not str(f.metadata.get("doc", "")).strip()]
    assert not undocumented, f"{cls.__name__}: knobs without a doc: {undocumented}"


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_every_published_value_that_differs_has_a_source(name):
    paper, sources = PAPER[name], PAPER_SOURCES[name]
    fields = dataclasses.fields(type(paper))
    assert set(sources) <= {f.name for f in fields}, f"{name}: sources for knobs it lacks"
    missing = [f.name for f in fields if getattr(paper, f.name) != f.default and not sources.get(f.name, "").strip()]
    assert not missing, f"{name}@paper differs from the default without a source (ssct/presets.py): {missing}"


def _bad_values(lo, hi, lo_incl):
    if lo is not None:
        yield lo - 1 if lo_incl else lo
    if hi is not None:
        yield hi + 1


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_the_documented_ranges_and_choices_are_the_ones_checked(name):
    """Every bound and choice a knob declares (the docs' range / choices column) is enforced by
    its class, with the message that prints the same range."""
    cls = METHODS[name].settings_cls
    for f in dataclasses.fields(cls):
        if "bounds" in f.metadata:
            for bad in _bad_values(*f.metadata["bounds"]):
                want = f"{cls.__name__}.{f.name} must be {bounds_text(*f.metadata['bounds'])}, got {bad!r}"
                with pytest.raises(ValueError, match=re.escape(want)):
                    cls(**{f.name: bad})
        if "choices" in f.metadata:
            listed = ", ".join(map(repr, f.metadata["choices"]))
            with pytest.raises(ValueError, match=re.escape(f"{cls.__name__}.{f.name} must be one of {listed}, got")):
                cls(**{f.name: "not-a-choice"})
            for ok in f.metadata["choices"]:
                assert getattr(cls(**{f.name: ok}), f.name) == ok


def _without_doc(cls, knob_name: str):
    """A copy of the settings class ``cls`` whose knob ``knob_name`` lost its doc."""
    fields = []
    for f in dataclasses.fields(cls):
        meta = {k: v for k, v in f.metadata.items() if not (f.name == knob_name and k == "doc")}
        fields.append((f.name, f.type, dataclasses.field(default=f.default, metadata=meta)))
    return dataclasses.make_dataclass(cls.__name__, fields, frozen=True)


def test_a_knob_without_a_doc_or_a_source_cannot_be_written():
    stripped = _without_doc(SSLRSettings, "mask")
    with pytest.raises(KnobDocError, match=r"SSLRSettings\.mask has no doc"):
        render_table("sslr", stripped, stripped(), PAPER_SOURCES["sslr"])

    @dataclasses.dataclass(frozen=True)
    class Plain(HitValidation):
        steps: int = 3  # a plain default, not a knob

    with pytest.raises(KnobDocError, match=r"Plain\.steps has no doc"):
        render_table("plain", Plain, Plain(), {})
    sources = {k: v for k, v in PAPER_SOURCES["sslr"].items() if k != "max_steps"}
    with pytest.raises(KnobDocError, match=r"SSLRSettings\.max_steps: the published preset sets 200"):
        render_table("sslr", SSLRSettings, PAPER["sslr"], sources)
    with pytest.raises(KnobDocError, match="no knob 'max_step'"):
        render_table("sslr", SSLRSettings, PAPER["sslr"], {**PAPER_SOURCES["sslr"], "max_step": "typo"})
    with pytest.raises(ValueError, match="needs a doc"):
        knob(1, " ")


def test_a_new_knob_is_one_line_and_shows_up_in_its_table():
    @dataclasses.dataclass(frozen=True)
    class WithGain(SSLRSettings):
        probe_gain: str = knob("one", "how bright the probe reads", choices=("one", "two"))

    table = render_table("sslr", WithGain, WithGain(), PAPER_SOURCES["sslr"])
    assert "| `probe_gain` | `'one'` | `'one'`, `'two'` | `'one'` |  | how bright the probe reads |" in table


def test_a_stale_table_is_found_and_rewritten(tmp_path, capsys):
    text = PAGE.read_text(encoding="utf-8")
    stale = text.replace("| `max_steps` | `0` |", "| `max_steps` | `1` |", 1)
    assert stale != text
    page = tmp_path / "methods.md"
    page.write_text(stale, encoding="utf-8")
    assert main(["--check", "--page", str(page)]) == 1
    assert REGENERATE in capsys.readouterr().err
    assert main(["--write", "--page", str(page)]) == 0
    assert page.read_text(encoding="utf-8") == text
    assert main(["--check", "--page", str(page)]) == 0


def test_the_markers_must_be_there_once_per_method():
    tables = {"sslr": "T\n"}
    assert rewrite("a\n<!-- knobs:sslr:begin -->\nold\n<!-- knobs:sslr:end -->\nb", tables) == (
        "a\n<!-- knobs:sslr:begin -->\n\nT\n\n<!-- knobs:sslr:end -->\nb"
    )
    for bad in (
        "no markers",
        "<!-- knobs:sslr:begin -->\nold\n",
        "<!-- knobs:sslr:begin -->\n<!-- knobs:hzct:end -->",
        "<!-- knobs:sslr:begin -->\n<!-- knobs:sslr:end -->\n<!-- knobs:sslr:begin -->\n<!-- knobs:sslr:end -->",
    ):
        with pytest.raises(KnobDocError):
            rewrite(bad, tables)
