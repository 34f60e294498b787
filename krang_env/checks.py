"""The argument checks the Python layer makes itself: seeds (which Gymnasium's seeding takes
before any native call), counts, flags, and the arrays of the pure-Python policies. The native core
checks everything else; these follow the same rules and say the same things.

Real numbers are bools, integers and floats of any width, as Python or NumPy values; strings,
complex numbers, dates, objects and masked arrays are refused, since NumPy would otherwise turn
``"7"`` into 7.0, drop an imaginary part, ignore a mask or read a date as a number.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
from numpy.typing import NDArray

__all__ = ["check_count", "check_seed", "flag", "real_array"]

#: One past the largest seed: the native generators take 64-bit seeds.
SEED_LIMIT = 2**64

#: NumPy dtype kinds of real numbers: bool, signed and unsigned integers, floats.
_REAL_KINDS = frozenset("biuf")


def check_seed(seed: Any, count: int = 1, name: str = "seed") -> None:
    """Check a Gymnasium seed that seeds ``count`` envs as ``seed, seed + 1, ...``.

    ``None`` (fresh entropy) passes. Otherwise the seed must be a Python or NumPy integer (not
    a bool) with ``0 <= seed`` and ``seed + count - 1 < 2**64``.

    Raises:
        ValueError: any other seed (the message names ``name`` and the valid range).
    """
    if seed is None:
        return
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"{name} must be None or an integer in [0, 2**64), got {seed!r} ({type(seed).__name__})")
    last = int(seed) + count - 1
    if int(seed) < 0 or last >= SEED_LIMIT:
        span = "" if count == 1 else f" (it seeds {count} envs as {name} + i, so {name} <= 2**64 - {count})"
        raise ValueError(f"{name} must be an integer in [0, 2**64){span}, got {seed!r}")


def check_count(name: str, value: Any, low: int, high: Optional[int] = None) -> int:
    """``value`` as an ``int`` if it is an integer (Python or NumPy, not a bool) in ``[low,
    high]`` (``high`` ``None``: no upper bound).

    Raises:
        ValueError: anything else (the message names ``name`` and the range).
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < low or (high is not None and value > high):
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be {bound}, got {value}")
    return int(value)


def flag(name: str, value: Any) -> bool:
    """``value`` as a bool; only ``True``, ``False`` and NumPy bools are flags.

    Raises:
        TypeError: anything else (``"no"`` would otherwise read as ``True``).
    """
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {value!r} ({type(value).__name__})")
    return bool(value)


def real_array(name: str, value: Any) -> NDArray[np.float64]:
    """``value`` as a float64 array, if it holds real numbers only.

    Raises:
        TypeError: a masked array, a string, or values NumPy does not read as bools, integers
            or floats (complex, dates, objects); the message names ``name``.
    """
    if isinstance(value, np.ma.MaskedArray):
        raise TypeError(f"{name} must hold real numbers, got a masked array (fill it first: .filled())")
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name} must hold real numbers, got a string {value!r}")
    try:
        array = np.asarray(value)
    except ValueError as error:
        raise ValueError(f"{name} must be a rectangular array of numbers ({error})") from None
    if array.dtype.kind not in _REAL_KINDS:
        raise TypeError(f"{name} must hold real numbers (bool, int or float), got dtype {array.dtype}")
    return array.astype(np.float64)
