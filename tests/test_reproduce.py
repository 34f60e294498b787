"""Tests of ``krang-env reproduce`` (krang_env.studies.reproduce): a quick end-to-end run and unit checks
of its helpers."""

from __future__ import annotations

import re

import numpy as np
import pytest

pytest.importorskip("matplotlib")
pytest.importorskip("scipy")

from krang_env.multisection import multisection  # noqa: E402
from krang_env.studies.reproduce import STUDIES, _resolve, main  # noqa: E402
from krang_env.studies.reproduce.common import REPORT_GAIN_NO_X, REPORT_LQR_GAIN, Context, fit_slope, fmt, md_table
from krang_env.studies.reproduce.response import _discrete_radius  # noqa: E402

EXPECTED_FIGURES = [
    "fig_4_1_uncontrolled.png",
    "fig_4_1_snapshots.png",
    "fig_4_2_impulse.png",
    "fig_4_2_snapshots.png",
    "fig_4_3_saturation.png",
    "fig_4_4_discrete.png",
    "fig_4_4_delay.png",
    "fig_4_5_1_kp_sweep.png",
    "fig_4_5_2_kd_sweep.png",
    "fig_4_5_2_kd_sweep_alt.png",
    "fig_4_6_gain_mesh.png",
    "fig_4_7_roa_boundary.png",
    "fig_4_7_table1.png",
    "fig_4_8_1_m_error.png",
    "fig_4_8_2_I_error.png",
    "fig_4_8_3_l_error.png",
    "fig_4_8_4_bias_without_position.png",
    "fig_4_8_4_bias_with_position.png",
    "fig_4_9_noise_2deg.png",
    "fig_4_9_noise_long.png",
    "fig_4_9_noise_3000N.png",
    "fig_4_9_noise_20deg.png",
    "fig_4_9_1_kalman.png",
]

SECTION_KEYS = [
    "4.1",
    "4.2",
    "4.3",
    "4.4",
    "4.4 (delay)",
    "4.5",
    "4.5.1",
    "4.5.2",
    "4.6",
    "4.7",
    "4.8",
    "4.8.1",
    "4.8.2",
    "4.8.3",
    "4.8.4",
    "4.9",
    "4.9.1",
]


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    assert main(["--out", str(out), "--quick"]) == 0
    return out


def test_quick_run_writes_every_figure(quick_report):
    for name in EXPECTED_FIGURES:
        path = quick_report / name
        assert path.is_file(), name
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        assert len(data) > 5000, name


def test_quick_report_names_every_study_and_figure(quick_report):
    text = (quick_report / "report.md").read_text()
    for key in SECTION_KEYS:
        assert any(
            line.lstrip("#").strip().startswith(key + " ") for line in text.splitlines() if line.startswith("#")
        ), key
    for name in EXPECTED_FIGURES:
        assert f"]({name})" in text, name
    assert "The report says" in text and "We measure" in text
    # No failed computation or formatting leaked into the report.
    assert re.search(r"\bnan\b", text, re.IGNORECASE) is None
    assert "{" not in text and "}" not in text


def test_only_runs_the_selected_studies(tmp_path):
    assert main(["--out", str(tmp_path), "--quick", "--only", "4.6"]) == 0
    text = (tmp_path / "report.md").read_text()
    assert "## 4.6 " in text and "## 4.2 " not in text
    assert (tmp_path / "fig_4_6_gain_mesh.png").is_file()
    assert not (tmp_path / "fig_4_2_impulse.png").exists()


def test_resolve_maps_subsections_to_studies():
    assert _resolve(None) == list(STUDIES)
    assert _resolve(["4.8.4", "4.5.1", "4.9.1", "4.2"]) == ["4.2", "4.5", "4.8", "4.9.1"]
    with pytest.raises(ValueError, match="--only: unknown study '5.1'"):
        _resolve(["5.1"])


def test_multisection_finds_known_thresholds():
    thresholds = np.array([0.123, 0.5, 0.987654])
    calls = []

    def ok(cand):
        calls.append(cand.shape)
        return cand < thresholds[:, None]

    lo, hi = multisection(ok, np.zeros(3), np.ones(3), points=15, rounds=4)
    assert np.all(lo <= thresholds) and np.all(thresholds <= hi)
    assert np.all(hi - lo <= 1.0 / 16**4 + 1e-12)
    # One vectorised call per round, all problems at once.
    assert calls == [(3, 15)] * 4


def test_multisection_keeps_bracket_when_all_inside_or_outside():
    lo, hi = multisection(lambda c: np.ones_like(c, dtype=bool), [0.0], [1.0], points=7, rounds=2)
    assert hi[0] == 1.0 and lo[0] == pytest.approx(1.0 - 1.0 / 64)
    lo, hi = multisection(lambda c: np.zeros_like(c, dtype=bool), [0.0], [1.0], points=7, rounds=2)
    assert lo[0] == 0.0 and hi[0] == pytest.approx(1.0 / 64)


def test_gains_of_4_2_match_the_report():
    import krang_env as ke

    A, B = ke.linearize(ke.KrangParams())
    K = np.asarray(ke.lqr(A, B, np.eye(4), 1.0)[0]).ravel()
    np.testing.assert_allclose(K, REPORT_LQR_GAIN, atol=1e-4)
    K0 = K.copy()
    K0[2] = 0.0
    np.testing.assert_allclose(K0, REPORT_GAIN_NO_X, atol=1e-4)


def test_context_gains(tmp_path):
    ctx = Context(out=str(tmp_path))
    np.testing.assert_allclose(ctx.K0, REPORT_GAIN_NO_X, atol=1e-4)
    assert ctx.K0[2] == 0.0 and ctx.K[2] == pytest.approx(-1.0, abs=1e-9)


def test_discrete_radius_brackets_the_instability(tmp_path):
    ctx = Context(out=str(tmp_path))
    assert _discrete_radius(ctx, 0.002) < 1.0
    assert _discrete_radius(ctx, 0.2) < 1.0
    assert _discrete_radius(ctx, 0.5) > 1.0


def test_fit_slope_and_formatting():
    x = np.array([0.5, 1.0, 2.0, 4.0])
    a, r2 = fit_slope(x, -0.8 * x)
    assert a == pytest.approx(-0.8) and r2 == pytest.approx(1.0)
    assert fmt(225.87148, 5) == "225.87"
    assert fmt(-3.6e-8) == "-3.6e-08"
    table = md_table(["a", "b"], [["|u| <= 50 A", 1.5]])
    assert "\\|u\\|" in table and table.count("\n") == 2


def test_the_delay_study_puts_the_delayed_threshold_below_the_undelayed_one(quick_report):
    """The one-period delay study: the delayed loop stops recovering at a shorter period than
    the undelayed one, and its linear threshold is the one of the sampled, delayed loop."""
    text = (quick_report / "report.md").read_text()
    line = next(x for x in text.splitlines() if x.startswith("- 4.4 with a one-period delay"))
    late, linear, plain = (float(v) for v in re.findall(r"([\d.]+) ms", line)[:3])
    assert 100.0 < linear < late < plain
