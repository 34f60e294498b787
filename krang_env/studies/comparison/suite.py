"""The scenario groups of the comparison: the report's studies, posed the same way to every
controller.

A group pools the episodes of its scenarios. The modelling-error studies (4.8.1–4.8.3) enter
as their plant-side twins (:func:`krang_env.evaluation.scenarios.as_plant_error`): the controller is the
nominal one and the true plant is off, which is the same test for a gain designed on the
nominal model and for a policy trained on it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Union

from krang_env.evaluation.scenarios import Scenario, as_plant_error, get

__all__ = ["GROUPS", "REALISM_GROUPS", "SUITES", "suite"]

#: Group -> scenario names of the full suite.
GROUPS: dict[str, tuple[str, ...]] = {
    "nominal": ("nominal",),
    "kicks, 50 A": tuple(f"impulse_{f}N_saturated" for f in (500, 2000, 3000, 9000)),
    "kicks, no limit": tuple(f"impulse_{f}N" for f in (500, 2000, 3000, 9000)),
    "control period": tuple(f"period_{p}ms" for p in (10, 50, 100)),
    "initial tilt": tuple(f"tilt_{d}deg" for d in (5, 10, 15, 20, 25)),
    "plant error": tuple(
        f"model_{field}_{pct}pct" for field in ("body_mass", "body_inertia", "com_height") for pct in (20, 60, 140, 180)
    ),
    "COM bias": tuple(f"com_bias_{d}deg" for d in ("0.5", "1", "2", "5")),
    "phi noise": ("noise_2deg", "noise_5deg", "noise_20deg"),
    "phi noise, Kalman": ("noise_2deg_kalman", "noise_5deg_kalman", "noise_20deg_kalman"),
}

#: Group -> scenario names of the sweeps beyond the report (docs/realism.md): the gaps between
#: the report's model and a real robot.
REALISM_GROUPS: dict[str, tuple[str, ...]] = {
    "latency": tuple(f"latency_{ms}ms" for ms in (2, 20, 50, 100, 200, 300)),
    "motor": tuple(f"supply_{v}V" for v in (24, 12, 6, 5)),
    "sensors": (
        "encoder_64cpr",
        "encoder_4cpr",
        "imu_realistic",
        "imu_gyro_noise_30deg_s",
        "imu_gyro_noise_60deg_s",
        "sensor_period_100ms",
        "sensor_period_200ms",
        "sensor_period_500ms",
    ),
    "backlash": tuple(f"backlash_{d}deg" for d in ("0.5", "1", "2", "5")),
}

#: Suite -> group -> scenario names. ``quick`` keeps one hard case per group (the default
#: of ``krang-env compare``: a couple of minutes); ``full`` is the benchmark; ``realism`` the
#: sweeps beyond the report.
SUITES: dict[str, dict[str, tuple[str, ...]]] = {
    "full": GROUPS,
    "quick": {
        "nominal": ("nominal",),
        "kicks, 50 A": ("impulse_2000N_saturated", "impulse_9000N_saturated"),
        "initial tilt": ("tilt_20deg",),
        "plant error": ("model_body_mass_180pct", "model_com_height_60pct"),
        "COM bias": ("com_bias_2deg",),
        "phi noise": ("noise_5deg",),
    },
    "realism": REALISM_GROUPS,
}


def _scenario(name: str) -> Scenario:
    scenario = get(name)
    if "model_params" in scenario.policy_overrides:
        return as_plant_error(scenario)
    return scenario


def suite(name: Union[str, Mapping[str, Sequence[str]]] = "quick") -> dict[str, tuple[Scenario, ...]]:
    """The scenarios of a suite by group: a name of :data:`SUITES`, or a mapping of group names
    to scenario names."""
    if isinstance(name, str):
        if name not in SUITES:
            raise ValueError(
                f"suite must be one of {', '.join(SUITES)} or a mapping of groups to scenario names, got {name!r}"
            )
        name = SUITES[name]
    groups = {str(group): tuple(_scenario(n) for n in names) for group, names in name.items()}
    if not groups or not all(groups.values()):
        raise ValueError("suite must hold at least one group, each with at least one scenario")
    return groups
