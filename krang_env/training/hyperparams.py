"""Zoo hyperparameter files (rl-baselines3-zoo's format, keyed by env id) for the SB3 trainer:
reading an entry, ``KEY:VALUE`` overrides, and the zoo's Python-literal strings.

A hyperparameter file is data, never code: the zoo evaluates its strings
(``"dict(net_arch=[64, 64])"``) with ``eval``; here they are parsed and only literals, lists,
tuples, dicts and ``dict(key=value, ...)`` calls are accepted, so that a file can name
settings but cannot run anything.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Any

import yaml

from krang_env.learned.settings import MAX_OBSERVATION_HISTORY

#: Zoo keys that describe the env and the run rather than the algorithm.
RUN_KEYS = (
    "n_envs",
    "n_timesteps",
    "policy",
    "normalize",
    "env_wrapper",
    "env_kwargs",
    "noise_type",
    "noise_std",
    "frame_stack",
)

#: The one ``env_wrapper`` the native trainer supports: the zoo file's ``RescaleAction(-1, 1)``.
EXPECTED_WRAPPERS = [{"gymnasium.wrappers.RescaleAction": {"min_action": -1.0, "max_action": 1.0}}]


def _value(node: ast.AST) -> Any:
    """The value of a literal expression; anything else raises ``ValueError``."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        inner = _value(node.operand)
        if isinstance(inner, (int, float)) and not isinstance(inner, bool):
            return -inner if isinstance(node.op, ast.USub) else inner
    if isinstance(node, (ast.List, ast.Tuple)):
        items = [_value(e) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    if isinstance(node, ast.Dict) and None not in node.keys:
        return {_value(k): _value(v) for k, v in zip(node.keys, node.values)}  # type: ignore[arg-type]
    if (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id == "dict"
        and not node.args
        and all(k.arg is not None for k in node.keywords)
    ):
        return {k.arg: _value(k.value) for k in node.keywords}
    raise ValueError(f"{ast.unparse(node)!r} is not a literal or dict(...) of literals")


def read_literal(text: Any, key: str) -> Any:
    """A zoo string such as ``"dict(net_arch=[64, 64])"`` as its value (other values as they
    are); ``ValueError`` naming ``key`` for anything but literals and ``dict(...)`` calls."""
    if not isinstance(text, str):
        return text
    try:
        return _value(ast.parse(text, mode="eval").body)
    except (SyntaxError, ValueError) as exc:
        raise ValueError(f"{key}: cannot read {text!r} ({exc})") from None


def read_hyperparams(conf_file: Path, env_id: str) -> dict[str, Any]:
    """The entry of ``env_id`` in a zoo hyperparameter file."""
    try:
        with open(conf_file, encoding="utf-8") as f:
            table = yaml.safe_load(f)
    except (OSError, yaml.YAMLError) as exc:
        raise SystemExit(f"train_sb3.py: cannot read {conf_file}: {exc}") from None
    if not isinstance(table, dict) or env_id not in table:
        known = ", ".join(sorted(table)) if isinstance(table, dict) else "none"
        raise SystemExit(f"train_sb3.py: {conf_file} has no entry for {env_id} (entries: {known})")
    return dict(table[env_id])


def overrides(pairs: list[str]) -> dict[str, Any]:
    """``KEY:VALUE`` pairs with YAML values, as the zoo's ``--hyperparams``."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition(":")
        if not sep or not key:
            raise SystemExit(f"train_sb3.py: --hyperparams takes KEY:VALUE pairs, got {pair!r}")
        try:
            out[key] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise SystemExit(f"train_sb3.py: --hyperparams {key}: cannot read {value!r} ({exc})") from None
    return out


def check_wrappers(wrappers: Any, conf_file: Path) -> None:
    """The native trainer supports exactly the zoo file's ``RescaleAction(-1, 1)``."""
    if wrappers != EXPECTED_WRAPPERS:
        raise SystemExit(
            f"train_sb3.py: {conf_file}: env_wrapper must be {EXPECTED_WRAPPERS} (the policy acts in [-1, 1]), "
            f"got {wrappers!r}"
        )


def frame_stack(params: dict[str, Any], conf_file: Path) -> int:
    """The entry's ``frame_stack`` (the zoo's key: how many of the latest observations the
    policy sees, through SB3's ``VecFrameStack``), 1 when absent.

    Raises:
        SystemExit: not an integer in ``[1, MAX_OBSERVATION_HISTORY]``.
    """
    value = params.get("frame_stack", 1)
    if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= MAX_OBSERVATION_HISTORY:
        bound = f"[1, {MAX_OBSERVATION_HISTORY}]"
        raise SystemExit(f"train_sb3.py: {conf_file}: frame_stack must be an integer in {bound}, got {value!r}")
    return value
