"""Drawing of Krang, the two-wheeled balancing robot, as an RGB frame.

The robot is a wheeled inverted pendulum: a wheel of radius ``r`` rolls on
flat ground at horizontal position ``x`` and a rigid body pivots at the axle,
tilted by ``phi`` from the vertical (positive ``phi`` leans toward ``+x``).
In world coordinates (metres, ground at height 0, ``y`` up) the axle is at
``(x, r)`` and the body's centre of mass at ``(x + l sin phi, r + l cos phi)``.

:func:`render_frame` draws one frame with numpy alone (no display, no fonts
on disk, no matplotlib), so it runs headless and fast enough for
``render_mode="rgb_array"`` at every step.  :class:`~krang_env.envs.viewer.HumanViewer`
puts such frames in a window with pygame, an optional dependency imported only there.

The picture follows the report's snapshots, a rod on a wheel: the camera
follows the wheel, the ground carries tick marks every 0.5 m (longer ones at
whole metres) that scroll as the robot moves, the wheel has a spoke so that
rolling shows, the body is a thick line from the axle to a dot at the centre
of mass, an arrow at the centre of mass shows the force, and a corner shows
the time (and the force) in a built-in bitmap font.
"""

from __future__ import annotations

import functools
import math
import numbers
import types

import numpy as np

from krang_env.envs.raster import LINE_HEIGHT, draw_text, fill_disc, fill_segment, fill_triangle

__all__ = ["PALETTE", "check_positive", "render_frame"]

#: RGB colour of each element of a frame; every element has its own colour,
#: so that a frame can be taken apart by colour (the tests do).
PALETTE = types.MappingProxyType(
    {
        "background": (246, 246, 241),
        "ground": (226, 222, 212),
        "ground_line": (88, 84, 76),
        "wheel": (58, 60, 70),
        "spoke": (222, 224, 230),
        "axle": (170, 172, 180),
        "body": (52, 104, 190),
        "com": (18, 38, 92),
        "arrow": (214, 40, 40),
        "text": (28, 28, 28),
    }
)

_MIN_SIZE, _MAX_SIZE = 16, 4096  # pixels; below 16 nothing is recognisable

# The arrow is 0.6 m long at 9000 N and no longer above it, so that a large
# force cannot push it far out of the frame.
_FORCE_FULL_SCALE = 9000.0  # N
_ARROW_FULL_LENGTH = 0.6  # m

_GROUND_FRACTION = 0.15  # of the height, below the ground surface
_TICK_SPACING = 0.5  # m
_EDGE_MARGIN = 14  # pixels kept free at the frame edges; covers the largest COM dot
_MAX_DOT_RADIUS = 12  # pixels


def render_frame(
    state,
    *,
    wheel_radius: float,
    com_height: float,
    force: float = 0.0,
    time: float | None = None,
    width: int = 600,
    height: int = 400,
    view_width: float = 3.0,
    body_length: float | None = None,
) -> np.ndarray:
    """Draw the robot in ``state`` as an RGB image.

    Args:
        state: ``[phi, phidot, x, xdot]`` in rad, rad/s, m, m/s; only the
            tilt ``phi`` and the wheel position ``x`` are drawn.
        wheel_radius: wheel radius ``r`` in m.
        com_height: distance ``l`` in m from the axle to the body's centre of
            mass; it sets the drawn body length when ``body_length`` is None.
        force: force in N drawn as an arrow at the centre of mass along the
            body's normal ``(cos phi, -sin phi)``, pointing toward ``+x`` for a
            positive force on an upright body; 0 draws no arrow.  The arrow is
            ``0.6 m * |force| / 9000 N`` long, at most 0.6 m, and never shorter
            than its head so that a small force still shows.
        time: simulation time in s written as ``t = 1.234 s`` in the top-left
            corner; None writes nothing.  A non-zero ``force`` is written
            there too, as ``F = -123.4 N``.
        width: frame width in pixels, 16 to 4096.
        height: frame height in pixels, 16 to 4096.
        view_width: width in m of the world shown; the camera follows the
            wheel, which stays in the middle column.  Ground ticks that would
            be closer than 4 pixels are left out.
        body_length: drawn length in m of the body, from the axle to the dot
            at the centre of mass; None means ``3 * com_height``, as in the
            report's animation, so that the body stands well clear of the
            wheel and its tilt reads at a glance.

    Returns:
        A new ``(height, width, 3)`` uint8 array.  The scale is
        ``width / view_width`` pixels per metre, reduced only where needed to
        keep the wheel and the whole body in view at any tilt ``|phi| <= pi``
        (a hanging body reaches below the ground, which is then raised from
        its usual place 15 % of the height above the bottom).

    Raises:
        ValueError: if an argument is out of range, naming the argument.
    """
    phi, x = _check_state(state)
    r = check_positive("wheel_radius", wheel_radius)
    com_height = check_positive("com_height", com_height)
    view_width = check_positive("view_width", view_width)
    length = 3.0 * com_height if body_length is None else check_positive("body_length", body_length)
    force = _check_finite("force", force)
    if time is not None:
        time = _check_finite("time", time)
    width = _check_size("width", width)
    height = _check_size("height", height)

    scale, ground = _layout(width, height, view_width, r, length)
    frame = _backdrop(width, height, ground).copy()
    _draw_ticks(frame, ground, scale, x)

    # Pixel coordinates are (column, row) with rows growing downward, so a
    # world direction (dx, dy) becomes (dx, -dy) on screen.
    centre_col = (width - 1) / 2.0
    axle = (centre_col, ground - r * scale)
    wheel_px = max(r * scale, 3.0)
    body_hw = min(max(0.015 * scale, 2.0), 6.0)
    dot_r = min(max(0.04 * scale, 2.0), float(_MAX_DOT_RADIUS))

    fill_disc(frame, axle, wheel_px, PALETTE["wheel"])
    # The wheel turns by -x / r as it rolls toward +x (clockwise on screen);
    # reducing x by whole turns first keeps the angle finite for a huge x / r.
    spoke_angle = -math.fmod(x, 2.0 * math.pi * r) / r
    spoke_end = (
        axle[0] + 0.85 * wheel_px * math.cos(spoke_angle),
        axle[1] - 0.85 * wheel_px * math.sin(spoke_angle),
    )
    fill_segment(frame, axle, spoke_end, max(0.12 * wheel_px, 1.0), PALETTE["spoke"])

    com = (
        axle[0] + length * scale * math.sin(phi),
        axle[1] - length * scale * math.cos(phi),
    )
    fill_segment(frame, axle, com, body_hw, PALETTE["body"])
    fill_disc(frame, axle, body_hw + 1.5, PALETTE["axle"])
    fill_disc(frame, com, dot_r, PALETTE["com"])
    if force != 0.0:
        _draw_arrow(frame, com, phi, force, scale, dot_r, body_hw)

    lines = []
    if time is not None:
        lines.append(f"t = {time:.3f} s")
    if force != 0.0:
        lines.append(f"F = {force:.1f} N")
    for i, line in enumerate(lines):
        draw_text(frame, line, 8 + i * LINE_HEIGHT, 8, PALETTE["text"])
    return frame


def _layout(width: int, height: int, view_width: float, r: float, length: float) -> tuple[float, int]:
    """Pixels per metre and the ground row for this frame and robot size."""
    # World extent the robot can reach, relative to the ground: the body
    # points straight up at phi = 0 and straight down at |phi| = pi.
    top = r + max(length, r)
    bottom = min(0.0, r - length)
    reach = max(length, r)
    # A fixed margin would leave nothing of a tiny frame.
    margin = min(_EDGE_MARGIN, min(width, height) // 8)
    scale = min(
        width / view_width,
        (height - 2 * margin) / (top - bottom),
        ((width - 1) / 2.0 - margin) / reach,
    )
    preferred = round(height * (1.0 - _GROUND_FRACTION))
    lowest = math.ceil(margin + top * scale)
    highest = math.floor(height - margin + bottom * scale)
    return scale, min(max(preferred, lowest), max(highest, lowest))


@functools.lru_cache(maxsize=8)
def _backdrop(width: int, height: int, ground: int) -> np.ndarray:
    """Sky, ground and ground line, which only the layout changes.

    Cached because filling a frame with a colour costs about 1 ms at
    600x400, most of a frame's budget, while copying a finished one is cheap.
    """
    frame = np.empty((height, width, 3), dtype=np.uint8)
    frame[:ground] = PALETTE["background"]
    frame[ground:] = PALETTE["ground"]
    frame[ground : ground + 2] = PALETTE["ground_line"]
    frame.flags.writeable = False
    return frame


def _draw_ticks(frame: np.ndarray, ground: int, scale: float, x: float) -> None:
    """Ticks under the ground line every 0.5 m, longer at whole metres."""
    height, width, _ = frame.shape
    colour = PALETTE["ground_line"]
    if _TICK_SPACING * scale < 4.0:
        return  # ticks this close merge into a band that shows no motion
    # Ticks are placed relative to x through its remainder so that a huge x
    # neither loses the tick pattern nor makes np.arange huge.
    phase = x % _TICK_SPACING
    first_major = round((x - phase) / _TICK_SPACING) % 2 == 0
    half_view = width / (2.0 * scale)
    n = math.ceil(half_view / _TICK_SPACING) + 1
    j = np.arange(-n, n + 1)
    cols = np.round((j * _TICK_SPACING - phase) * scale + (width - 1) / 2.0).astype(int)
    major = (j % 2 == 0) == first_major
    keep = (cols >= 0) & (cols < width - 1)
    for is_major, tick_len in ((False, 6), (True, 12)):
        c = cols[keep & (major == is_major)]
        rows = slice(ground + 2, min(ground + 2 + tick_len, height))
        frame[rows, c] = colour
        frame[rows, c + 1] = colour


def _draw_arrow(
    frame: np.ndarray,
    com: tuple[float, float],
    phi: float,
    force: float,
    scale: float,
    dot_r: float,
    body_hw: float,
) -> None:
    """Arrow from the edge of the COM dot along the body normal, signed by ``force``."""
    sign = 1.0 if force > 0 else -1.0
    # World direction (cos phi, -sin phi) is (cos phi, sin phi) on screen.
    dc, dr = sign * math.cos(phi), sign * math.sin(phi)
    head_len = min(max(0.06 * scale, 9.0), 18.0)
    head_hw = 0.6 * head_len
    length = max(
        _ARROW_FULL_LENGTH * min(abs(force) / _FORCE_FULL_SCALE, 1.0) * scale,
        1.5 * head_len,
    )
    start = (com[0] + (dot_r + 2.0) * dc, com[1] + (dot_r + 2.0) * dr)
    tip = (start[0] + length * dc, start[1] + length * dr)
    base = (tip[0] - head_len * dc, tip[1] - head_len * dr)
    colour = PALETTE["arrow"]
    fill_segment(frame, start, base, max(0.6 * body_hw, 1.5), colour)
    fill_triangle(
        frame,
        tip,
        (base[0] - head_hw * dr, base[1] + head_hw * dc),
        (base[0] + head_hw * dr, base[1] - head_hw * dc),
        colour,
    )


def _check_state(state) -> tuple[float, float]:
    """``(phi, x)`` from a state of four finite numbers."""
    try:
        arr = np.asarray(state, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"state must be 4 finite numbers, got {state!r}") from err
    if arr.shape != (4,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"state must be 4 finite numbers, got {state!r}")
    return float(arr[0]), float(arr[2])


def _check_finite(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    return value


def check_positive(name: str, value) -> float:
    """``value`` as a finite float > 0, or ``ValueError`` naming ``name``."""
    value = _check_finite(name, value)
    if value <= 0.0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return value


def _check_size(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not _MIN_SIZE <= int(value) <= _MAX_SIZE:
        raise ValueError(f"{name} must be an int from {_MIN_SIZE} to {_MAX_SIZE} pixels, got {value!r}")
    return int(value)
