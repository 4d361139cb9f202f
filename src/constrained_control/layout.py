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
from numba import types
from numba.core.imputils import impl_ret_borrowed
from numba.extending import intrinsic, overload
from numba.np.arrayobj import make_array, populate_array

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


def take(buf: np.ndarray, o: int, size: int) -> tuple[np.ndarray, int]:
    """(buf[o : o + size], o + size): the next 1-D view of a flat array."""
    return buf[o : o + size], o + size


def take2(buf: np.ndarray, o: int, rows: int, cols: int) -> tuple[np.ndarray, int]:
    """(buf[o : o + rows·cols] as (rows, cols), o + rows·cols): the next 2-D view."""
    return buf[o : o + rows * cols].reshape((rows, cols)), o + rows * cols


# In compiled code, take and take2 build the view's array structure directly: the same view
# (data pointer, shape, strides, and the parent's memory-info when reference counting is on),
# without the slice normalisation and reshape checks that cost ~5 ns a view, ~0.7 µs for a
# kernel's ~120 views. The offsets come from the same layout function that sized the arrays,
# so every view lies inside its array (allocate() checks the sizes).
@intrinsic
def _view(typingctx, buf, o, rows, cols):
    ndim = 1 if isinstance(rows, types.NoneType) else 2
    ret = types.Array(buf.dtype, ndim, "C")

    def codegen(context, builder, sig, args):
        aryty = sig.args[0]
        src = make_array(aryty)(context, builder, value=args[0])
        dst = make_array(sig.return_type)(context, builder)
        itemsize = context.get_abi_sizeof(context.get_data_type(aryty.dtype))
        intp = context.get_value_type(types.intp)
        data = builder.gep(src.data, [args[1]])
        if ndim == 1:
            shape = [args[3]]
            strides = [intp(itemsize)]
        else:
            shape = [args[2], args[3]]
            strides = [builder.mul(args[3], intp(itemsize)), intp(itemsize)]
        populate_array(
            dst,
            data=data,
            shape=shape,
            strides=strides,
            itemsize=intp(itemsize),
            meminfo=src.meminfo,
            parent=src.parent,
        )
        return impl_ret_borrowed(context, builder, sig.return_type, dst._getvalue())

    return ret(buf, o, rows, cols), codegen


@overload(take)
def _take_compiled(buf, o, size):
    def impl(buf, o, size):
        return _view(buf, o, None, size), o + size  # type: ignore[call-arg]

    return impl


@overload(take2)
def _take2_compiled(buf, o, rows, cols):
    def impl(buf, o, rows, cols):
        return _view(buf, o, rows, cols), o + rows * cols  # type: ignore[call-arg]

    return impl
