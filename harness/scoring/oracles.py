"""The two screen-space limits of a case, and each run's error against the one it follows.

* ``oracle`` (``References.oracle``, the *masked* oracle): the lobe integral of the colour buffer
  over the lobe samples whose hit is visible on screen, 0 for the rest: the limit of a method
  that counts what it does not find as 0.
* ``ratio_oracle`` (``References.ratio_oracle``): that integral divided by the lobe weight that
  reaches the screen and multiplied by the whole lobe weight (the ``specular_albedo`` every
  method's radiance is multiplied by); 0 where no lobe sample reaches the screen. The limit of a
  method that renormalises what it found to the whole lobe (a ratio estimator).

Each method declares the limit its estimator follows (``Method.limit``, ``ssct.methods``; plugins
and external results: ``"oracle"``). Its *own* error is its error against that limit; it lies
*below* its limit when its total relMSE (against the reference) is below the limit's. Neither
limit bounds every estimator (docs/report.md "Two screen-space limits" says where they do not).
A case whose references have no visible weight (synthetic stand-ins) has no ratio oracle: its
runs are scored against the oracle alone, as methods that follow it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from harness.errors import HarnessError
from harness.scoring import metrics

__all__ = ["LIMITS", "CaseLimits", "case_limits", "method_limit", "limit_fields"]

#: The limits a method may follow (``ssct.methods.LIMITS``), and the results.json key of each one's metrics.
LIMITS = {"oracle": "metrics_vs_oracle", "ratio_oracle": "metrics_vs_ratio_oracle"}


@dataclasses.dataclass
class CaseLimits:
    """The limit images of one case (None: the case has no ratio oracle) and their scores against
    the reference."""

    images: dict  #: limit name -> (H, W, 3) float32 or None
    scores: dict  #: limit name -> metrics dict against the reference, or None
    mask: np.ndarray


def case_limits(refs, ref: np.ndarray, mask: np.ndarray, where: str, oracle_metrics: dict) -> CaseLimits:
    """The limits of a case from its references: the oracle (already scored, ``oracle_metrics``) and
    the ratio oracle where the references have a visible weight (checked like the other references)."""
    images = {"oracle": np.asarray(refs.oracle, np.float32), "ratio_oracle": None}
    scores = {"oracle": oracle_metrics, "ratio_oracle": None}
    if getattr(refs, "visible_weight", None) is not None:
        ratio = np.asarray(refs.ratio_oracle, np.float32)
        if ratio.shape != ref.shape or metrics.count_nonfinite(ratio):
            raise HarnessError(f"{where}: the ratio oracle has shape {ratio.shape} or non-finite or negative pixels")
        images["ratio_oracle"] = ratio
        scores["ratio_oracle"] = metrics.score(ratio, ref, mask, label=f"ratio oracle of {where}")
    return CaseLimits(images, scores, mask)


def method_limit(method) -> str:
    """The limit ``method``'s estimator follows: its ``limit`` attribute, "oracle" when it has none."""
    limit = getattr(method, "limit", "oracle")
    if limit not in LIMITS:
        raise HarnessError(
            f"method {getattr(method, 'name', method)!r}: unknown limit {limit!r}; use one of {list(LIMITS)}"
        )
    return limit


def limit_fields(test: np.ndarray, total: dict, limit: str, lim: CaseLimits, keys, label: str, known=None) -> dict:
    """A run's results.json fields about the limits: ``metrics_vs_oracle``, ``metrics_vs_ratio_oracle``
    (None without a ratio oracle), ``limit``, ``own`` (the metrics against that limit) and
    ``below_limit`` (its total relMSE, ``total["relmse"]``, below that limit's). ``keys``: the
    metrics to compute; ``known``: {results key: metrics} already computed (their ``keys`` reused)."""
    out = {}
    for name, field in LIMITS.items():
        have = (known or {}).get(field)
        if have is not None and all(k in have for k in keys):
            out[field] = {k: have[k] for k in (*keys, "nonfinite") if k in have}
        elif lim.images[name] is None:
            out[field] = None
        else:
            out[field] = metrics.score(test, lim.images[name], lim.mask, label=f"{label} vs the {name}", keys=keys)
    if lim.images[limit] is None:
        limit = "oracle"
    out["limit"] = limit
    out["own"] = out[LIMITS[limit]]
    bound = lim.scores[limit]["relmse"]
    out["below_limit"] = bool(total["relmse"] < bound) if "relmse" in total else None
    return out
