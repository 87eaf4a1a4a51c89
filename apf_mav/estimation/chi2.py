"""Chi-square quantiles for the Mahalanobis gate, without scipy (issue 13 item 5).

The gate needs ``chi2.ppf(p, dof)`` for a handful of integer degrees of freedom (the
measured components: 2, 3, 4, 6 or 9). Importing scipy.stats for it cost the daemon
about half a second of start-up. The survival function of an integer dof has a closed
form (the regularised upper incomplete gamma function of a = dof/2, integer or half
integer)::

    a integer:       Q(a, y) = exp(-y) * sum_{i<a} y^i / i!
    a = m + 1/2:     Q(a, y) = erfc(sqrt(y)) + exp(-y) * sum_{i=1..m} y^(i-1/2) / Gamma(i+1/2)

with y = x / 2; the quantile is found by bisection on it, to full float precision, once
per (p, dof) (cached). tests/unit/test_kalman.py checks it against scipy.
"""

from __future__ import annotations

import math
from functools import lru_cache


def survival(x: float, dof: int) -> float:
    """P(X > x) for X ~ chi-square with ``dof`` (a positive integer) degrees of freedom."""
    if dof < 1 or dof != int(dof):
        raise ValueError(f"dof must be a positive integer, got {dof}")
    if x <= 0.0:
        return 1.0
    y = 0.5 * x
    if dof % 2 == 0:
        term, total = 1.0, 1.0
        for i in range(1, dof // 2):
            term *= y / i
            total += term
        return min(1.0, math.exp(-y) * total)
    total = math.erfc(math.sqrt(y))
    term = math.sqrt(y) / math.gamma(1.5)      # y^(1/2) / Gamma(3/2)
    for i in range(1, (dof - 1) // 2 + 1):
        total += math.exp(-y) * term
        term *= y / (i + 0.5)                   # next: y^(i+1/2) / Gamma(i+3/2)
    return min(1.0, total)


@lru_cache(maxsize=64)
def quantile(probability: float, dof: int) -> float:
    """The x with P(X <= x) = ``probability`` (0 < probability < 1), chi-square ``dof``."""
    if not 0.0 < probability < 1.0:
        raise ValueError(f"probability must be in (0, 1), got {probability}")
    tail = 1.0 - probability
    lo, hi = 0.0, max(1.0, float(dof))
    while survival(hi, dof) > tail:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if survival(mid, dof) > tail:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-13 * hi:
            break
    return 0.5 * (lo + hi)
