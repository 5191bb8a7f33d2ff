"""results.json as a typed document: what each step of a comparison returns, and the JSON it makes.

:func:`harness.scoring.compare.compare` builds a :class:`ResultsDocument` from its ``config``
and one :class:`CaseEntries` per case (each returned by the step that scored the case), then the
budget view over them; :meth:`ResultsDocument.to_json` is the results.json object. Its layout:

* ``config``: versions, backend, metrics, timing, sweep, verdict, methods, machine, date;
* ``results``: one entry per (case, method) at the method's default settings, with its ranks;
* ``oracle``, ``ratio_oracle``, ``reference_noise``: what each case's references say of themselves;
* ``sweep``: the other settings of every method (sweep and cone-step points);
* ``failed``: plugin methods that failed (only when one did; they are left out of the rest);
* ``budget``: :func:`harness.scoring.budget.budget_view` of the document.
"""

from __future__ import annotations

import dataclasses

__all__ = ["CaseEntries", "ResultsDocument"]


@dataclasses.dataclass
class CaseEntries:
    """What one case adds to results.json (:func:`harness.scoring.compare.compare`'s case step)."""

    oracle: dict  #: the oracle scored against the reference (a diagnostic)
    ratio_oracle: dict | None  #: the ratio oracle likewise; None where the case has no visible weight
    reference_noise: dict  #: the second seed against the first, with target, converged, adaptive
    results: list = dataclasses.field(default_factory=list)  #: per method at its defaults, ranked
    sweep: list = dataclasses.field(default_factory=list)  #: per other setting of every method
    failed: list = dataclasses.field(default_factory=list)  #: {method, scene, roughness, error}


@dataclasses.dataclass
class ResultsDocument:
    """The whole results.json: the ``config`` and the cases' entries, in case order."""

    config: dict
    cases: list = dataclasses.field(default_factory=list)  #: list of CaseEntries
    budget: dict | None = None  #: the budget view, once every case is in

    def failed_methods(self) -> set:
        """The methods that failed on any case so far."""
        return {f["method"] for c in self.cases for f in c.failed}

    def without_failed(self) -> ResultsDocument:
        """The document with the failed methods left out of ``config.methods``, the results and
        the sweeps (the failures themselves kept)."""
        failed = self.failed_methods()
        if not failed:
            return self
        config = dict(self.config, methods=[m for m in self.config["methods"] if m not in failed])
        keep = lambda entries: [e for e in entries if e["method"] not in failed]
        cases = [dataclasses.replace(c, results=keep(c.results), sweep=keep(c.sweep)) for c in self.cases]
        return ResultsDocument(config, cases, self.budget)

    def to_json(self) -> dict:
        """The results.json object (``failed`` only when some method failed, ``budget`` when set)."""
        out = {
            "config": self.config,
            "results": [e for c in self.cases for e in c.results],
            "oracle": [c.oracle for c in self.cases],
            "ratio_oracle": [c.ratio_oracle for c in self.cases if c.ratio_oracle is not None],
            "reference_noise": [c.reference_noise for c in self.cases],
            "sweep": [e for c in self.cases for e in c.sweep],
        }
        failed = [f for c in self.cases for f in c.failed]
        if failed:
            out["failed"] = failed
        if self.budget is not None:
            out["budget"] = self.budget
        return out
