"""The episode seeds of each purpose, and the check that no two purposes share one.

An episode is fixed by its seed (start, kick, plant, noise): a policy selected, tuned or trained
on an episode seed and then judged on the same seed is judged on what it has seen. Each purpose
has its own range, and the code that uses seeds checks its episodes against the others:

=====================  ===========================================================
range                  used by
=====================  ===========================================================
``EVALUATION``         the suite's episodes (``krang_env.evaluate``, ``krang-env
                       compare``: episode ``i`` of a scenario is seeded ``seed + i``),
                       and the tuning's held-out report
``TUNING``             the tuning set of :mod:`krang_env.control.tune`
``TRAINING_REPORT``    ``baselines/train_sb3.py``'s final report (``eval.json``)
``VALIDATION``         the checkpoints' validation during training, which selects
                       the model that is kept
``TRAINING``           the training envs: env ``i`` of training seed ``s`` is seeded
                       ``TRAINING.start + 1000 s + i``
=====================  ===========================================================
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

__all__ = [
    "EVALUATION",
    "RANGES",
    "TRAINING",
    "TRAINING_REPORT",
    "TUNING",
    "VALIDATION",
    "SeedRange",
    "check_within",
    "training_seed",
]


@dataclass(frozen=True)
class SeedRange:
    """The half-open range ``[start, stop)`` of episode seeds reserved for ``purpose``."""

    purpose: str
    start: int
    stop: int

    def __contains__(self, seed: object) -> bool:
        return isinstance(seed, int) and self.start <= seed < self.stop


EVALUATION = SeedRange("evaluation", 0, 10_000)
TUNING = SeedRange("tuning", 10_000, 1_000_000)
TRAINING_REPORT = SeedRange("training report", 1_000_000, 2_000_000)
VALIDATION = SeedRange("validation", 2_000_000, 3_000_000)
TRAINING = SeedRange("training", 1_000_000_000, 2**63)

#: Every range, by purpose.
RANGES: Mapping[str, SeedRange] = {r.purpose: r for r in (EVALUATION, TUNING, TRAINING_REPORT, VALIDATION, TRAINING)}

#: Training envs per training seed: env i of seed s is seeded TRAINING.start + 1000 s + i.
_ENVS_PER_TRAINING_SEED = 1000


def check_within(purpose: SeedRange, first: int, count: int, name: str = "seed") -> None:
    """Raises ValueError unless the ``count`` seeds from ``first`` all lie in ``purpose``'s
    range (and so in no other purpose's); the message names the argument ``name``."""
    last = first + count - 1
    if count < 1 or first < purpose.start or last >= purpose.stop:
        others = [r for r in RANGES.values() if r is not purpose and r.start <= last and first < r.stop]
        clash = f"; they overlap the {others[0].purpose} seeds [{others[0].start}, {others[0].stop})" if others else ""
        raise ValueError(
            f"{name}: the {purpose.purpose} episodes are seeded {first}..{last}, outside the {purpose.purpose} "
            f"seeds [{purpose.start}, {purpose.stop}){clash}"
        )


def training_seed(seed: int, n_envs: int) -> int:
    """The seed of env 0 of training seed ``seed`` with ``n_envs`` envs (env ``i`` gets this
    ``+ i``), checked to lie in :data:`TRAINING`."""
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if not 1 <= n_envs <= _ENVS_PER_TRAINING_SEED:
        raise ValueError(f"n_envs must be in [1, {_ENVS_PER_TRAINING_SEED}] to keep training seeds apart, got {n_envs}")
    first = TRAINING.start + _ENVS_PER_TRAINING_SEED * seed
    check_within(TRAINING, first, n_envs, "seed")
    return first
