"""Aggregates of simulated trials: success rate with a Wilson interval, the paper's metrics, McNemar.

The paper's columns (Tables I-II): success, Avg min T_f, Avg min Dis, RMS ``p_ry``, and the RMSE
of the tangential and normal relative velocities about the centres of their allowed ranges
(``v_ry``, ``v_rz``).  The impact metrics are over the trials that touched the surface plane.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.stats import binom, binomtest, norm

from ..errors import InvalidInputError
from .scenario import SUCCESS_BOX
from .trial import TrialResult

__all__ = ["ALTERNATIVES", "holm", "mcnemar", "noninferiority", "summarize", "wilson_interval"]

#: Confidence level of the reported intervals.
CONFIDENCE = 0.95


def wilson_interval(successes: int, trials: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (``scipy.stats.binomtest``'s, exact at 0 and
    ``trials`` successes); ``(0, 1)`` for no trials."""
    if trials <= 0:
        return 0.0, 1.0
    ci = binomtest(int(successes), int(trials)).proportion_ci(confidence, method="wilson")
    return float(ci.low), float(ci.high)


def _discordant(a: Sequence[bool], b: Sequence[bool]) -> tuple[int, int]:
    """``(n10, n01)``: the pairs where only ``a`` succeeded, and where only ``b`` did."""
    if len(a) != len(b):
        raise ValueError(f"paired outcomes need equal lengths, got {len(a)} and {len(b)}")
    n10 = sum(1 for x, y in zip(a, b, strict=True) if x and not y)
    n01 = sum(1 for x, y in zip(a, b, strict=True) if y and not x)
    return n10, n01


#: The alternatives of :func:`mcnemar`.
ALTERNATIVES = ("two-sided", "less", "greater")


def mcnemar(a: Sequence[bool], b: Sequence[bool], alternative: str = "two-sided") -> dict[str, Any]:
    """Exact McNemar test of paired outcomes (trial ``i`` of ``a`` and of ``b`` share their seed).

    ``alternative``: ``"two-sided"`` (the rates differ), ``"less"`` (``a``'s rate is lower than
    ``b``'s: ``p = P(X <= n10)``, ``X ~ Bin(n10 + n01, 1/2)``) or ``"greater"`` (``p = P(X >= n10)``).

    Returns ``{"a_only": n10, "b_only": n01, "p_value": exact binomial p}``.
    """
    if alternative not in ALTERNATIVES:
        raise InvalidInputError(f"alternative must be one of {list(ALTERNATIVES)}, got {alternative!r}")
    n10, n01 = _discordant(a, b)
    n = n10 + n01
    if n == 0:
        p = 1.0
    elif alternative == "less":
        p = float(binom.cdf(n10, n, 0.5))
    elif alternative == "greater":
        p = float(binom.sf(n10 - 1, n, 0.5))
    else:
        p = min(1.0, 2.0 * float(binom.cdf(min(n10, n01), n, 0.5)))
    return {"a_only": n10, "b_only": n01, "p_value": p}


def noninferiority(a: Sequence[bool], b: Sequence[bool], margin: float) -> dict[str, Any]:
    """One-sided paired test that ``a``'s success rate is not worse than ``b``'s by ``margin`` or more.

    H0: ``p_a - p_b <= -margin``; H1: ``p_a - p_b > -margin``.  Tango's score test (Stat. Med. 1998;
    the restricted-maximum-likelihood test that Liu et al., Stat. Med. 2002, recommend over the Wald
    test, which is anti-conservative with few discordant pairs and degenerate with none).  With
    ``n10`` trials where only ``a`` succeeded, ``n01`` where only ``b`` did, ``n`` pairs and
    ``delta0 = -margin``::

        z = (n10 - n01 - n delta0) / sqrt(n (2 q + delta0 - delta0^2))

    where ``q`` is the maximum-likelihood estimate of the probability of a ``b``-only pair under
    ``p10 - p01 = delta0``: the root ``(sqrt(B^2 - 4 A C) - B) / (2 A)`` of ``A q^2 + B q + C`` with
    ``A = 2 n``, ``B = -n10 - n01 + (2 n - n10 + n01) delta0``, ``C = -n01 delta0 (1 - delta0)``;
    ``p = 1 - Phi(z)``.

    Returns ``{"a_only", "b_only", "difference": (n10 - n01) / n, "margin", "z", "p_value"}``.
    """
    if not a:
        raise ValueError("paired outcomes need nonzero lengths")
    margin = float(margin)
    if not 0.0 < margin < 1.0:
        raise InvalidInputError(f"margin must lie in (0, 1), got {margin!r}")
    n = len(a)
    n10, n01 = _discordant(a, b)
    d0 = -margin
    A = 2.0 * n
    B = -n10 - n01 + (2.0 * n - n10 + n01) * d0
    C = -n01 * d0 * (1.0 - d0)
    q = (math.sqrt(max(B * B - 4.0 * A * C, 0.0)) - B) / (2.0 * A)
    z = (n10 - n01 - n * d0) / math.sqrt(n * (2.0 * q + d0 - d0 * d0))
    return {"a_only": n10, "b_only": n01, "difference": (n10 - n01) / n, "margin": margin, "z": z,
            "p_value": float(norm.sf(z))}


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (same order as given): a family of tests at level alpha rejects
    where the adjusted value is <= alpha."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    out = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * float(p_values[i])))
        out[i] = running
    return out


def _centre(key: str) -> float:
    lo, hi = SUCCESS_BOX[key]
    return 0.5 * (lo + hi)


def summarize(results: Sequence[TrialResult]) -> dict[str, Any]:
    """The aggregate of one method's trials (the JSON of ``lodw sim``)."""
    n = len(results)
    k = sum(r.success for r in results)
    lo, hi = wilson_interval(k, n)
    touched = [r.impact for r in results if r.impact is not None]

    def mean(values: list[float]) -> float | None:
        vals = [v for v in values if math.isfinite(v)]
        return float(np.mean(vals)) if vals else None

    def rms(values: list[float]) -> float | None:
        return float(np.sqrt(np.mean(np.square(values)))) if values else None

    return {
        "method": results[0].method if results else None,
        "trials": n,
        "successes": k,
        "success_rate": k / n if n else None,
        "ci95": [lo, hi],
        "avg_min_tf": mean([r.min_tf for r in results]),
        "avg_min_dis": mean([r.min_dis for r in results]),
        "rms_p_ry": rms([i["p_ry"] for i in touched]),
        "rmse_v_ry": rms([i["v_r_tau"] - _centre("v_r_tau") for i in touched]),
        "rmse_v_rz": rms([i["v_rn"] - _centre("v_rn") for i in touched]),
        "touched": len(touched),
        "failures_by_reason": dict(Counter(r.reason for r in results if not r.success).most_common()),
    }
