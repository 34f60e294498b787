"""Learned balancers: Stable-Baselines3 or RLlib models that carry the settings they were
trained on.

A trained balancer is a folder written by ``baselines/train_sb3.py`` or
``baselines/train_rllib.py``; loading it reads two files, neither of them a pickle:

* ``krang.json``: everything needed to run it on the task, so that loading it can never apply
  the wrong scaling or decision period: the algorithm, the env id and keyword arguments it was
  trained on (``action_repeat`` among them), the observation statistics of its
  ``VecNormalize`` (or RLlib's ``MeanStdFilter``), the current that an action of 1 stands
  for, and a record of the training run (seed, steps, wall time, hyperparameters);
* ``actor.npz``: the deterministic actor as NumPy layers (:class:`NumpyActor`), read with
  ``allow_pickle=False``, so that loading it needs neither torch nor Ray nor SB3 and runs no
  code from the folder.

An SB3 folder also holds ``model.zip`` and ``vecnormalize.pkl``, kept to resume training. Both
are pickles (SB3 decodes the ``data`` entry of ``model.zip`` with cloudpickle): **loading them
runs code, so load them only from a source you trust**, as PyTorch and SB3 warn for their own
files. :func:`load` reads them only when asked with ``trust_pickle=True``, for a folder that
has no ``actor.npz`` (written before the actor was exported);
:func:`krang_env.integrations.sb3.export.export_actor` (``baselines/export_actors.py``) writes the missing
``actor.npz`` of a folder you trust once.

A shipped name (``"ppo"``, ``"sac"``, ``"td3"``, in any case) always means the model shipped
inside the package; a folder of that name is loaded when given as a path (``"./ppo"``).

::

    from krang_env.learned import load

    policy = load("sac")                      # a model shipped inside the package
    policy = load("runs/sac_s0")              # or a training run's folder (a path: "./sac" for
                                              # a local folder of a shipped name)
    actions, state = policy.predict(obs, state=state, episode_start=starts)

:class:`LearnedPolicy` follows the contract of :func:`krang_env.evaluate` and of
:class:`~krang_env.control.policies.LQRPolicy`: it is called once per control period of the task with
raw observations ``(N, 4)`` and returns currents ``(N, 1)`` in A. A model trained with
``action_repeat = k`` decides every k-th call and holds its current in between, carrying the
held currents and the countdown in SB3's recurrent ``state`` slot; pass ``state`` and
``episode_start`` back in, as SB3's ``evaluate_policy`` does.

Loading a folder needs nothing but NumPy; only ``load(..., trust_pickle=True)`` of a folder
without ``actor.npz`` needs Stable-Baselines3 (``pip install "krang-env[sb3]"``).
"""

from krang_env.learned.actor import NumpyActor, torch_layer
from krang_env.learned.folders import balancer_folder, read_settings, shipped_model_path
from krang_env.learned.holding import HeldPolicy, HoldingPolicy, hold_actions
from krang_env.learned.loading import LearnedPolicy, check_spaces, load, load_sb3_model, on_reference
from krang_env.learned.settings import (
    ACTOR_FILE,
    LIBRARIES,
    MODEL_FILE,
    SETTINGS_FILE,
    SHIPPED_MODELS,
    ModelError,
    Settings,
)

__all__ = [
    "ACTOR_FILE",
    "LIBRARIES",
    "MODEL_FILE",
    "SETTINGS_FILE",
    "SHIPPED_MODELS",
    "HeldPolicy",
    "HoldingPolicy",
    "LearnedPolicy",
    "ModelError",
    "NumpyActor",
    "Settings",
    "balancer_folder",
    "check_spaces",
    "hold_actions",
    "load",
    "load_sb3_model",
    "on_reference",
    "read_settings",
    "shipped_model_path",
    "torch_layer",
]
