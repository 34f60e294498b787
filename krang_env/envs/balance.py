"""KrangBalance: keep Krang, a two-wheeled balancing robot, upright."""

from __future__ import annotations

import copy
import importlib.util
from typing import Any, Optional

import gymnasium as gym
import numpy as np

from krang_env._core import Batch
from krang_env.checks import check_seed
from krang_env.envs.batch_slot import slot_frame, slot_info
from krang_env.envs.snapshot import check_snapshot, np_random_state, restore_np_random, snapshot
from krang_env.envs.task import build_task_config, check_options, native_seed, single_spaces
from krang_env.envs.viewer import HumanViewer

#: The render modes this install can serve: "human" needs pygame (the ``human`` extra), and
#: Gymnasium's checker opens every declared mode.
RENDER_MODES = (["human"] if importlib.util.find_spec("pygame") is not None else []) + ["rgb_array"]


class KrangBalanceEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    Krang is a two-wheeled balancing robot, modelled as in the report "Towards Stable
    Balancing" (sections 3 and 4) as a wheeled inverted pendulum: a wheel of radius r rolling
    on flat ground and a body pivoting on its axle, with its centre of mass a distance l above
    the axle. A motor between the two drives the wheel. The goal is to keep the body upright
    by commanding the motor current, despite kicks, measurement noise and an imperfectly
    known model. The nonlinear equations (eq. 13, 16, 19) are integrated in Rust with RK4,
    the current held constant over each 2 ms control period, as on the real robot.

    ## Action Space

    A `Box(-max_current, max_current, (1,), float32)`: the commanded motor current in A. The
    applied current is the command clipped to ±`max_current` (50 A by default, section 4.3);
    with `max_current=None` there is no saturation and the Box is ±200 A. A positive current
    drives the wheel toward +x and tips the body back.

    ## Observation Space

    A `Box(-inf, inf, (4,), float32)`: the *measured* state, i.e. the true state plus
    Gaussian noise of std `noise_std` per component, plus `phi_bias` on phi. With
    `noise_std_range` (a `(low, high)` per component, instead of `noise_std`) and
    `phi_bias_range` (`(low, high)` in rad, instead of `phi_bias`) each episode draws its own
    std and bias uniformly at reset (seeded, like the plant and the kick); `env.noise_std`
    and `env.phi_bias` give the current episode's values.

    | Num | Observation                 | Unit  | Min  | Max |
    |-----|-----------------------------|-------|------|-----|
    | 0   | phi: body tilt from upright | rad   | -inf | inf |
    | 1   | phidot: tilt rate           | rad/s | -inf | inf |
    | 2   | x: wheel position           | m     | -inf | inf |
    | 3   | xdot: wheel speed           | m/s   | -inf | inf |

    phi is positive when the body leans toward +x. The episode ends (see below) once |phi|
    passes `phi_limit`, so in practice phi stays within about ±0.5 rad.

    ## Rewards

    `r = 1 - min((sᵀQs + R u²) / cost_scale, 1)` per control period, with the true state s,
    the applied current u, and by default Q = I and R = 1 (the LQR weights of section 4.2) and
    cost_scale = 2500 = R·(50 A)² (`reward_state_weights`, `reward_current_weight` and
    `reward_cost_scale` change them). So r is in [0, 1]: the 1 is a survival term (falling,
    which ends the episode, is never better than staying up), and while the clip is inactive
    maximising the return minimises the quadratic cost that LQR minimises. With
    `action_repeat = k` a step's reward is the sum over its k periods, so that an episode's
    return stays comparable with the 2 ms task.

    ## Starting State

    phi uniform in ±`initial_state_range[0]` (±0.05 rad by default), the other components
    uniform in their (by default zero) ranges. By default each episode holds one kick: a force
    at the centre of mass, along the body's normal, of magnitude uniform in
    `kick_magnitude` (0–2000 N), random sign, starting uniformly in `kick_start` (1–8 s),
    lasting `kick_duration` (0.1 s), as in section 4.2. `reset(options=...)` fixes any of
    these: `{"initial_state": [phi, phidot, x, xdot], "impulse": (force_N, start_s,
    duration_s) or None, "params": KrangParams(...)}`.

    ## Episode End

    1. Termination: |phi| > `phi_limit` (0.5 rad ≈ 28.6° by default: past the report's
       largest recoverable tilt, 21.8°, section 4.7) — the body has fallen.
    2. Termination: |x| > `x_limit`, when one is set (none by default).
    3. Termination: the physics diverged — a state component is not finite or beyond 1e30
       (SI units; possible only with a huge kick or current). The step then reports
       `info["diverged"] = True` and reward 0, and the env keeps its last state within that
       bound, so the observation (that state, measured) is a finite float32.
    4. Truncation: after 5000 steps (10 s at 2 ms), by `max_episode_steps` of the
       registration. It counts env steps (decisions), as in Gymnasium: a 10 s episode at
       `action_repeat=10` is `max_episode_steps=500`.

    Stepping before the first `reset()`, or after the episode terminated, raises a
    `RuntimeError`: reset first (as Gymnasium's `OrderEnforcing` asks of a wrapped env).

    Under `action_repeat = k` the commanded current is held for k control periods; the
    termination conditions are checked after every period and the step stops at the first
    that terminates. Kicks act exactly as if the current had been commanded every period;
    the observation (and its noise) is drawn once, at the end of the step, and `info`
    reports the last period's current, force and time.

    ## Arguments

    The task arguments are the keywords of the core's `krang_env.TaskConfig`, which checks
    them (a `ValueError` naming the argument and its valid range, a `TypeError` for a wrong
    type) and owns their defaults: `krang_env.TaskConfig.defaults()`.

    | Argument                | Type               | Default         | Meaning |
    |-------------------------|--------------------|-----------------|---------|
    | `render_mode`           | str or None        | None            | "rgb_array" or "human" |
    | `params`                | KrangParams        | report's values | nominal plant |
    | `control_period`        | float (s)          | 0.002           | current held this long (section 4.4) |
    | `max_current`           | float (A) or None  | 50.0            | saturation (section 4.3) |
    | `phi_limit`             | float (rad)        | 0.5             | termination tilt |
    | `x_limit`               | float (m) or None  | None            | termination distance |
    | `initial_state_range`   | 4 floats           | (0.05, 0, 0, 0) | uniform half-widths of the start state |
    | `noise_std`             | 4 floats           | (0, 0, 0, 0)    | measurement noise std per component (4.9) |
    | `phi_bias`              | float (rad)        | 0.0             | COM-estimation error on phi (section 4.8.4) |
    | `noise_std_range`       | (4, 2) floats      | None            | per-episode std, (low, high) per component |
    | `phi_bias_range`        | (float, float) (rad) | None          | per-episode bias on phi, in (low, high) |
    | `kick_probability`      | float              | 1.0             | chance of a kick per episode; 0 disables kicks |
    | `kick_magnitude`        | (float, float) (N) | (0, 2000)       | kick force range |
    | `kick_start`            | (float, float) (s) | (1, 8)          | kick start range |
    | `kick_duration`         | float (s)          | 0.1             | kick length |
    | `param_ranges`          | dict               | None            | field -> (low, high) factor on the plant (4.8) |
    | `max_substep`           | float (s)          | 0.001           | longest RK4 substep |
    | `action_repeat`         | int                | 1               | periods each step holds the current, >= 1 |
    | `reward_state_weights`  | 4 floats           | (1, 1, 1, 1)    | diagonal of Q in the reward (>= 0) |
    | `reward_current_weight` | float (1/A²)       | 1.0             | R in the reward (>= 0) |
    | `reward_cost_scale`     | float              | 2500.0          | cost where the reward is 0: R·(50 A)² |
    | `sensor_period`         | int                | 1               | control periods per sensor sample, held between |
    | `sensor_encoder_cpr`    | int or None        | None            | encoder counts per wheel turn (x, xdot) |
    | `sensor_tilt_tau`       | float (s) or None  | None            | IMU on: complementary filter's constant |
    | `sensor_gyro_noise`     | float (rad/s)      | 0.0             | gyro white noise std per sample |
    | `sensor_gyro_bias_walk` | float (rad/s/√s)   | 0.0             | gyro bias random-walk std |
    | `sensor_gyro_bias_range`| (float, float)     | None            | gyro bias at reset, rad/s, uniform |
    | `sensor_accel_noise`    | float (rad)        | 0.0             | accelerometer tilt noise std per sample |
    | `action_delay`          | float (periods)    | 0.0             | latency of the command, in [0, 250] |
    | `action_delay_range`    | (float, float)     | None            | per-episode latency, (low, high) periods |
    | `current_time_constant` | float (s)          | 0.0             | current-loop lag tau, in [0, 1]; 0: none |
    | `supply_voltage`        | float (V) or None  | None            | bus voltage: back-EMF bounds the current |
    | `supply_voltage_range`  | (float, float) (V) | None            | per-episode bus voltage, (low, high) |
    | `winding_resistance`    | float (ohm)        | 0.3             | motor winding, read under a voltage limit |
    | `backlash`              | float (rad)        | 0.0             | gear dead band at the wheel, in [0, 0.1] |
    | `backlash_range`        | (float, float)     | None            | per-episode dead band, (low, high) rad |

    The `sensor_*` arguments measure the state as a robot's sensors do; docs/sensors.md gives
    their models, units, ranges and assumed values.

    The actuation arguments (`action_delay*`, `current_time_constant`, `supply_voltage*`,
    `winding_resistance`) are all off by default; `docs/actuation.md` gives
    their model and the assumed values the report does not give. Under any of them the
    `current` of `info` is the current applied at the end of the step, and the reward uses it.

    `backlash` (or `backlash_range`, drawn per episode) puts a dead band of that width between
    the motor's gear and the wheel: in the gap the current drives the rotor alone, and the
    rotor meets the wheel in a plastic impact; each episode starts in the middle of the gap.
    Off (0) by default; `docs/backlash.md` gives the model. The observation stays
    `[phi, phidot, x, xdot]` (the wheel's); `gear` reads the gap's own state.

    `info` holds the true `state` (float64), the applied `current` (A), the mean `force` over
    the step (N), the `time` since the episode began (s) and `diverged` (True when the episode
    ended because the physics diverged).

    ## Snapshots and copies

    `get_state()` returns a versioned snapshot (plant, state, clock, the episode's kick, the
    native random stream and `np_random`); `set_state(state)` restores it, after which the env
    continues bit-identically to the one it was taken from. A snapshot names its task (a
    fingerprint of every task argument): restoring it into an env of another task (another
    period, current limit, noise, ...) is a `ValueError`. The env pickles and deep-copies,
    and `copy.copy` is a full copy too (the native batch is the env's state).

    Under `gymnasium.make`, the `TimeLimit` wrapper counts the episode's steps outside the env,
    so its counter is not in the snapshot of `env.unwrapped.get_state()`: a restored episode is
    truncated by the wrapper `max_episode_steps` after the restore, not after its start. Carry
    the wrapper's count yourself (its `_elapsed_steps`), or use the native vector env, whose
    `max_episode_steps` truncates in the core, where the count is part of the snapshot.

    ## Vectorized environment

    `gymnasium.make_vec("KrangBalance-v0", num_envs=N)` returns a native
    :class:`krang_env.envs.KrangBalanceVectorEnv`, which steps all N envs in one Rust call;
    env i reset with seed s + i is bit-identical to this env reset with that seed.

    ## Version History

    * v0: Initial version.
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": 50}

    def __init__(self, render_mode: Optional[str] = None, **task: Any):
        if render_mode == "human" and "human" not in self.metadata["render_modes"]:
            HumanViewer()  # raises DependencyNotInstalled with the install hint
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self._config = build_task_config("KrangBalanceEnv", task)
        self._batch = Batch(self._config, 1, autoreset="Disabled")
        self.observation_space, self.action_space = single_spaces(self._config)
        self._native_seeded = False
        # Until the first reset, and once an episode has ended: stepping then is an error.
        self._needs_reset = True
        self._viewer: Optional[HumanViewer] = None

    @property
    def task_config(self):
        """The native task config (plant, period, limits, disturbances)."""
        return self._config

    @property
    def state(self) -> np.ndarray:
        """The true plant state `[phi, phidot, x, xdot]` (float64, SI units)."""
        return self._batch.state(0)

    @property
    def params(self):
        """The true plant parameters of the current episode."""
        return self._batch.params(0)

    @property
    def impulse(self) -> Optional[tuple[float, float, float]]:
        """The current episode's kick `(force_N, start_s, duration_s)`, or None."""
        return self._batch.impulse(0)

    @property
    def noise_std(self) -> np.ndarray:
        """The current episode's measurement noise std per component `[phi, phidot, x, xdot]`
        (float64 (4,), SI units): the task's `noise_std`, or the one drawn from
        `noise_std_range` at reset."""
        return self._batch.noise_std(0)

    @property
    def phi_bias(self) -> float:
        """The current episode's bias on the measured phi, rad: the task's `phi_bias`, or the
        one drawn from `phi_bias_range` at reset."""
        return self._batch.phi_bias(0)

    @property
    def action_delay(self) -> float:
        """The current episode's latency, control periods: the task's `action_delay`, or the
        one drawn from `action_delay_range` at reset."""
        return self._batch.action_delay(0)

    @property
    def supply_voltage(self) -> Optional[float]:
        """The current episode's bus voltage, V: the task's `supply_voltage`, or the one
        drawn from `supply_voltage_range` at reset; None without a voltage limit."""
        return self._batch.supply_voltage(0)

    @property
    def backlash(self) -> float:
        """The current episode's gear dead band, rad at the wheel: the task's `backlash`, or
        the one drawn from `backlash_range` at reset; 0 without backlash."""
        return self._batch.backlash(0)

    @property
    def gear(self) -> tuple[float, float, int]:
        """The gear's state `(gap, rotor_rate, contact)`: the gap between wheel and gear
        output (rad at the wheel, within `±backlash / 2`), the rotor's speed relative to the
        body (rad/s at the wheel) and the wall the wheel rests on (-1, +1, or 0 in the gap);
        `(0, 0, 0)` without backlash."""
        return self._batch.gear(0)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None):
        if options and "reset_mask" in options:
            # A vector-env option (the vector envs strip it before resetting a sub-env): a
            # single env would otherwise reset regardless of the mask.
            raise ValueError("options['reset_mask'] is for vector envs; a single env always resets")
        native = check_options(options, num_envs=1)
        check_seed(seed)
        super().reset(seed=None if seed is None else int(seed))
        if seed is not None or not self._native_seeded:
            # The native generator's stream is drawn from np_random, so one seed fixes both.
            self._batch.seed([(0, native_seed(self.np_random))])
            self._native_seeded = True
        obs, info = self._batch.reset(**native)
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return obs[0], slot_info(info, 0)

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("call reset() before step(): the env has not been reset, or its episode has ended")
        obs, reward, terminated, truncated, info = self._batch.step_single(action)
        self._needs_reset = terminated or truncated
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'Pass render_mode="rgb_array" or "human" to the constructor.'
            )
            return None
        frame = slot_frame(self._batch, 0)
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            self._viewer = HumanViewer()
        self._viewer.show(frame, self.metadata["render_fps"])
        return None

    def close(self):
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def get_state(self) -> dict[str, Any]:
        """A snapshot of the env: the plant, its state, the clock, the episode's kick and both
        random streams (the native generator and ``np_random``). :meth:`set_state` puts it
        back, on this env or another of the same task, which then continues bit-identically
        to the env it was taken from. The dict pickles; its ``"version"`` names the format."""
        return snapshot(
            "KrangBalanceEnv",
            self._batch,
            native_seeded=self._native_seeded,
            needs_reset=self._needs_reset,
            np_random=np_random_state(self),
        )

    def set_state(self, state: dict[str, Any]) -> None:
        """Restores a snapshot of :meth:`get_state`.

        Raises:
            ValueError: a snapshot that is corrupt, of another version, or of another kind of
                env; the env is unchanged then.
        """
        flags = check_snapshot("KrangBalanceEnv", state, self._batch, native_seeded=None, needs_reset=None)
        self._native_seeded, self._needs_reset = flags["native_seeded"], flags["needs_reset"]
        restore_np_random(self, state["np_random"])

    def __getstate__(self) -> dict[str, Any]:
        # A window does not travel: a copy opens its own on its first frame.
        return {**self.__dict__, "_viewer": None}

    def __copy__(self) -> KrangBalanceEnv:
        # The native batch is the env's state: a shallow copy sharing it would step the original.
        return copy.deepcopy(self)
