"""Compare a trained Stable-Baselines3 balancer with the LQR and LQG references.

Runs every policy on the same seeded scenarios of the report (``krang_env.scenarios``) with
``krang_env.evaluate`` and prints one markdown table: success rate and mean cost per scenario
and policy.

    python baselines/compare.py --model runs/ppo/model.zip --action-repeat 10 --group 4.2 4.3
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np

from krang_env import LQGPolicy, LQRPolicy, evaluate
from krang_env.evaluation import load_sb3_policy
from krang_env.scenarios import names


class HoldPolicy:
    """Lets ``policy`` decide every ``repeat`` control periods and holds its action in between,
    the way ``baselines/train_sb3.py --action-repeat`` trains it."""

    def __init__(self, policy: Any, repeat: int):
        if repeat < 1:
            raise ValueError(f"repeat must be >= 1, got {repeat}")
        self.policy, self.repeat = policy, repeat
        self._actions: Optional[np.ndarray] = None
        self._age: Optional[np.ndarray] = None

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float32).reshape(-1, 4)
        n = len(obs)
        if self._actions is None or len(self._actions) != n:
            self._actions = np.zeros((n, 1), dtype=np.float32)
            self._age = np.full(n, self.repeat)
        if episode_start is not None:
            self._age[np.asarray(episode_start, dtype=bool)] = self.repeat
        due = self._age >= self.repeat
        if due.any():
            actions, _ = self.policy.predict(obs[due], deterministic=deterministic)
            self._actions[due] = np.asarray(actions, dtype=np.float32).reshape(-1, 1)
            self._age[due] = 0
        self._age += 1
        return self._actions.copy(), state


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="a model.zip saved by train_sb3.py (required; no default)")
    parser.add_argument("--action-repeat", type=int, default=10, help="the training run's --action-repeat (default: 10)")
    parser.add_argument("--group", nargs="*", default=None, help="scenario sections, e.g. 4.2 4.9 (default: all)")
    parser.add_argument("--episodes", type=int, default=8, help="episodes per scenario (default: 8)")
    parser.add_argument("--seed", type=int, default=0, help="first seed, as krang-env evaluate's (default: 0)")
    parser.add_argument("--out", type=Path, help="also write the table to this markdown file (default: print only)")
    args = parser.parse_args(argv)

    scenarios = sorted({n for g in args.group for n in names(g)}, key=names().index) if args.group else names()
    policies = {
        "LQR": LQRPolicy(),
        "LQG": LQGPolicy(),
        Path(args.model).parent.name or "model": HoldPolicy(load_sb3_policy(args.model), args.action_repeat),
    }
    results, seconds = {}, {}
    for label, policy in policies.items():
        start = time.perf_counter()
        results[label] = evaluate(policy, scenarios, episodes=args.episodes, seed=args.seed)
        seconds[label] = time.perf_counter() - start
    labels = list(policies)
    lines = [
        "| scenario | section | " + " | ".join(f"success {l}" for l in labels) + " | " + " | ".join(f"mean cost {l}" for l in labels) + " |",
        "|---|---|" + "---|" * (2 * len(labels)),
    ]
    for name in scenarios:
        rows = [results[l][name] for l in labels]
        lines.append(
            f"| `{name}` | {rows[0].scenario.section} | "
            + " | ".join(f"{r.success_rate:.2f}" for r in rows)
            + " | "
            + " | ".join(f"{r.cost_mean:.4g}" for r in rows)
            + " |"
        )
    table = "\n".join(lines)
    print(table)
    print(f"\n{args.episodes} episodes per scenario, seeds {args.seed}..; evaluation time: "
          + ", ".join(f"{l} {s:.1f} s" for l, s in seconds.items()))
    if args.out:
        args.out.write_text(table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
