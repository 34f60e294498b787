"""Multisection: the boundary search of the robustness measures (``krang-env compare``) and of
the report's studies (``krang-env reproduce``), a bisection that tries many points per round for
many problems at once, so that one batched simulation answers a whole round."""

from __future__ import annotations

import math
from typing import Any, Callable, Optional, Union, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["multisection"]


@overload
def multisection(
    ok: Callable[[NDArray[np.float64]], Any],
    lo: float,
    hi: float,
    points: int = ...,
    rounds: Optional[int] = ...,
    *,
    resolution: Optional[float] = ...,
    include_hi: bool = ...,
) -> tuple[float, float]: ...


@overload
def multisection(
    ok: Callable[[NDArray[np.float64]], Any],
    lo: ArrayLike,
    hi: ArrayLike,
    points: int = ...,
    rounds: Optional[int] = ...,
    *,
    resolution: Optional[float] = ...,
    include_hi: bool = ...,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...


def multisection(
    ok: Callable[[NDArray[np.float64]], Any],
    lo: Union[float, ArrayLike],
    hi: Union[float, ArrayLike],
    points: int = 15,
    rounds: Optional[int] = 4,
    *,
    resolution: Optional[float] = None,
    include_hi: bool = False,
) -> tuple[Any, Any]:
    """The boundaries of C problems at once, each a value below which a candidate counts as
    "inside" (e.g. the robot recovers) and above which it does not.

    Every round tries ``points`` evenly spaced candidates in each problem's bracket
    ``[lo, hi]`` in one call, ``ok(candidates)`` with candidates of shape ``(C, points)`` (row
    c in problem c's bracket; shape ``(points,)`` when ``lo`` and ``hi`` are scalars), which
    returns as many bools, true where the candidate is inside. Each bracket then becomes the
    interval between its first candidate outside and the candidate below it (or ``lo``): where
    "inside" is not monotonic, the boundary found is the first failure's, and a problem that
    is inside again above it is credited with the smaller value.

    Args:
        ok: the predicate, vectorised over the candidates.
        lo, hi: each problem's bracket; ``lo`` is taken as inside and, unless ``include_hi``,
            ``hi`` as outside.
        points: candidates per problem and round (a bracket shrinks by ``points + 1``, or by
            ``points`` with ``include_hi``).
        rounds: the most rounds; ``None``: as many as ``resolution`` takes.
        resolution: stop once every bracket is at most this wide; ``None``: run ``rounds``.
        include_hi: the candidates end at ``hi`` (``hi`` itself is tried, and a problem inside
            at every candidate ends as ``(hi, hi)``); otherwise they lie strictly inside the
            bracket.

    Returns:
        The final brackets ``(lo, hi)``: arrays of C, or floats for scalar ``lo`` and ``hi``.

    Raises:
        ValueError: ``points``, ``rounds`` or ``resolution`` out of range, neither ``rounds``
            nor ``resolution`` given, or ``lo`` and ``hi`` of different shapes.
    """
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 1:
        raise ValueError(f"points must be an integer >= 1, got {points!r}")
    if rounds is not None and (isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or rounds < 0):
        raise ValueError(f"rounds must be None or an integer >= 0, got {rounds!r}")
    if resolution is not None and not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be None or a finite width > 0, got {resolution!r}")
    if rounds is None and resolution is None:
        raise ValueError("multisection needs rounds or resolution (or both)")
    scalar = np.ndim(lo) == 0 and np.ndim(hi) == 0
    lo = np.array(lo, dtype=float, ndmin=1)
    hi = np.array(hi, dtype=float, ndmin=1)
    if lo.shape != hi.shape or lo.ndim != 1:
        raise ValueError(f"lo and hi must be scalars or 1-D of one length, got shapes {lo.shape} and {hi.shape}")
    done = 0
    while (rounds is None or done < rounds) and (resolution is None or np.any(hi - lo > resolution)):
        # One linspace per bracket: NumPy's linspace of a whole stack of brackets changes its
        # arithmetic for every row when one bracket has closed, which would move the candidates
        # of the others by a last bit.
        if include_hi:
            cand = np.array([np.linspace(a, b, points + 1)[1:] for a, b in zip(lo, hi)])
        else:
            cand = np.array([np.linspace(a, b, points + 2)[1:-1] for a, b in zip(lo, hi)])
        inside = np.asarray(ok(cand[0] if scalar else cand), dtype=bool).reshape(cand.shape)
        for c in range(len(lo)):
            outside = np.flatnonzero(~inside[c])
            first = int(outside[0]) if len(outside) else points
            new_lo = cand[c, first - 1] if first > 0 else lo[c]
            new_hi = cand[c, first] if first < points else hi[c]
            lo[c], hi[c] = new_lo, new_hi
        done += 1
    if scalar:
        return float(lo[0]), float(hi[0])
    return lo, hi
