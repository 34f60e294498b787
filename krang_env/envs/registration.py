"""The registered environment ids: the default task and variants for the report's studies."""

from __future__ import annotations

import math

import gymnasium

#: 10 s episodes at the default 2 ms control period.
MAX_EPISODE_STEPS = 5000

#: The IMU of ``KrangBalanceRealistic-v0`` (docs/realism.md gives each value's source): a MEMS
#: gyro (noise density 0.01 °/s/√Hz sampled at 500 Hz, a turn-on bias of up to ±0.57 °/s and
#: its random walk) and accelerometer, through a 0.5 s complementary filter.
REALISTIC_IMU: dict = {
    "sensor_tilt_tau": 0.5,
    "sensor_gyro_noise": 4e-3,
    "sensor_gyro_bias_walk": 1e-4,
    "sensor_gyro_bias_range": [-0.01, 0.01],
    "sensor_accel_noise": 5e-3,
}

#: The drive and encoders of ``KrangBalanceRealistic-v0``: a latency of 0.5–1.5 control periods
#: (reading, computing and sending a command within a 2 ms loop), the assumed 0.3 ms current
#: loop, a bus of two 12 V lead-acid batteries from discharged to charged (21.6–25.4 V), and a
#: 1024-line quadrature encoder (4096 counts) on each motor behind the gear η = 15, and a gear
#: play of 0.25–0.5° at the wheel (15–30 arc-minutes, the rated backlash of a 15:1 planetary
#: gearhead of this size; the report gives none).
REALISTIC_DRIVE: dict = {
    "action_delay_range": [0.5, 1.5],
    "current_time_constant": 3e-4,
    "supply_voltage_range": [21.6, 25.4],
    "sensor_encoder_cpr": 61440,
    "backlash_range": [0.0044, 0.0087],
}

#: id -> (keyword arguments, what the variant studies). The README's variants table lists these.
#: The keyword arguments are JSON values (lists, not tuples), so that an id's spec survives
#: Gymnasium's JSON round trip (``EnvSpec.to_json`` / ``from_json``) unchanged.
VARIANTS: dict[str, tuple[dict, str]] = {
    "KrangBalance-v0": ({}, "the nominal task: ±50 A saturation, one kick of up to 2000 N, exact sensors"),
    "KrangBalanceNoisy-v0": (
        {"noise_std": [math.radians(2.0), 0.0, 0.0, 0.0]},
        "2° Gaussian noise on the measured phi (section 4.9)",
    ),
    "KrangBalanceBiased-v0": (
        {"phi_bias": math.radians(2.0)},
        "a 2° error in the estimated COM, i.e. a constant bias on phi (section 4.8.4)",
    ),
    "KrangBalanceRandomized-v0": (
        {"param_ranges": {"body_mass": [0.8, 1.2], "body_inertia": [0.8, 1.2], "com_height": [0.8, 1.2]}},
        "true m, I and l drawn per episode within ±20 % of nominal (section 4.8)",
    ),
    "KrangBalanceUnsaturated-v0": (
        {"max_current": None},
        "no current limit, actions in ±200 A (section 4.2 before 4.3)",
    ),
    "KrangBalanceHardKicks-v0": (
        {"kick_magnitude": [2000.0, 9000.0]},
        "kicks of 2000–9000 N against the 50 A limit (section 4.3)",
    ),
    "KrangBalance20ms-v0": (
        {"action_repeat": 10},
        "the nominal task deciding every 20 ms: each action is held for 10 control periods of 2 ms (500 steps)",
    ),
    "KrangBalanceRobust-v0": (
        {
            "kick_magnitude": [0.0, 20000.0],
            "initial_state_range": [0.4, 0.0, 0.0, 0.0],
            "param_ranges": {"body_mass": [0.5, 2.0], "body_inertia": [0.5, 2.0], "com_height": [0.5, 2.0]},
            "noise_std_range": [[0.0, math.radians(5.0)], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]],
            "phi_bias_range": [-math.radians(3.0), math.radians(3.0)],
        },
        "a training distribution covering the evaluation suite: per episode a kick of up to 20 kN (time in "
        "1–8 s, either sign), a start tilt of up to 0.4 rad, m, I and l × U(0.5, 2), a phi noise std of "
        "0–5° and a COM bias of ±3°, all drawn under the episode's seed",
    ),
    "KrangBalanceRealistic-v0": (
        {**REALISTIC_DRIVE, **REALISTIC_IMU},
        "the nominal task on a robot as built: a latency of 0.5–1.5 periods, a 0.3 ms current loop, a "
        "21.6–25.4 V bus with back-EMF, 0.25–0.5° of gear backlash, wheel encoders of 61,440 counts per "
        "revolution and an IMU (gyro noise, bias and its walk, accelerometer noise) through a 0.5 s "
        "complementary filter (docs: A robot as built)",
    ),
}


def max_episode_steps(env_id: str) -> int:
    """The registered step limit of a Krang id: 10 s of decisions (``action_repeat`` control
    periods each)."""
    kwargs, _ = VARIANTS[env_id]
    return MAX_EPISODE_STEPS // int(kwargs.get("action_repeat", 1))


def register_envs() -> None:
    """Register every id (idempotent: re-registering an existing id is skipped)."""
    for env_id, (kwargs, _) in VARIANTS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="krang_env.envs:KrangBalanceEnv",
            vector_entry_point="krang_env.envs:KrangBalanceVectorEnv",
            max_episode_steps=max_episode_steps(env_id),
            kwargs=kwargs,
        )
