"""Tests of krang_env.envs.rendering: frames are taken apart by colour (PALETTE)."""

import math
import sys

import numpy as np
import pytest
from gymnasium.error import DependencyNotInstalled

from krang_env.envs.rendering import PALETTE, render_frame
from krang_env.envs.viewer import HumanViewer

R = 0.25  # m
L = 0.15  # m, so the drawn body is 0.45 m and the default scale 200 px/m holds
SCALE = 600 / 3.0  # px/m for the default width and view_width


def draw(phi=0.0, x=0.0, **kw):
    kw.setdefault("wheel_radius", R)
    kw.setdefault("com_height", L)
    return render_frame([phi, 0.0, x, 0.0], **kw)


def mask(frame, name):
    return np.all(frame == PALETTE[name], axis=-1)


def centroid(m):
    rows, cols = np.nonzero(m)
    assert rows.size > 0
    return cols.mean(), rows.mean()


def wheel_centre(frame):
    rows, cols = np.nonzero(mask(frame, "wheel"))
    return (cols.min() + cols.max()) / 2, (rows.min() + rows.max()) / 2


def ground_row(frame):
    full = np.nonzero(mask(frame, "ground_line").all(axis=1))[0]
    assert full.size > 0
    return full.max()


def tick_columns(frame):
    """Left edge of each tick, read just under the ground line."""
    row = mask(frame, "ground_line")[ground_row(frame) + 3]
    return np.nonzero(row & ~np.concatenate([[False], row[:-1]]))[0]


def test_shape_and_dtype():
    frame = draw()
    assert frame.shape == (400, 600, 3)
    assert frame.dtype == np.uint8
    assert draw(width=320, height=200).shape == (200, 320, 3)


def test_frames_are_independent_copies():
    frame = draw()
    frame[:] = 0
    assert draw().any()


def test_frame_changes_with_phi_and_x():
    base = draw()
    assert not np.array_equal(base, draw(phi=0.1))
    assert not np.array_equal(base, draw(x=0.1))


def test_camera_follows_wheel():
    for x in (-3.0, 0.0, 7.3):
        col, _ = wheel_centre(draw(x=x))
        assert col == pytest.approx((600 - 1) / 2, abs=1)


def test_ground_near_bottom():
    assert ground_row(draw()) == pytest.approx(0.85 * 400, abs=2)


def test_ticks_scroll_and_repeat_every_metre():
    def ticks_band(frame):
        g = ground_row(frame)
        return frame[g + 1 :]

    band = ticks_band(draw(x=0.0))
    assert not np.array_equal(band, ticks_band(draw(x=0.25)))
    # Minor ticks every 0.5 m and major ones every metre: the pattern repeats after 1 m.
    assert not np.array_equal(band, ticks_band(draw(x=0.5)))
    assert np.array_equal(band, ticks_band(draw(x=1.0)))


def test_ticks_move_opposite_to_the_robot():
    before = tick_columns(draw(x=0.0))
    after = tick_columns(draw(x=0.1))
    assert 4 <= before.size <= 8  # 3 m in view, a tick every 0.5 m
    shift = 0.1 * SCALE
    # Ticks that came in at the right edge have no counterpart before.
    for col in after[after + shift < 600 - 2]:
        assert np.min(np.abs(before - shift - col)) <= 1
    assert np.diff(before) == pytest.approx(0.5 * SCALE, abs=1)


@pytest.mark.parametrize("phi, side", [(0.3, 1), (-0.3, -1), (1.5, 1), (-2.5, -1)])
def test_body_leans_toward_positive_x_for_positive_phi(phi, side):
    frame = draw(phi=phi)
    wheel_col, _ = wheel_centre(frame)
    body_col, _ = centroid(mask(frame, "body"))
    com_col, _ = centroid(mask(frame, "com"))
    assert side * (body_col - wheel_col) > 2
    assert side * (com_col - wheel_col) > 2


def test_body_points_up_when_upright_and_down_when_hanging():
    up = draw(phi=0.0)
    _, axle_row = wheel_centre(up)
    com_col, com_row = centroid(mask(up, "com"))
    assert com_row == pytest.approx(axle_row - 3 * L * SCALE, abs=1.5)
    assert com_col == pytest.approx((600 - 1) / 2, abs=0.5)
    down = draw(phi=math.pi)
    _, axle_row = wheel_centre(down)
    assert centroid(mask(down, "com"))[1] > axle_row + 0.8 * 3 * L * SCALE


def test_body_length_parameter():
    frame = draw(body_length=0.2)
    _, axle_row = wheel_centre(frame)
    com_row = centroid(mask(frame, "com"))[1]
    assert com_row == pytest.approx(axle_row - 0.2 * SCALE, abs=1.5)


def test_spoke_turns_clockwise_as_the_wheel_rolls_forward():
    # The body leans up-left, clear of the right and bottom of the wheel.
    frame = draw(phi=-0.8, x=0.0)
    wheel_col, wheel_row = wheel_centre(frame)
    col, row = centroid(mask(frame, "spoke"))
    assert col > wheel_col + 10 and abs(row - wheel_row) < 3
    frame = draw(phi=-0.8, x=R * math.pi / 2)
    col, row = centroid(mask(frame, "spoke"))
    assert row > wheel_row + 10 and abs(col - wheel_col) < 3


def test_arrow_only_with_force():
    assert not mask(draw(force=0.0), "arrow").any()
    assert mask(draw(force=1e-3), "arrow").sum() > 30
    assert mask(draw(force=-1e-3), "arrow").sum() > 30


@pytest.mark.parametrize("force", [1000.0, -1000.0])
def test_arrow_points_along_signed_normal(force):
    sign = np.sign(force)
    upright = draw(force=force)
    com_col, com_row = centroid(mask(upright, "com"))
    col, row = centroid(mask(upright, "arrow"))
    assert sign * (col - com_col) > 10
    assert abs(row - com_row) < 1
    # Leaning forward, the normal (cos phi, -sin phi) tilts down on screen.
    tilted = draw(phi=0.5, force=force)
    com_col, com_row = centroid(mask(tilted, "com"))
    col, row = centroid(mask(tilted, "arrow"))
    assert sign * (col - com_col) > 10
    assert sign * (row - com_row) > 5


def test_arrow_length_grows_with_force_and_is_clamped():
    def extent(force):
        cols = np.nonzero(mask(draw(force=force), "arrow"))[1]
        return cols.max() - cols.min()

    assert extent(1000.0) < extent(4500.0) < extent(9000.0)
    assert extent(9000.0) == extent(50000.0)
    assert extent(9000.0) == pytest.approx(0.6 * SCALE, abs=3)


def test_time_text_in_top_left_corner():
    plain = draw()
    assert not mask(plain, "text").any()
    a = draw(time=1.234)
    b = draw(time=5.678)
    changed = np.any(a != plain, axis=-1)
    rows, cols = np.nonzero(changed)
    assert rows.size > 50
    assert rows.max() < 40 and cols.max() < 200
    assert not np.array_equal(a, b)
    assert np.array_equal(mask(a, "text"), changed)


def test_force_text_without_time():
    frame = draw(force=-250.0)
    rows, cols = np.nonzero(mask(frame, "text"))
    assert rows.size > 50
    assert rows.max() < 40 and cols.max() < 200


@pytest.mark.parametrize("com_height", [0.05, 0.15, 0.5, 2.0])
@pytest.mark.parametrize("phi", np.linspace(-math.pi, math.pi, 13))
def test_robot_stays_in_view(phi, com_height):
    frame = draw(phi=phi, com_height=com_height)
    robot = mask(frame, "body") | mask(frame, "com") | mask(frame, "wheel")
    assert mask(frame, "com").sum() > 10
    assert not robot[[0, -1], :].any() and not robot[:, [0, -1]].any()


@pytest.mark.parametrize("x", [1e300, -1e15, 123456.789])
def test_huge_positions_still_draw(x):
    frame = draw(x=x, time=-1e20, force=1e12)
    assert mask(frame, "wheel").any()
    assert mask(frame, "arrow").any()


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"state": [0.0, 0.0, 0.0]}, "state"),
        ({"state": [0.0, 0.0, 0.0, 0.0, 0.0]}, "state"),
        ({"state": [[0.0, 0.0], [0.0, 0.0]]}, "state"),
        ({"state": [math.nan, 0.0, 0.0, 0.0]}, "state"),
        ({"state": [0.0, 0.0, math.inf, 0.0]}, "state"),
        ({"state": ["a", 0.0, 0.0, 0.0]}, "state"),
        ({"state": None}, "state"),
        ({"wheel_radius": 0.0}, "wheel_radius"),
        ({"wheel_radius": -0.1}, "wheel_radius"),
        ({"wheel_radius": math.nan}, "wheel_radius"),
        ({"com_height": 0.0}, "com_height"),
        ({"com_height": math.inf}, "com_height"),
        ({"com_height": "0.1"}, "com_height"),
        ({"view_width": 0.0}, "view_width"),
        ({"view_width": -3.0}, "view_width"),
        ({"body_length": 0.0}, "body_length"),
        ({"force": math.nan}, "force"),
        ({"force": math.inf}, "force"),
        ({"time": math.nan}, "time"),
        ({"width": 0}, "width"),
        ({"width": 15}, "width"),
        ({"width": 5000}, "width"),
        ({"width": 600.0}, "width"),
        ({"width": True}, "width"),
        ({"height": -400}, "height"),
        ({"height": 4097}, "height"),
        ({"height": "400"}, "height"),
    ],
)
def test_invalid_inputs_name_the_argument(kwargs, name):
    args = {"state": [0.0, 0.0, 0.0, 0.0], "wheel_radius": R, "com_height": L}
    args.update(kwargs)
    state = args.pop("state")
    with pytest.raises(ValueError, match=name):
        render_frame(state, **args)


def test_size_bounds_are_inclusive():
    assert draw(width=16, height=16).shape == (16, 16, 3)
    assert draw(width=np.int64(4096), height=16).shape == (16, 4096, 3)


def test_human_viewer_needs_pygame(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)
    hint = r'pip install "krang-env\[human\]"'
    with pytest.raises(DependencyNotInstalled, match=hint):
        HumanViewer()


def test_human_viewer_shows_frames(monkeypatch):
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    viewer = HumanViewer()
    try:
        viewer.show(draw(time=0.0), fps=1000.0)
        viewer.show(draw(width=320, height=200), fps=1000.0)
        with pytest.raises(ValueError, match="frame"):
            viewer.show(np.zeros((10, 10), dtype=np.uint8), fps=30.0)
        with pytest.raises(ValueError, match="fps"):
            viewer.show(draw(), fps=0.0)
    finally:
        viewer.close()
    viewer.close()


def test_human_rendering_is_silent_without_a_display():
    pytest.importorskip("pygame")
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")}
    env.pop("XDG_RUNTIME_DIR", None)
    code = (
        "import gymnasium as gym, krang_env\n"
        "env = gym.make('KrangBalance-v0', render_mode='human')\n"
        "env.reset(seed=0)\n"
        "env.render()\n"
        "env.close()\n"
    )
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert done.stdout == "" and done.stderr == ""
