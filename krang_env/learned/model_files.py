"""Reading the files of a trained balancer's folder as untrusted input: bounded reads of
regular files only, and the field-by-field checks of ``krang.json`` and ``actor.npz``.

A folder may come from anywhere, so nothing in it is believed: a settings file that is a FIFO
would block ``open`` forever and a symlink to ``/dev/zero`` would read until memory runs out,
so only regular files are read, and at most a bounded size; every value is checked for type,
range and finiteness, so that a bad file fails on load, naming the field, instead of giving a
constant or NaN current or a 0 % evaluation. The checks raise ``ValueError`` naming the field;
:mod:`krang_env.learned` adds the file's name and raises its ``ModelError``.
"""

from __future__ import annotations

import io
import json
import math
import os
import stat
import zipfile
from collections.abc import Mapping
from typing import Any, Optional, Union

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MAX_ACTOR_BYTES",
    "MAX_SETTINGS_BYTES",
    "actor_layers",
    "finite_number",
    "integer",
    "parse_json",
    "read_regular_file",
]

#: Largest ``krang.json`` read, bytes (the committed ones are about 2 kB).
MAX_SETTINGS_BYTES = 1 << 20

#: Largest ``actor.npz`` read, bytes, and largest total of its arrays once unpacked (the
#: committed ones are about 20 kB: two hidden layers of 64).
MAX_ACTOR_BYTES = 64 << 20

#: Largest number of layers and units per layer of an actor: far beyond any MLP balancer,
#: small enough that a forward pass stays cheap.
MAX_LAYERS = 64
MAX_UNITS = 4096

#: Largest weight or bias magnitude: the committed actors' are below 5 (trained on normalised
#: inputs); 1e4 leaves room for any such MLP and keeps float32 activations far from overflow.
MAX_WEIGHT = 1e4

_LAYER_KINDS = ("linear", "tanh", "relu", "clip")


def read_regular_file(path: Union[str, os.PathLike], limit: int) -> bytes:
    """The bytes of ``path``, which must be a regular file (after symlinks) of at most
    ``limit`` bytes. Opened without blocking, so that a FIFO is refused, not waited on.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a regular file, or larger than ``limit``.
        OSError: it cannot be read.
    """
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = "a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "a device or socket"
            raise ValueError(f"not a regular file ({kind})")
        chunks = []
        left = limit + 1  # one byte more than allowed tells a file that grew past the limit
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
        data = b"".join(chunks)
    finally:
        os.close(fd)
    if len(data) > limit:
        raise ValueError(f"larger than the {limit} bytes such a file may have")
    return data


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not standard JSON")


def parse_json(data: bytes) -> Any:
    """A JSON document from ``data`` (UTF-8; ``NaN`` and ``Infinity`` refused, as standard
    JSON has neither).

    Raises:
        ValueError: not UTF-8, not JSON, or nested too deeply to parse.
    """
    try:
        return json.loads(data.decode("utf-8"), parse_constant=_no_constant)
    except UnicodeDecodeError as exc:
        raise ValueError(f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except RecursionError:
        raise ValueError("nested too deeply") from None


def integer(field: str, value: Any, low: int, high: Optional[int] = None) -> int:
    """``value`` as an int in ``[low, high]`` (a JSON integer: not a bool, not a float)."""
    bound = f">= {low}" if high is None else f"in [{low}, {high}]"
    if not isinstance(value, int) or isinstance(value, bool) or value < low or (high is not None and value > high):
        raise ValueError(f"{field} must be an integer {bound}, got {value!r}")
    return value


def finite_number(field: str, value: Any, low: float, high: float, *, low_open: bool = False, unit: str = "") -> float:
    """``value`` as a finite float in ``[low, high]`` (``(low, high]`` with ``low_open``); a
    JSON number, not a bool or a string."""
    interval = f"{'(' if low_open else '['}{low:g}, {high:g}]{unit}"
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise ValueError(f"{field} must be a number in {interval}, got {value!r}")
    number = float(value)
    if not math.isfinite(number) or number > high or number < low or (low_open and number == low):
        raise ValueError(f"{field} must be a finite number in {interval}, got {value!r}")
    return number


def _float_array(name: str, data: Mapping[str, NDArray[Any]], ndim: int) -> NDArray[np.float32]:
    array = data[name]
    if array.dtype.kind != "f" or array.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-d float array, got {array.ndim}-d {array.dtype}")
    out = array.astype(np.float32)
    if not np.all(np.isfinite(out)) or (out.size and float(np.max(np.abs(out))) > MAX_WEIGHT):
        raise ValueError(f"{name} must be finite with magnitudes <= {MAX_WEIGHT:g}")
    return out


def _unpacked_size(data: bytes) -> int:
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        return sum(info.file_size for info in archive.infolist())


def actor_layers(data: bytes, inputs: int = 4) -> list[tuple[Any, ...]]:
    """The layers of an ``actor.npz`` (see ``NumpyActor.save``), every array checked: the
    ``kinds`` a 1-d string array of known layers, each weight ``w<i>`` a 2-d and each bias
    ``b<i>`` a 1-d float array, finite and bounded, the shapes chaining from ``inputs``
    observations (4, or 4 per step of an observation history) to 1 action, each clip's
    ``low<i> < high<i>`` finite scalars, and no other arrays.

    Raises:
        ValueError: naming the array that fails.
    """
    if _unpacked_size(data) > MAX_ACTOR_BYTES:
        raise ValueError(f"its arrays unpack to more than {MAX_ACTOR_BYTES} bytes")
    with np.load(io.BytesIO(data), allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    if "kinds" not in arrays:
        raise ValueError("no kinds array")
    kinds = arrays["kinds"]
    if kinds.dtype.kind != "U" or kinds.ndim != 1 or not 1 <= kinds.size <= MAX_LAYERS:
        raise ValueError(f"kinds must be 1 to {MAX_LAYERS} layer names, got {kinds.dtype} of shape {kinds.shape}")
    layers: list[tuple[Any, ...]] = []
    expected = {"kinds"}
    width = inputs
    for i, kind in enumerate(str(k) for k in kinds):
        if kind not in _LAYER_KINDS:
            raise ValueError(f"kinds[{i}]: unknown layer {kind!r} (known: {', '.join(_LAYER_KINDS)})")
        if kind == "linear":
            expected |= {f"w{i}", f"b{i}"}
            for name in (f"w{i}", f"b{i}"):
                if name not in arrays:
                    raise ValueError(f"no {name} array for linear layer {i}")
            weight, bias = _float_array(f"w{i}", arrays, 2), _float_array(f"b{i}", arrays, 1)
            if weight.shape[0] != width or weight.shape[1] != bias.shape[0] or not 1 <= bias.shape[0] <= MAX_UNITS:
                raise ValueError(
                    f"w{i} {weight.shape} and b{i} {bias.shape} do not follow {width} inputs "
                    f"(w{i} must be ({width}, n) and b{i} (n,), n <= {MAX_UNITS})"
                )
            width = bias.shape[0]
            layers.append((kind, weight, bias))
        elif kind == "clip":
            expected |= {f"low{i}", f"high{i}"}
            for name in (f"low{i}", f"high{i}"):
                if name not in arrays:
                    raise ValueError(f"no {name} array for clip layer {i}")
            low, high = (_float_array(name, arrays, 0) for name in (f"low{i}", f"high{i}"))
            if not float(low) < float(high):
                raise ValueError(f"low{i} must be < high{i}, got {float(low)} and {float(high)}")
            layers.append((kind, float(low), float(high)))
        else:
            layers.append((kind,))
    unknown = sorted(set(arrays) - expected)
    if unknown:
        raise ValueError(f"arrays {', '.join(unknown)} belong to no layer")
    if not any(layer[0] == "linear" for layer in layers):
        raise ValueError("no linear layer")
    if width != 1:
        raise ValueError(f"an actor for other spaces ({inputs} observations -> {width} actions, expected 1)")
    return layers
