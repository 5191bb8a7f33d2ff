"""The progress of a comparison: method calls and scores, counted apart, with the time left.

A call (one timed run of a method) and a score (one output against the references) differ in
cost by an order of magnitude, and a case does all its calls before its scores, so a rate over
both units (tqdm's own ETA) swings between the two. :class:`Progress` keeps, per kind, how many
units are planned, how many ran and the wall time they took, and puts the time left,
``sum_kind left_kind * spent_kind / done_kind``, in the bar. Time between two units (a case's
references loading, its bookkeeping) goes to the unit that follows. Before both kinds have run
once there is no estimate ("ETA after the first scores").

The plan changes as the run learns: a case's points are counted when it loads, and a point that
stops timing early (:mod:`harness.scoring.rounds`) takes its remaining rounds off the plan.
"""

from __future__ import annotations

import time

__all__ = ["KINDS", "Progress"]

#: The units of work the bar counts.
KINDS = ("call", "score")


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 60}:{s % 60:02d}"


class Progress:
    """The bar of one comparison (tqdm on stderr; ``progress``: None shows it on a terminal only,
    True always, False never)."""

    def __init__(self, calls: int, scores: int, progress: bool | None = None):
        from tqdm import tqdm  # deferred: only a run that shows progress needs it

        self.left = {"call": int(calls), "score": int(scores)}
        self.done = dict.fromkeys(KINDS, 0)
        self.spent = dict.fromkeys(KINDS, 0.0)
        self._status = ""
        self._t = time.perf_counter()
        self._bar = tqdm(
            total=calls + scores,
            disable=None if progress is None else not progress,
            desc="compare",
            unit="unit",
            dynamic_ncols=True,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} calls and scores [{elapsed}]{postfix}",
        )
        self._show()

    def plan(self, kind: str, n: int) -> None:
        """`n` more units of `kind` are planned (negative: that many will not run)."""
        self.left[kind] += n
        self._bar.total += n
        self._show()

    def did(self, kind: str, n: int = 1) -> None:
        """`n` units of `kind` ran; the wall time since the last unit is theirs."""
        now = time.perf_counter()
        self.spent[kind] += now - self._t
        self._t = now
        self.done[kind] += n
        self.left[kind] -= n
        self._show(refresh=False)
        self._bar.update(n)  # redraws at most every tqdm.mininterval

    def status(self, text: str) -> None:
        """What runs now (case, round), shown after the time left."""
        self._status = text
        self._show()

    def eta(self) -> float | None:
        """Seconds left: each kind's units left at its mean time so far; None before every kind
        with units left has run once."""
        if any(self.left[k] > 0 and self.done[k] == 0 for k in KINDS):
            return None
        return sum(max(self.left[k], 0) * self.spent[k] / self.done[k] for k in KINDS if self.done[k])

    def _show(self, refresh: bool = True) -> None:
        eta = self.eta()
        left = "ETA after the first scores" if eta is None else f"ETA {_clock(eta)}"
        self._bar.set_postfix_str(f"{left} · {self._status}" if self._status else left, refresh=refresh)

    def close(self) -> None:
        self._bar.close()
