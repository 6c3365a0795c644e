"""Statistics over replicate images: mean, standard deviation and Student-t confidence half-width."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats


def summarize(values):
    """Summary of replicate measurements, ignoring NaN (failed images).

    Parameters
    ----------
    values : array_like of float

    Returns
    -------
    dict
        ``mean``, ``std`` (sample, ddof=1), ``n`` and ``ci95_half_width``
        (``t_{0.975, n-1} * std / sqrt(n)``); statistics that need more
        values than there are are None.

    Examples
    --------
    >>> from imaging import summarize
    >>> s = summarize([40.0, 41.0, 42.0])
    >>> s["mean"], s["std"], s["n"], round(s["ci95_half_width"], 4)
    (41.0, 1.0, 3, 2.4841)
    """
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    mean = float(v.mean()) if n else None
    std = float(v.std(ddof=1)) if n > 1 else None
    half = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n)) if n > 1 else None
    return {"mean": mean, "std": std, "n": n, "ci95_half_width": half}
