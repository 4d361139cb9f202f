"""Small helpers for the control loop's hot path (tiny arrays: Python beats numpy calls)."""

from __future__ import annotations

import math

import numpy as np


def absmax(a: np.ndarray) -> float:
    """max |a_i| of a small 1-D array (~0.3 µs, numpy's reductions cost ~1–2 µs).

    Returns inf when any entry is NaN or infinite, so a ``math.isfinite`` check on the result
    catches a diverging state (Python's ``max`` alone would skip NaN).
    """
    values = a.tolist()
    if not values:
        return 0.0
    if not math.isfinite(sum(values)):
        return math.inf
    return max(max(values), -min(values))
