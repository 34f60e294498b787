"""KrangParams: defaults from the report's MATLAB listing (section 4), overrides, copies,
equality, pickling, validation and immutability."""

from __future__ import annotations

import math
import pickle

import pytest

from krang_env import KrangParams

# The listing writes some values as arithmetic (2 * 0.85, 10 * 0.0254, 4.66 * (0.8 r)^2);
# evaluated in float64 they may differ from the literal in the last bit, nothing more.
LISTING_RTOL = 1e-15

R_WHEEL = 10 * 0.0254  # "r = 10 * 0.0254; % Wheel radius = 10 in"

# The MATLAB listing of section 4 (global names in the comments), plus the Coulomb
# coefficients of eq. 23, which the report's simulations leave out (0).
LISTING = {
    "wheel_mass": 9.32,  # M
    "body_mass": 135.18,  # m
    "viscous_friction": 0.8,  # b
    "body_inertia": 30.0,  # I
    "gravity": 9.8,  # g
    "com_height": 0.25,  # l
    "torque_per_amp": 2 * 0.85,  # TorquePerAmp = K_f
    "wheel_radius": R_WHEEL,  # r
    "wheel_inertia": 4.66 * (0.8 * R_WHEEL) ** 2,  # Iw
    "rotor_inertia": 1.6e-4,  # Im
    "gear_ratio": 15.0,  # eta
    "coulomb_kinetic": 0.0,  # mu_k
    "coulomb_static": 0.0,  # mu_s
}

FIELDS = tuple(LISTING)

# Fields that must be > 0 (a zero mass, length, inertia, torque constant or gear ratio makes
# the model degenerate) and those that may be 0 (friction off, or no gravity).
POSITIVE = (
    "wheel_mass",
    "body_mass",
    "body_inertia",
    "com_height",
    "torque_per_amp",
    "wheel_radius",
    "wheel_inertia",
    "rotor_inertia",
    "gear_ratio",
)
NON_NEGATIVE = ("viscous_friction", "gravity", "coulomb_kinetic", "coulomb_static")


def test_field_names_are_the_thirteen_in_declaration_order() -> None:
    assert set(POSITIVE) | set(NON_NEGATIVE) == set(FIELDS)
    assert KrangParams.fields == FIELDS
    assert KrangParams().fields == FIELDS


@pytest.mark.parametrize("name", FIELDS)
def test_defaults_are_the_listing_values(name: str) -> None:
    value = getattr(KrangParams(), name)
    assert isinstance(value, float)
    assert value == pytest.approx(LISTING[name], rel=LISTING_RTOL, abs=0.0)


def test_derived_defaults_spelled_out() -> None:
    p = KrangParams()
    assert p.wheel_radius == pytest.approx(0.254, rel=LISTING_RTOL)
    assert p.torque_per_amp == pytest.approx(1.7, rel=LISTING_RTOL)
    # 4.66 kg of wheel with its mass at 0.8 r: 4.66 * 0.2032^2 = 0.19241251840 kg m^2.
    assert p.wheel_inertia == pytest.approx(0.1924125184, rel=LISTING_RTOL)


def test_overrides_change_only_the_named_fields() -> None:
    p = KrangParams(body_mass=120.0, com_height=0.3, coulomb_static=0.2)
    assert (p.body_mass, p.com_height, p.coulomb_static) == (120.0, 0.3, 0.2)
    defaults = KrangParams()
    for name in FIELDS:
        if name not in ("body_mass", "com_height", "coulomb_static"):
            assert getattr(p, name) == getattr(defaults, name), name


def test_overrides_accept_ints_and_numpy_scalars() -> None:
    np = pytest.importorskip("numpy")
    p = KrangParams(gear_ratio=20, body_inertia=np.float64(25.5))
    assert p.gear_ratio == 20.0 and isinstance(p.gear_ratio, float)
    assert p.body_inertia == 25.5


def test_zero_is_accepted_where_the_field_may_be_zero() -> None:
    p = KrangParams(**{name: 0.0 for name in NON_NEGATIVE})
    for name in NON_NEGATIVE:
        assert getattr(p, name) == 0.0


def test_replace_returns_a_changed_copy_and_leaves_the_original() -> None:
    p = KrangParams(body_mass=100.0)
    q = p.replace(com_height=0.4, viscous_friction=0.0)
    assert isinstance(q, KrangParams)
    assert (q.body_mass, q.com_height, q.viscous_friction) == (100.0, 0.4, 0.0)
    assert (p.com_height, p.viscous_friction) == (0.25, 0.8)
    assert p.replace() == p
    assert p.replace() is not p


def test_to_dict_round_trip_in_field_order() -> None:
    p = KrangParams(wheel_mass=10.5, gear_ratio=12.0, coulomb_kinetic=0.05)
    d = p.to_dict()
    assert isinstance(d, dict)
    assert tuple(d) == FIELDS
    assert d["wheel_mass"] == 10.5 and d["gear_ratio"] == 12.0 and d["coulomb_kinetic"] == 0.05
    assert KrangParams(**d) == p
    assert d == {name: getattr(p, name) for name in FIELDS}
    assert KrangParams().to_dict() == pytest.approx(LISTING, rel=LISTING_RTOL)


def test_equality_is_field_by_field() -> None:
    assert KrangParams() == KrangParams()
    assert not (KrangParams() != KrangParams())
    assert KrangParams(body_mass=100.0) == KrangParams().replace(body_mass=100.0)
    for name in FIELDS:
        changed = KrangParams(**{name: LISTING[name] + 0.125})
        assert changed != KrangParams(), name
        assert not (changed == KrangParams()), name
    assert KrangParams() != LISTING  # a dict with the same values is not a KrangParams
    assert KrangParams() != None  # noqa: E711


def test_pickle_round_trip() -> None:
    p = KrangParams(body_mass=111.0, rotor_inertia=2e-4, coulomb_static=0.3)
    for protocol in range(2, pickle.HIGHEST_PROTOCOL + 1):
        q = pickle.loads(pickle.dumps(p, protocol=protocol))
        assert isinstance(q, KrangParams)
        assert q == p
        assert q.to_dict() == p.to_dict()


def test_repr_names_every_field() -> None:
    text = repr(KrangParams(body_mass=123.25))
    assert text.startswith("KrangParams(")
    for name in FIELDS:
        assert f"{name}=" in text, name
    assert "body_mass=123.25" in text


BAD_FOR_ALL = [math.nan, math.inf, -math.inf, -1.0, -1e-300]


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("bad", BAD_FOR_ALL, ids=lambda v: repr(v))
def test_invalid_value_raises_value_error_naming_the_field(name: str, bad: float) -> None:
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        KrangParams(**{name: bad})
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        KrangParams().replace(**{name: bad})


@pytest.mark.parametrize("name", POSITIVE)
def test_zero_raises_for_positive_fields(name: str) -> None:
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        KrangParams(**{name: 0.0})


def test_invalid_value_names_the_bad_field_among_good_ones() -> None:
    with pytest.raises(ValueError, match=r"\bcom_height\b") as info:
        KrangParams(body_mass=100.0, com_height=-0.25, gear_ratio=10.0)
    assert "body_mass" not in str(info.value) and "gear_ratio" not in str(info.value)


def test_unknown_field_raises_value_error_naming_it() -> None:
    with pytest.raises(ValueError, match="mass_of_body"):
        KrangParams(mass_of_body=1.0)  # type: ignore[call-arg]
    with pytest.raises(ValueError, match="wheelmass"):
        KrangParams().replace(wheelmass=1.0)  # type: ignore[call-arg]


@pytest.mark.parametrize("bad", ["135", None, [1.0], {"a": 1.0}, object()], ids=lambda v: type(v).__name__)
def test_non_number_raises_type_error(bad: object) -> None:
    with pytest.raises(TypeError, match=r"\bbody_mass\b"):
        KrangParams(body_mass=bad)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"\bbody_mass\b"):
        KrangParams().replace(body_mass=bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", FIELDS)
def test_instances_are_immutable(name: str) -> None:
    p = KrangParams()
    before = getattr(p, name)
    with pytest.raises(AttributeError):
        setattr(p, name, 1.0)
    with pytest.raises(AttributeError):
        delattr(p, name)
    assert getattr(p, name) == before


def test_no_new_attributes_and_unknown_attribute_lookup() -> None:
    p = KrangParams()
    with pytest.raises(AttributeError):
        p.mass = 1.0  # type: ignore[attr-defined]
    with pytest.raises(AttributeError, match="mass"):
        _ = p.mass  # type: ignore[attr-defined]
