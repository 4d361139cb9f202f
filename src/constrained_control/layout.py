"""Packed arrays with named views: the memory of the compiled stages (Pinocchio's Model/Data).

Each compiled stage keeps its constants in two flat arrays (``ci`` int64, ``cf`` float64: the
*model*) and its preallocated work arrays in one flat float64 array (``w``: the *data*). A
stage's **layout function** — an ``@numba.njit`` function next to its class — is the one
definition of where each named array lives: it slices the flat arrays in a fixed order and
returns a NamedTuple of views (and the offsets where it stopped, so layouts compose). The
compiled kernels call it to find their arrays (for free: it is offset arithmetic); Python
calls it once, through :func:`allocate`, to size the flat arrays and to get writable views by
name. Passing three flat arrays instead of dozens keeps a kernel call cheap (numba's dispatch
costs ~50 ns per argument).

The first entries of ``ci`` are a header of sizes the layout function reads.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numba import njit

__all__ = ["KERNEL", "Packed", "allocate", "take", "take2"]

#: How every compiled entry point is compiled (``@njit(**KERNEL)``): cached, IEEE arithmetic
#: (a division by zero gives inf or NaN, which the statuses catch, instead of an exception),
#: and without numba's reference-counted memory. The kernels allocate nothing, and their
#: array views then carry no reference counts: with them, slicing the packed arrays into
#: ~40 named views cost 0.5-2 µs a call; without, nothing measurable. (``_nrt`` is numba's own
#: target option for this, used in numba's test-suite.)
KERNEL: dict[str, Any] = {"cache": True, "error_model": "numpy", "_nrt": False}


class Packed:
    """Flat arrays of a stage and their named views.

    Attributes:
        ci: int64 constants (the header first).
        cf: float64 constants.
        w: float64 work arrays (None for a model-only layout).
        views: The NamedTuple(s) the layout function returned, views into the arrays above.
    """

    __slots__ = ("cf", "ci", "views", "w")

    def __init__(self, ci: np.ndarray, cf: np.ndarray, w: np.ndarray | None, views: Any) -> None:
        self.ci = ci
        self.cf = cf
        self.w = w
        self.views = views


def allocate(
    layout: Callable[..., Any],
    header: Sequence[int],
    *,
    work: bool = False,
    extra: Sequence[Any] = (),
) -> Packed:
    """Size and allocate the flat arrays of ``layout`` and return them with their views.

    ``layout(ci, cf, *extra)`` (or ``layout(ci, cf, w, *extra)`` with ``work=True``) must
    return ``(views, end_ci, end_cf)`` (or ``(views, end_ci, end_cf, end_w)``); it is called
    on arrays that are large enough (grown until they are), then on arrays of exactly the
    sizes it reported.

    Args:
        layout: The stage's layout function.
        header: The leading int entries (sizes) the layout reads.
        work: Whether the layout also slices a work array.
        extra: Further arguments passed through to the layout.

    Returns:
        The :class:`Packed` arrays, zero-filled but for the header.
    """
    cap = 256
    while True:
        ci = np.zeros(max(cap, len(header)), dtype=np.int64)
        ci[: len(header)] = header
        cf = np.zeros(cap)
        args: tuple[Any, ...] = (ci, cf, np.zeros(cap)) if work else (ci, cf)
        try:
            out = layout(*args, *extra)
        except (ValueError, IndexError):  # a reshape past the end: grow and retry
            out = None
        if out is not None and max(out[1:]) <= cap:
            break
        cap *= 4
        if cap > 1 << 28:
            raise MemoryError(f"layout {getattr(layout, '__name__', layout)} does not terminate")
    ci = np.zeros(out[1], dtype=np.int64)
    ci[: len(header)] = header
    cf = np.zeros(out[2])
    if work:
        w = np.zeros(out[3])
        views = layout(ci, cf, w, *extra)[0]
        return Packed(ci, cf, w, views)
    views = layout(ci, cf, *extra)[0]
    return Packed(ci, cf, None, views)


@njit(cache=True, inline="always", error_model="numpy")
def take(buf, o, size):
    """(buf[o : o + size], o + size): the next 1-D view of a flat array."""
    return buf[o : o + size], o + size


@njit(cache=True, inline="always", error_model="numpy")
def take2(buf, o, rows, cols):
    """(buf[o : o + rows·cols] as (rows, cols), o + rows·cols): the next 2-D view."""
    return buf[o : o + rows * cols].reshape((rows, cols)), o + rows * cols
