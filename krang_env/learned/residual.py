"""Residual balancers: a learned correction on top of a linear reference.

``u = clip(u_ref(s) + c(s), ±max_current)``, with ``u_ref`` an LQR design (the report's
Q = I, or the tuned reference) and ``c`` the learned correction in A. A residual learner starts
at the reference (its last layer initialised to zero, so ``c = 0``) and only has to learn where
the reference is wrong: under saturation, noise and plant error. Both parts see the same
measured observation.

:class:`ResidualPolicy` composes any two SB3-style policies; :data:`REFERENCES` names the
references a training run may stand on. The training side (the SB3 ``VecEnv`` wrapper that
adds the reference to the agent's actions) is :class:`krang_env.integrations.sb3.residual.ResidualActions`.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from krang_env._core import DEFAULT_MAX_CURRENT

__all__ = ["REFERENCES", "ResidualPolicy", "reference_policy"]


def _lqr() -> Any:
    from krang_env.control.policies import LQRPolicy

    return LQRPolicy()


def _tuned() -> Any:
    from krang_env.control.tune import tuned_policy

    return tuned_policy()


#: The references a residual policy may stand on, by the name its settings record.
REFERENCES: dict[str, Callable[[], Any]] = {"lqr": _lqr, "tuned": _tuned}


def reference_policy(name: str) -> Any:
    """The reference called ``name`` (a key of :data:`REFERENCES`): ``"lqr"`` is
    :class:`~krang_env.control.policies.LQRPolicy` with Q = I, ``"tuned"`` the tuned reference, both
    as designed (x loop kept), clipped at 50 A.

    Raises:
        ValueError: an unknown name.
    """
    if name not in REFERENCES:
        raise ValueError(f"reference must be one of {sorted(REFERENCES)}, got {name!r}")
    return REFERENCES[name]()


class ResidualPolicy:
    """``u = clip(reference(obs) + correction(obs), ±max_current)``, batched, SB3's ``predict``.

    Args:
        correction: a policy whose ``predict`` returns the correction in A, ``(N, 1)``.
        reference: a policy whose ``predict`` returns the reference current in A (without
            memory: it is called on every observation).
        max_current: the clip on the sum, A.
        name: what ``repr`` shows.

    ``state`` and ``episode_start`` are the correction's (a held or recurrent correction keeps
    its own state).

    It has no ``with_overrides``, on purpose: like every learned policy it is evaluated as it
    was trained. A scenario's policy overrides (position control off, no current limit) would
    change the reference under a correction trained on the reference as it is, so the
    evaluation reports them as not applicable, as it does for the other learned policies.
    """

    #: The reference does not filter; a correction that does would say so itself.
    filters_observations = False

    def __init__(
        self,
        correction: Any,
        reference: Any,
        max_current: float = DEFAULT_MAX_CURRENT,
        name: Optional[str] = None,
    ):
        for label, policy in (("correction", correction), ("reference", reference)):
            if not callable(getattr(policy, "predict", None)):
                raise TypeError(f"{label} must have a predict() method, got {type(policy).__name__}")
        if not (isinstance(max_current, (int, float)) and np.isfinite(max_current) and max_current > 0):
            raise ValueError(f"max_current must be a finite number > 0 A, got {max_current!r}")
        self.correction = correction
        self.reference = reference
        self.max_current = float(max_current)
        self.name = name or f"{reference!r} + {correction!r}"

    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """The currents ``(N, 1)`` (or ``(1,)`` for one observation ``(4,)``), float32, A."""
        obs = np.asarray(observation)
        single = obs.ndim == 1
        batch = obs.reshape(-1, 4)
        base, _ = self.reference.predict(batch, deterministic=True)
        extra, state = self.correction.predict(
            batch, state=state, episode_start=episode_start, deterministic=deterministic
        )
        total = np.asarray(base, dtype=np.float64).reshape(-1, 1) + np.asarray(extra, dtype=np.float64).reshape(-1, 1)
        u = np.clip(total, -self.max_current, self.max_current).astype(np.float32)
        return (u[0] if single else u), state

    @property
    def settings(self) -> Any:
        """The correction's settings (a loaded residual model's ``krang.json``), or ``None``."""
        return getattr(self.correction, "settings", None)

    @property
    def action_repeat(self) -> int:
        """Control periods each decision of the correction is held for."""
        return int(getattr(self.correction, "action_repeat", 1))

    def __repr__(self) -> str:
        return f"ResidualPolicy({self.name})"
