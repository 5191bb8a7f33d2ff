"""Settings on the command line: ``--methods 'ssct[cone_steps=3,thickness=0.05],sslr'``.

An item ``name[knob=value,...]`` is the method (or preset) ``name`` at its default settings with
the given knobs replaced. Each value is read as the type of the knob's default (int, float with
``inf``, ``true``/``false``, or text) and the settings class validates the result, so a bad
value fails with the class's own message, which names the knob and its allowed values or range.
The variant is a method of its own, named canonically (:func:`harness.io.method_names.knob_name`:
the knobs in the settings class's order), which runs at those settings and sweeps nothing else,
as a preset does.

Every command that takes ``--methods`` (compare, report, bench, temporal, stability, check) and the
``methods`` of a ``[ci]`` case read the same syntax (:func:`harness.scoring.plugins.resolve_methods`).
"""

from __future__ import annotations

import dataclasses
import math

from harness.errors import HarnessError
from harness.io.method_names import knob_name, knobs

__all__ = ["split_items", "parse_item", "with_knobs"]

_TRUE = ("true", "1", "yes", "on")
_FALSE = ("false", "0", "no", "off")


def split_items(text: str, what: str) -> list[str]:
    """Comma-separated items, a comma inside ``[...]`` belonging to its item; an empty list, an
    empty item or an unbalanced bracket is an error naming the text."""
    items, depth, cur = [], 0, []
    for ch in text:
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
            if depth < 0:
                raise HarnessError(f"unbalanced ']' in the {what} list {text!r}")
        if ch == "," and depth == 0:
            items.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    if depth:
        raise HarnessError(f"unclosed '[' in the {what} list {text!r}")
    items.append("".join(cur).strip())
    if not any(items):
        raise HarnessError(f"empty {what} list")
    if not all(items):
        raise HarnessError(f"empty item in the {what} list {text!r} (two commas, or one at an end)")
    return items


def parse_item(item: str) -> tuple[str, dict[str, str]]:
    """``"ssct[cone_steps=3]"`` -> ``("ssct", {"cone_steps": "3"})``; an item without brackets
    has no knobs. A knob without ``=``, an empty or repeated knob, or text after the ``]`` is an
    error naming the item."""
    if "[" not in item:
        return item, {}
    name, _, rest = item.partition("[")
    if not rest.endswith("]") or "[" in rest or not name.strip():
        raise HarnessError(f"{item!r}: write knobs as name[knob=value,...]")
    out: dict[str, str] = {}
    for part in rest[:-1].split(","):
        k, eq, v = (x.strip() for x in part.partition("="))
        if not eq or not k or not v:
            raise HarnessError(f"{item!r}: {part.strip()!r} is not knob=value")
        if k in out:
            raise HarnessError(f"{item!r}: knob {k!r} given twice")
        out[k] = v
    return name.strip(), out


def _value(item: str, knob: str, raw: str, default):
    """`raw` read as the type of `default` (the knob's default value)."""
    if isinstance(default, bool):
        low = raw.lower()
        if low in _TRUE or low in _FALSE:
            return low in _TRUE
        raise HarnessError(f"{item!r}: {knob} is true or false, got {raw!r}")
    if isinstance(default, int):
        try:
            return int(raw)
        except ValueError:
            raise HarnessError(f"{item!r}: {knob} is a whole number, got {raw!r}") from None
    if isinstance(default, float):
        try:
            v = float(raw)
        except ValueError:
            raise HarnessError(f"{item!r}: {knob} is a number, got {raw!r}") from None
        if math.isnan(v):
            raise HarnessError(f"{item!r}: {knob} is a number, got NaN")
        return v
    return raw


def _text(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return f"{v:g}" if isinstance(v, float) else str(v)


def with_knobs(method, name: str, values: dict[str, str], item: str):
    """The method `method` (registered as `name`) at its defaults with the knobs `values`
    ({knob: text}) replaced: an ``ssct.methods.Method`` named by :func:`knob_name`.

    Raises
    ------
    HarnessError
        A method without a settings dataclass, an unknown knob (naming the method's knobs), a
        value of the wrong kind, or one the settings class refuses (its own message), each with
        the item as given.
    """
    from ssct.methods import Method  # deferred: ssct loads drjit; harness.scoring.knobs imports without it

    base = method.default_settings() if hasattr(method, "default_settings") else None
    if not dataclasses.is_dataclass(base) or not isinstance(method, Method):
        raise HarnessError(f"{item!r}: {name} takes no knobs (it has no settings dataclass)")
    fields = {f.name: f for f in dataclasses.fields(base)}
    unknown = [k for k in values if k not in fields]
    if unknown:
        raise HarnessError(f"{item!r}: unknown knob {unknown[0]!r}; {name}'s knobs: {', '.join(fields)}")
    parsed = {k: _value(item, k, values[k], getattr(base, k)) for k in fields if k in values}
    try:
        settings = dataclasses.replace(base, **parsed)
    except (TypeError, ValueError) as e:
        raise HarnessError(f"{item!r}: {e}") from None
    full = knob_name(name, {k: _text(v) for k, v in parsed.items()})
    return dataclasses.replace(
        method,
        name=full,
        title=f"{method.title} [{knobs(full)}]",
        sweep_fn=lambda: [settings],
        defaults=settings,
    )
