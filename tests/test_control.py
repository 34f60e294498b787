"""LQR tools: the report's gain, agreement of ``lqr``/``dlqr``/``discretize`` with
python-control and scipy on random systems, Riccati residuals, closed-loop eigenvalues,
output shapes, and argument validation."""

from __future__ import annotations

import re

import numpy as np
import pytest

control = pytest.importorskip("control")
scipy_linalg = pytest.importorskip("scipy.linalg")
scipy_signal = pytest.importorskip("scipy.signal")
scipy_optimize = pytest.importorskip("scipy.optimize")

from krang_env import discretize, dlqr, linearize, lqr  # noqa: E402

# Section 4.2 prints K to 4 decimals: agreement to half a unit of the 4th decimal.
REPORT_GAIN = np.array([-225.8715, -70.5301, -1.0000, -7.8310])
REPORT_GAIN_TOL = 5e-5

# Two independent Riccati solvers agree to about cond(S) * eps; the random systems below have
# cond(S) up to ~1e6, so up to ~1e-10 relative (Frobenius). 1e-7 leaves margin; a wrong
# formula (a transposed B, a missing R^-1) is off by O(1).
RICCATI_RTOL = 1e-7

# The Riccati residual of a backward-stable solution is at rounding level relative to the
# size of the equation's terms.
RESIDUAL_RTOL = 1e-11

# The matrix exponential by Pade scaling and squaring agrees with scipy's (the same method) to
# ~1e-15 relative; 1e-12 leaves room for the extra squarings at large ||A|| dt.
EXPM_RTOL = 1e-12

# Eigenvalues of A - B K computed by two eigen-solvers: the perturbation bound is
# cond(V) * eps * ||A - BK||; 1e-8 relative to the largest modulus is far above it here.
EIG_RTOL = 1e-8

NUM_SYSTEMS = 20


def rel_err(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.linalg.norm(got - want) / np.linalg.norm(want))


def random_problem(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """A random (generically controllable, hence stabilisable) pair with Q > 0 and R > 0."""
    n = int(rng.integers(2, 7))
    m = int(rng.integers(1, 4))
    a = rng.standard_normal((n, n))
    b = rng.standard_normal((n, m))
    g = rng.standard_normal((n, n))
    q = g @ g.T / n + 0.1 * np.eye(n)
    h = rng.standard_normal((m, m))
    r = h @ h.T / m + 0.5 * np.eye(m)
    return a, b, q, r


def problems(seed: int) -> list[tuple[np.ndarray, ...]]:
    rng = np.random.default_rng(seed)
    return [random_problem(rng) for _ in range(NUM_SYSTEMS)]


def assert_same_spectrum(got: np.ndarray, want: np.ndarray) -> None:
    """Equal as multisets, matched by an optimal assignment (robust to ordering)."""
    assert got.shape == want.shape
    cost = np.abs(got[:, None] - want[None, :])
    rows, cols = scipy_optimize.linear_sum_assignment(cost)
    scale = max(np.abs(want).max(), 1.0)
    assert cost[rows, cols].max() <= EIG_RTOL * scale, (got, want)


def assert_sorted(e: np.ndarray) -> None:
    """Sorted by real part, then imaginary part."""
    keys = list(zip(e.real, e.imag))
    assert keys == sorted(keys), e


def test_report_gain() -> None:
    k, s, e = lqr(*linearize(), np.eye(4), 1)
    assert k.shape == (1, 4)
    np.testing.assert_allclose(k[0], REPORT_GAIN, rtol=0, atol=REPORT_GAIN_TOL)
    assert np.all(e.real < 0)
    # python-control computes the same gain.
    k_ref, s_ref, _ = control.lqr(*linearize(), np.eye(4), 1)
    assert rel_err(k, k_ref) < RICCATI_RTOL
    assert rel_err(s, s_ref) < RICCATI_RTOL


def test_lqr_matches_python_control_and_scipy() -> None:
    for a, b, q, r in problems(2024):
        k, s, e = lqr(a, b, q, r)
        k_ref, s_ref, e_ref = control.lqr(a, b, q, r)
        s_scipy = scipy_linalg.solve_continuous_are(a, b, q, r)
        assert rel_err(k, k_ref) < RICCATI_RTOL
        assert rel_err(s, s_ref) < RICCATI_RTOL
        assert rel_err(s, s_scipy) < RICCATI_RTOL
        assert rel_err(k, np.linalg.solve(r, b.T @ s_scipy)) < RICCATI_RTOL
        assert_same_spectrum(e, np.asarray(e_ref, dtype=complex))


def test_lqr_riccati_residual_and_closed_loop() -> None:
    for a, b, q, r in problems(7):
        k, s, e = lqr(a, b, q, r)
        np.testing.assert_array_equal(s, s.T)
        assert np.linalg.eigvalsh(s).min() > 0  # Q > 0 makes S positive definite
        sbr = s @ b @ np.linalg.solve(r, b.T @ s)
        residual = a.T @ s + s @ a - sbr + q
        scale = 2 * np.linalg.norm(a.T @ s) + np.linalg.norm(sbr) + np.linalg.norm(q)
        assert np.linalg.norm(residual) < RESIDUAL_RTOL * scale
        np.testing.assert_allclose(k, np.linalg.solve(r, b.T @ s), rtol=1e-12, atol=1e-12 * np.abs(k).max())
        assert_same_spectrum(e, np.linalg.eigvals(a - b @ k))
        assert np.all(e.real < 0)
        assert_sorted(e)


def test_dlqr_matches_python_control_and_scipy() -> None:
    rng = np.random.default_rng(99)
    for a, b, q, r in problems(31):
        ad, bd = discretize(a, b, float(rng.uniform(0.01, 0.5)))
        k, s, e = dlqr(ad, bd, q, r)
        k_ref, s_ref, e_ref = control.dlqr(ad, bd, q, r)
        s_scipy = scipy_linalg.solve_discrete_are(ad, bd, q, r)
        assert rel_err(k, k_ref) < RICCATI_RTOL
        assert rel_err(s, s_ref) < RICCATI_RTOL
        assert rel_err(s, s_scipy) < RICCATI_RTOL
        assert_same_spectrum(e, np.asarray(e_ref, dtype=complex))


def test_dlqr_on_raw_random_pairs_residual_and_closed_loop() -> None:
    """dlqr on (A, B) used directly as a discrete system (often unstable: |eig| > 1)."""
    for a, b, q, r in problems(5):
        k, s, e = dlqr(a, b, q, r)
        s_scipy = scipy_linalg.solve_discrete_are(a, b, q, r)
        assert rel_err(s, s_scipy) < RICCATI_RTOL
        np.testing.assert_array_equal(s, s.T)
        gram = r + b.T @ s @ b
        cross = a.T @ s @ b
        residual = a.T @ s @ a - s - cross @ np.linalg.solve(gram, cross.T) + q
        scale = np.linalg.norm(a.T @ s @ a) + np.linalg.norm(s) + np.linalg.norm(q)
        assert np.linalg.norm(residual) < RESIDUAL_RTOL * scale
        assert rel_err(k, np.linalg.solve(gram, b.T @ s @ a)) < 1e-10
        assert_same_spectrum(e, np.linalg.eigvals(a - b @ k))
        assert np.all(np.abs(e) < 1)
        assert_sorted(e)


def test_discretize_matches_scipy_zoh() -> None:
    rng = np.random.default_rng(17)
    for a, b, _, _ in problems(3):
        n, m = b.shape
        for dt in (float(rng.uniform(1e-3, 0.1)), float(rng.uniform(0.5, 3.0))):  # the second needs squarings
            ad, bd = discretize(a, b, dt)
            ad_ref, bd_ref, _, _, _ = scipy_signal.cont2discrete((a, b, np.eye(n), np.zeros((n, m))), dt, method="zoh")
            assert ad.shape == (n, n) and bd.shape == (n, m)
            assert rel_err(ad, ad_ref) < EXPM_RTOL
            assert rel_err(bd, bd_ref) < EXPM_RTOL


def test_discretize_of_krang_model_with_its_integrator() -> None:
    a, b = linearize()  # singular A (x is a pure integrator)
    ad, bd = discretize(a, b, 0.002)
    ad_ref, bd_ref, _, _, _ = scipy_signal.cont2discrete((a, b, np.eye(4), np.zeros((4, 1))), 0.002, method="zoh")
    assert rel_err(ad, ad_ref) < EXPM_RTOL and rel_err(bd, bd_ref) < EXPM_RTOL
    k, _, e = dlqr(ad, bd, np.eye(4), 1)
    assert k.shape == (1, 4) and np.all(np.abs(e) < 1)


@pytest.mark.parametrize("n,m", [(1, 1), (2, 1), (4, 1), (3, 2), (6, 3)])
@pytest.mark.parametrize("solver", [lqr, dlqr], ids=["lqr", "dlqr"])
def test_output_shapes_and_dtypes(solver, n: int, m: int) -> None:
    rng = np.random.default_rng(n * 10 + m)
    a = rng.standard_normal((n, n)) * 0.5
    b = rng.standard_normal((n, m))
    k, s, e = solver(a, b, np.eye(n), np.eye(m))
    assert k.shape == (m, n) and k.dtype == np.float64
    assert s.shape == (n, n) and s.dtype == np.float64
    assert e.shape == (n,) and e.dtype == np.complex128


def test_scalars_and_lists_are_accepted_python_control_style() -> None:
    k, s, e = lqr([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), 1)
    np.testing.assert_allclose(k, [[1.0, np.sqrt(3.0)]], rtol=1e-12)  # double integrator, closed form
    np.testing.assert_allclose(np.sort_complex(e), [(-np.sqrt(3) - 1j) / 2, (-np.sqrt(3) + 1j) / 2], rtol=1e-12)
    k1, s1, _ = dlqr(1.0, 1.0, 1.0, 1.0)
    golden = (1 + np.sqrt(5)) / 2  # S solves S = S - S^2 / (1 + S) + 1
    assert k1.shape == (1, 1) and s1[0, 0] == pytest.approx(golden, rel=1e-12)


# ---- validation --------------------------------------------------------------------------

ARGS = ("A", "B", "Q", "R", "dt")


def first_argument_named(message: str) -> str | None:
    """The first of A, B, Q, R, dt mentioned as a word: the argument a message is about."""
    found = [(m.start(), name) for name in ARGS for m in re.finditer(rf"(?<![\w]){name}(?![\w])", message)]
    return min(found)[1] if found else None


def valid() -> dict[str, np.ndarray]:
    return {
        "A": np.array([[0.0, 1.0], [0.0, 0.0]]),
        "B": np.array([[0.0], [1.0]]),
        "Q": np.eye(2),
        "R": np.array([[1.0]]),
    }


def with_nan(x: np.ndarray) -> np.ndarray:
    x = x.astype(float).copy()
    x.flat[0] = np.nan
    return x


INVALID = {
    "A not square": ("A", {"A": np.zeros((2, 3))}),
    "A 3-D": ("A", {"A": np.zeros((2, 2, 2))}),
    "A empty": ("A", {"A": np.zeros((0, 0))}),
    "B wrong rows": ("B", {"B": np.zeros((3, 1))}),
    "Q wrong size": ("Q", {"Q": np.eye(3)}),
    "R wrong size": ("R", {"R": np.eye(2)}),
    "A NaN": ("A", {"A": with_nan(valid()["A"])}),
    "B NaN": ("B", {"B": with_nan(valid()["B"])}),
    "Q NaN": ("Q", {"Q": with_nan(valid()["Q"])}),
    "R inf": ("R", {"R": np.array([[np.inf]])}),
    "Q not symmetric": ("Q", {"Q": np.array([[1.0, 0.1], [0.0, 1.0]])}),
    "Q indefinite": ("Q", {"Q": np.array([[1.0, 0.0], [0.0, -0.5]])}),
    "R zero": ("R", {"R": np.array([[0.0]])}),
    "R negative": ("R", {"R": np.array([[-1.0]])}),
    "R indefinite (2 inputs)": ("R", {"B": np.eye(2), "R": np.array([[1.0, 2.0], [2.0, 1.0]])}),
    "R not symmetric (2 inputs)": ("R", {"B": np.eye(2), "R": np.array([[1.0, 0.0], [0.5, 1.0]])}),
}


@pytest.mark.parametrize("case", list(INVALID))
@pytest.mark.parametrize("solver", [lqr, dlqr], ids=["lqr", "dlqr"])
def test_invalid_arguments_raise_value_error_naming_the_argument(solver, case: str) -> None:
    name, changes = INVALID[case]
    args = {**valid(), **changes}
    with pytest.raises(ValueError) as info:
        solver(args["A"], args["B"], args["Q"], args["R"])
    message = str(info.value)
    assert first_argument_named(message) == name, message


@pytest.mark.parametrize("solver", [lqr, dlqr], ids=["lqr", "dlqr"])
def test_unstabilisable_pair_raises_value_error(solver) -> None:
    # Mode 2 (eigenvalue 2: unstable in both senses) is not reachable from the input.
    with pytest.raises(ValueError, match="stabilis") as info:
        solver(np.diag([1.0, 2.0]), [[1.0], [0.0]], np.eye(2), 1.0)
    assert re.search(r"\bA\b", str(info.value)) and re.search(r"\bB\b", str(info.value))


@pytest.mark.parametrize("dt", [0.0, -0.1, np.nan, np.inf])
def test_discretize_rejects_bad_dt(dt: float) -> None:
    a, b = valid()["A"], valid()["B"]
    with pytest.raises(ValueError) as info:
        discretize(a, b, dt)
    assert first_argument_named(str(info.value)) == "dt", str(info.value)


@pytest.mark.parametrize(
    "name,a,b",
    [
        ("A", np.zeros((2, 3)), np.zeros((2, 1))),
        ("A", [[np.nan, 0.0], [0.0, 0.0]], np.zeros((2, 1))),
        ("B", np.zeros((2, 2)), np.zeros((3, 1))),
        ("B", np.zeros((2, 2)), [[np.inf], [0.0]]),
    ],
)
def test_discretize_rejects_bad_matrices(name: str, a, b) -> None:
    with pytest.raises(ValueError) as info:
        discretize(a, b, 0.01)
    assert first_argument_named(str(info.value)) == name, str(info.value)
