"""The main job on its embedded defaults: the report's LQR balancer under a kick.

Computes the LQR gains of section 4.2 from the linearised model, simulates the 2000 N, 0.1 s
impulse response with and without the 50 A saturation, runs the same gains for one episode of
``KrangBalance-v0`` and prints a summary.
"""

from __future__ import annotations

import math
from typing import Optional

import gymnasium as gym
import numpy as np

import krang_env
from krang_env.arguments import ArgumentParser
from krang_env.control.settling import settling_time
from krang_env.outputs import atomic_file, check_file

#: Kicks at the centre of mass for 0.1 s from t = 0: the force of sections 4.4–4.5 and the
#: largest of sections 4.2–4.3, which needs more than the 50 A limit.
DEMO_FORCES = (2000.0, 9000.0)
DEMO_KICK_DURATION = 0.1

#: Seconds simulated: long enough for the 2 % settling of about 13.4 s that the report
#: measures for these kicks (section 4.2).
DEMO_DURATION = 20.0


def report_gains() -> np.ndarray:
    """LQR gains of section 4.2 (Q = I, R = 1) with the position gain zeroed."""
    A, B = krang_env.linearize()
    K, _, _ = krang_env.lqr(A, B, np.eye(4), 1.0)
    gains = K[0].copy()
    gains[2] = 0.0
    return gains


def run_episode(gains: np.ndarray, seed: int = 0) -> tuple[int, float, bool]:
    """One KrangBalance-v0 episode under u = −K·obs: (steps, return, fell)."""
    env = gym.make("KrangBalance-v0")
    obs, _ = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, _ = env.step(np.array([-gains @ obs], dtype=np.float32))
        total += float(reward)
        steps += 1
        if terminated or truncated:
            env.close()
            return steps, total, terminated


def save_frame(path: str) -> None:
    """Render KrangBalance-v0 mid-kick (2000 N at t = 0.5 s, LQR gains) to a PNG at ``path``."""
    import matplotlib.pyplot as plt

    gains = report_gains()
    env = gym.make("KrangBalance-v0", render_mode="rgb_array")
    obs, _ = env.reset(seed=0, options={"initial_state": [0.0, 0.0, 0.0, 0.0], "impulse": (2000.0, 0.5, 0.1)})
    for _ in range(270):
        obs, *_ = env.step(np.array([-gains @ obs], dtype=np.float32))
    frame = env.render()
    env.close()
    # Written whole or not at all: a PNG cut short by an error or Ctrl-C is not left behind.
    with atomic_file(path, "wb") as f:
        # Gymnasium types render() for every render mode; rgb_array gives an (H, W, 3) array.
        plt.imsave(f, frame, format="png")  # type: ignore[arg-type]


def main(argv: Optional[list[str]] = None) -> int:
    """``krang-env demo [--frame PNG]``: prints the summary; returns the exit status (an error
    is one line on stderr and exit status 2, the frame's path checked before anything runs)."""
    from krang_env.arguments import USER_ERRORS, user_error

    parser = ArgumentParser(prog="krang-env demo", description=__doc__.splitlines()[0])
    parser.add_argument("--frame", metavar="PNG", help="also save a rendered frame of the env to this file")
    args = parser.parse_args(argv)
    try:
        if args.frame:
            save_frame(str(check_file(args.frame, "--frame")))
        _summary()
    except USER_ERRORS as err:
        return user_error(parser.prog, err)
    return 0


def _summary() -> None:
    gains = report_gains()
    print("krang-env: the report's LQR balancer (section 4.2)")
    print(f"  gains K = [{', '.join(f'{k:.4f}' for k in gains)}]  (u = -K s, x gain zeroed)")
    print(f"  kicks for {DEMO_KICK_DURATION} s from rest, simulated {DEMO_DURATION:.0f} s at 2 ms;")
    print("  settled: phi, phidot and xdot within 2 % of their peaks from then on\n")
    header = (
        f"  {'kick (N)':>9}  {'saturation':<11}{'peak |phi| (deg)':>17}{'peak |u| (A)':>14}"
        f"{'settling (s)':>14}{'final x (m)':>13}"
    )
    print(header)
    for force in DEMO_FORCES:
        for label, limit in (("none", None), ("±50 A", 50.0)):
            impulse = (force, 0.0, DEMO_KICK_DURATION)
            sim = krang_env.simulate([0, 0, 0, 0], DEMO_DURATION, gains=gains, impulse=impulse, max_current=limit)
            phi = sim.states[:, 0]
            print(
                f"  {force:>9.0f}  {label:<11}{math.degrees(np.abs(phi).max()):>17.2f}"
                f"{np.abs(sim.currents).max():>14.1f}{settling_time(sim.t, sim.states):>14.2f}"
                f"{sim.states[-1, 2]:>13.3f}"
            )
    steps, total, fell = run_episode(gains)
    print(f"\n  KrangBalance-v0, seed 0: {steps} steps, return {total:.1f}, {'fell' if fell else 'stayed up'}")
