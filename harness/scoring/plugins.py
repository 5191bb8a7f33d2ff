"""Method names to methods: the built-ins, installed plugins and ``module.path:NAME``.

Every command that takes ``--methods`` resolves it here (:func:`resolve_methods`), so a plugin
method runs wherever a built-in does (compare, report, bench, stability, temporal, check).

A method name is one of

* a built-in: ``sslr``, ``hzct``, ``ssct``, ``sssr`` and the presets ``sslr@paper``, ... (``ssct.METHODS``);
* an installed plugin: the name of an entry point in the group ``ssct_harness.methods``
  (``[project.entry-points."ssct_harness.methods"] mymethod = "mypkg.ssr:METHOD"``), loaded only
  when it is selected (by name, or by ``all``);
* ``module.path:NAME``: an importable object, found from the current folder too (like
  ``python -m``). The name, as written, is the method's key in results.json and the report.

The object may be an :class:`ssct.Method`, or a callable ``f(frame, settings) -> Reflection``
whose settings dataclass is ``f.settings_cls`` or the annotation of its second parameter; its
sweep is ``f.sweep()`` when it has one, else the defaults alone. An import error, an object that
is neither, a settings class that is not a dataclass with defaults, a sweep of other types and,
when it runs, a return value that is not an :class:`ssct.Reflection` raise :class:`PluginError`
naming the plugin (the CLI exits 2).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import os
import re
import sys
import typing
from collections.abc import Callable, Iterable, Sequence
from importlib.metadata import entry_points

from harness.errors import HarnessError, interrupt_received
from harness.scoring.knobs import parse_item, split_items, with_knobs
from harness.scoring.limits import no_duplicates
from harness.scoring.plugin_host import (
    DEFAULT_PLUGIN_TIMEOUT,
    PluginError,
    call_contained,
    host_for,
    plugin_timeout,
    set_plugin_timeout,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "PluginError",
    "is_spec",
    "builtin_methods",
    "installed_names",
    "known_names",
    "load_plugin",
    "as_method",
    "get_methods",
    "resolve_methods",
    "DEFAULT_PLUGIN_TIMEOUT",
    "set_plugin_timeout",
    "plugin_timeout",
    "call_contained",
]

#: The entry-point group installed packages register their methods in.
ENTRY_POINT_GROUP = "ssct_harness.methods"

_SPEC = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")


def is_spec(name: str) -> bool:
    """``module.path:NAME`` (an object to import), as opposed to a registered name."""
    return ":" in name


def builtin_methods() -> dict:
    from ssct import METHODS  # deferred: ssct loads drjit; harness.scoring.plugins imports without it

    return dict(METHODS)


def _entry_points() -> dict:
    """Entry-point name -> EntryPoint of the group (not loaded); a name two packages register is an error
    only when it is selected."""
    out: dict = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        out.setdefault(ep.name, []).append(ep)
    return out


def installed_names() -> list[str]:
    """Names of the installed plugin methods (entry points of ``ssct_harness.methods``), sorted."""
    return sorted(_entry_points())


def known_names() -> list[str]:
    """Every registered method name: the built-ins, then the installed plugins."""
    names = list(builtin_methods())
    return names + [n for n in installed_names() if n not in names]


# -- loading ------------------------------------------------------------------------------------------

_LOADED: dict = {}


def load_plugin(spec: str) -> object:
    """Import ``module.path:NAME`` and wrap it as an :class:`ssct.Method` keyed ``spec``."""
    if spec in _LOADED:
        return _LOADED[spec]
    if not _SPEC.match(spec):
        raise PluginError(
            f"plugin method {spec!r}: expected module.path:NAME (a module, a colon and the name of "
            f"an ssct.Method or a callable f(frame, settings) -> Reflection in it)"
        )
    module_name, attr = spec.split(":", 1)
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.append(cwd)  # like `python -m`: a module in the current folder is found, last
    try:
        obj = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except ModuleNotFoundError as e:
        where = "" if e.name == module_name else f" (it imports {e.name!r}, which is missing)"
        raise PluginError(f"plugin method {spec!r}: cannot import {module_name!r}{where}: {e}") from None
    except AttributeError:
        raise PluginError(f"plugin method {spec!r}: module {module_name!r} has no {attr!r}") from None
    except BaseException as e:  # a plugin whose import raises or exits: name it, no traceback
        if isinstance(e, KeyboardInterrupt) and interrupt_received():
            raise
        raise PluginError(
            f"plugin method {spec!r}: importing {module_name!r} failed: {type(e).__name__}: {e}"
        ) from None
    method = as_method(obj, spec, source=spec)
    _LOADED[spec] = method
    return method


def _load_entry_point(name: str, eps: list):
    key = f"entry:{name}"
    if key in _LOADED:
        return _LOADED[key]
    label = f"{name!r} (entry point {eps[0].value!r} in {ENTRY_POINT_GROUP})"
    if len(eps) > 1:
        raise PluginError(
            f"plugin method {name!r} is registered {len(eps)} times in {ENTRY_POINT_GROUP}: "
            f"{', '.join(repr(e.value) for e in eps)}; uninstall all but one"
        )
    try:
        obj = eps[0].load()
    except BaseException as e:
        if isinstance(e, KeyboardInterrupt) and interrupt_received():
            raise
        raise PluginError(f"plugin method {label}: loading failed: {type(e).__name__}: {e}") from None
    value = eps[0].value.replace(" ", "")
    method = as_method(obj, name, label=label, source=value if _SPEC.match(value) else None)
    _LOADED[key] = method
    return method


def _settings_class(fn, label: str) -> type:
    cls = getattr(fn, "settings_cls", None)
    if cls is None:
        try:
            params = [
                p
                for p in inspect.signature(fn).parameters.values()
                if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
            ]
        except (TypeError, ValueError):
            params = []
        if len(params) >= 2:
            try:
                hints = typing.get_type_hints(fn)
            except Exception as e:
                raise PluginError(
                    f"plugin method {label}: its annotations do not resolve: {type(e).__name__}: {e}"
                ) from None
            cls = hints.get(params[1].name)
    if cls is None:
        raise PluginError(
            f"plugin method {label}: cannot tell its settings class: annotate the second parameter "
            f"(def f(frame, settings: MySettings) -> Reflection) or set f.settings_cls"
        )
    return cls


def as_method(obj, name: str, *, label: str | None = None, source: str | None = None):
    """An :class:`ssct.Method` named ``name`` from a Method or a callable with a settings dataclass.

    The returned Method checks what the plugin returns (an :class:`ssct.Reflection`) every run.
    With ``source`` (the ``module:NAME`` it was imported from), its calls run in a process of the
    plugin's own (:mod:`harness.scoring.plugin_host`), so that exiting, forking or crashing ends
    that process, not the run; without one (an object built in memory) they run here, contained
    by :func:`call_contained`.
    """
    from ssct import Method  # deferred: ssct loads drjit; harness.scoring.plugins imports without it

    label = label or repr(name)
    if isinstance(obj, Method):
        cls, run, title = obj.settings_cls, obj.run_fn, obj.title
        sweep, defaults = obj.sweep_fn, obj.defaults
    elif callable(obj) and not isinstance(obj, type):
        cls = _settings_class(obj, label)
        run, title, defaults = obj, getattr(obj, "title", None) or getattr(obj, "__name__", name), None
        own = getattr(obj, "sweep", None)
        sweep = own if callable(own) else (lambda cls=cls: [cls()])
    else:
        raise PluginError(
            f"plugin method {label} is a {type(obj).__name__}, not an ssct.Method or a callable "
            f"f(frame, settings) -> Reflection"
        )
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise PluginError(f"plugin method {label}: its settings class {cls!r} is not a dataclass")
    try:
        default = defaults if defaults is not None else cls()
    except Exception as e:
        raise PluginError(
            f"plugin method {label}: {cls.__name__}() needs a default for every field: {type(e).__name__}: {e}"
        ) from None
    try:
        points = list(sweep())
    except Exception as e:
        raise PluginError(f"plugin method {label}: its sweep() failed: {type(e).__name__}: {e}") from None
    bad = [type(p).__name__ for p in [default, *points] if type(p) is not cls]
    if bad:
        raise PluginError(
            f"plugin method {label}: its defaults and sweep() must be {cls.__name__} instances, "
            f"got {', '.join(sorted(set(bad)))}"
        )
    frozen = tuple(points)
    return Method(name, str(title), cls, _checked(run, label, source), lambda: list(frozen), defaults)


def _checked(run: Callable, label: str, source: str | None) -> Callable:
    from ssct import Reflection  # deferred: ssct loads drjit; harness.scoring.plugins imports without it

    def run_plugin(frame, settings):
        if source is not None:
            out = host_for(source, label).call(frame, settings)
        else:
            out = call_contained(run, (frame, settings), label)
        if not isinstance(out, Reflection):
            raise PluginError(
                f"plugin method {label} returned a {type(out).__name__}, not an ssct.Reflection "
                f"(radiance (H, W, 3), coverage (H, W))"
            )
        return out

    return run_plugin


# -- resolution ---------------------------------------------------------------------------------------


def get_methods(names: Iterable[str]) -> dict:
    """Name -> Method for names already checked (built-ins, installed plugins, ``module:NAME``)."""
    builtins = builtin_methods()
    eps = None
    out = {}
    for n in names:
        if n in builtins:
            out[n] = builtins[n]
        elif is_spec(n):
            out[n] = load_plugin(n)
        else:
            eps = _entry_points() if eps is None else eps
            if n not in eps:
                raise HarnessError(f"unknown method {n!r}; known: {', '.join(known_names())}, or module.path:NAME")
            out[n] = _load_entry_point(n, eps[n])
    return out


def resolve_methods(
    text: str, *, known: Sequence[str] | None = None, what: str = "method", allow_none: bool = False
) -> dict:
    """``--methods`` text -> {name: Method}, in the order given.

    ``all`` is every name of ``known`` (default: the built-ins and the installed plugins); ``none``
    (with ``allow_none``) is no method. Other items must be in ``known`` or be ``module.path:NAME``
    (``known`` given: a spec must be in it too), each optionally with knobs, ``name[knob=value,...]``
    (:mod:`harness.scoring.knobs`: the method at those settings, named canonically). Duplicates
    (after naming) and empty items are errors; so is a plugin that does not load
    (:class:`PluginError`, naming it), an unknown knob or a value its settings class refuses.
    """
    items = split_items(text, what)
    if allow_none and items == ["none"]:
        return {}
    registered = known_names() if known is None else list(known)
    if items == ["all"]:
        items = registered
    parsed = [parse_item(i) for i in items]
    bad = [n for n, _ in parsed if n not in registered and (known is not None or not is_spec(n))]
    if bad:
        hint = "" if known is not None else ", or module.path:NAME"
        raise HarnessError(f"unknown {what} {', '.join(map(repr, bad))}; known: {', '.join(registered)}{hint}")
    bases = get_methods(dict.fromkeys(n for n, _ in parsed))
    out = {}
    for item, (name, values) in zip(items, parsed):
        m = with_knobs(bases[name], name, values, item) if values else bases[name]
        full = m.name if values else name
        no_duplicates([*out, full], what, text)
        out[full] = m
    return out
