"""Pixel primitives of the frames, in NumPy alone: filled discs, round-ended thick lines and
triangles, clipped to the frame, and text in a built-in 5x7 bitmap font (no fonts on disk).
"""

from __future__ import annotations

import math

import numpy as np

_GLYPH_ROWS = {
    "0": (".###.", "#...#", "#..##", "#.#.#", "##..#", "#...#", ".###."),
    "1": ("..#..", ".##..", "..#..", "..#..", "..#..", "..#..", ".###."),
    "2": (".###.", "#...#", "....#", "...#.", "..#..", ".#...", "#####"),
    "3": ("#####", "...#.", "..#..", "...#.", "....#", "#...#", ".###."),
    "4": ("...#.", "..##.", ".#.#.", "#..#.", "#####", "...#.", "...#."),
    "5": ("#####", "#....", "####.", "....#", "....#", "#...#", ".###."),
    "6": ("..##.", ".#...", "#....", "####.", "#...#", "#...#", ".###."),
    "7": ("#####", "....#", "...#.", "..#..", ".#...", ".#...", ".#..."),
    "8": (".###.", "#...#", "#...#", ".###.", "#...#", "#...#", ".###."),
    "9": (".###.", "#...#", "#...#", ".####", "....#", "...#.", ".##.."),
    ".": (".....", ".....", ".....", ".....", ".....", ".##..", ".##.."),
    "-": (".....", ".....", ".....", "#####", ".....", ".....", "....."),
    "=": (".....", ".....", "#####", ".....", "#####", ".....", "....."),
    " ": (".....", ".....", ".....", ".....", ".....", ".....", "....."),
    "t": (".#...", ".#...", "###..", ".#...", ".#...", ".#..#", "..##."),
    "s": (".....", ".....", ".####", "#....", ".###.", "....#", "####."),
    "N": ("#...#", "#...#", "##..#", "#.#.#", "#..##", "#...#", "#...#"),
    "F": ("#####", "#....", "#....", "####.", "#....", "#....", "#...."),
}


_FONT_SCALE = 2  # a 5x7 glyph is too small to read on a 600x400 frame


# Each glyph carries one blank column on its right, the gap to the next one.
_GLYPHS = {
    char: np.repeat(
        np.repeat(
            np.array([[c == "#" for c in row + "."] for row in rows]),
            _FONT_SCALE,
            axis=0,
        ),
        _FONT_SCALE,
        axis=1,
    )
    for char, rows in _GLYPH_ROWS.items()
}


LINE_HEIGHT = (7 + 3) * _FONT_SCALE  # pixels from one text line to the next


def draw_text(frame: np.ndarray, text: str, row: int, col: int, colour) -> None:
    """Write ``text`` with its top-left corner at pixel (``row``, ``col``), clipped."""
    mask = np.hstack([_GLYPHS[c] for c in text])
    height, width, _ = frame.shape
    mask = mask[: max(height - row, 0), : max(width - col, 0)]
    frame[row : row + mask.shape[0], col : col + mask.shape[1]][mask] = colour


def _grid(frame: np.ndarray, c_min: float, c_max: float, r_min: float, r_max: float):
    """Clipped bounding box: its slices and its column and row coordinates, or None."""
    height, width, _ = frame.shape
    c0, c1 = max(math.floor(c_min), 0), min(math.ceil(c_max) + 1, width)
    r0, r1 = max(math.floor(r_min), 0), min(math.ceil(r_max) + 1, height)
    if c0 >= c1 or r0 >= r1:
        return None
    cols = np.arange(c0, c1, dtype=np.float64)[None, :]
    rows = np.arange(r0, r1, dtype=np.float64)[:, None]
    return (slice(r0, r1), slice(c0, c1)), cols, rows


def fill_disc(frame: np.ndarray, centre, radius: float, colour) -> None:
    """Filled disc of ``radius`` pixels around ``centre`` (column, row)."""
    cc, rc = centre
    box = _grid(frame, cc - radius, cc + radius, rc - radius, rc + radius)
    if box is None:
        return
    window, cols, rows = box
    frame[window][(cols - cc) ** 2 + (rows - rc) ** 2 <= radius * radius] = colour


def fill_segment(frame: np.ndarray, p0, p1, half_width: float, colour) -> None:
    """Thick line with round ends: pixels within ``half_width`` of segment p0-p1."""
    (c0, r0), (c1, r1) = p0, p1
    box = _grid(
        frame,
        min(c0, c1) - half_width,
        max(c0, c1) + half_width,
        min(r0, r1) - half_width,
        max(r0, r1) + half_width,
    )
    if box is None:
        return
    window, cols, rows = box
    dc, dr = c1 - c0, r1 - r0
    pc, pr = cols - c0, rows - r0
    t = np.clip((pc * dc + pr * dr) / max(dc * dc + dr * dr, 1e-12), 0.0, 1.0)
    near = (pc - t * dc) ** 2 + (pr - t * dr) ** 2 <= half_width * half_width
    frame[window][near] = colour


def fill_triangle(frame: np.ndarray, a, b, c, colour) -> None:
    """Filled triangle with corners ``a``, ``b``, ``c`` (column, row), any winding."""
    box = _grid(
        frame,
        min(a[0], b[0], c[0]),
        max(a[0], b[0], c[0]),
        min(a[1], b[1], c[1]),
        max(a[1], b[1], c[1]),
    )
    if box is None:
        return
    window, cols, rows = box

    def side(p, q):
        return (q[0] - p[0]) * (rows - p[1]) - (q[1] - p[1]) * (cols - p[0])

    s0, s1, s2 = side(a, b), side(b, c), side(c, a)
    inside = (s0 >= 0) & (s1 >= 0) & (s2 >= 0)
    inside |= (s0 <= 0) & (s1 <= 0) & (s2 <= 0)
    frame[window][inside] = colour
