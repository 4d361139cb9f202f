"""Argument checks of the public Python API: a wrong type is an
:class:`~constrained_control.errors.InvalidArgument`, never a raw ``TypeError`` or a
Boost.Python ``ArgumentError`` from deep inside Pinocchio."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Literal, overload

import numpy as np

from .errors import InvalidArgument

_PATH = "a path (str or os.PathLike)"


@overload
def path(value: object, argument: str, *, optional: Literal[False] = ...) -> Path: ...
@overload
def path(value: object, argument: str, *, optional: bool) -> Path | None: ...
def path(value: object, argument: str, *, optional: bool = False) -> Path | None:
    """``value`` as a :class:`~pathlib.Path` (None allowed when ``optional``)."""
    if value is None and optional:
        return None
    if isinstance(value, str | os.PathLike):
        raw = os.fspath(value)
        if isinstance(raw, str):
            if "\x00" in raw:
                raise InvalidArgument(argument, f"{_PATH} without NUL characters", value)
            return Path(raw)
    raise InvalidArgument(argument, _PATH + (" or None" if optional else ""), value)


@overload
def string(value: object, argument: str, *, optional: Literal[False] = ...) -> str: ...
@overload
def string(value: object, argument: str, *, optional: bool) -> str | None: ...
def string(value: object, argument: str, *, optional: bool = False) -> str | None:
    """``value`` itself if it is a str (None allowed when ``optional``)."""
    if value is None and optional:
        return None
    if not isinstance(value, str):
        raise InvalidArgument(argument, "a str" + (" or None" if optional else ""), value)
    return value


def strings(value: object, argument: str) -> tuple[str, ...]:
    """A list or tuple of str as a tuple (a bare str is refused: it is not a list of names)."""
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise InvalidArgument(argument, "a list of str", value)
    for item in value:
        if not isinstance(item, str):
            raise InvalidArgument(argument, "a list of str", value)
    return tuple(value)


def paths(value: object, argument: str) -> list[Path]:
    """A list or tuple of paths (a bare str is refused: it is not a list of folders)."""
    if isinstance(value, str | os.PathLike) or not isinstance(value, Sequence):
        raise InvalidArgument(argument, "a list of paths", value)
    return [path(item, argument) for item in value]


def vector(value: object, argument: str, size: int) -> np.ndarray:
    """``value`` as a float array of shape (size,), every entry finite."""
    expected = f"{size} finite numbers"
    if isinstance(value, str | bytes | bool):
        raise InvalidArgument(argument, expected, value)
    try:
        out = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InvalidArgument(argument, expected, value) from exc
    if out.shape != (size,) or not all(math.isfinite(x) for x in out):
        raise InvalidArgument(argument, expected, value)
    return out
