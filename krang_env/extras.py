"""The optional dependencies, by the extra of ``pyproject.toml`` that installs each, and the
one install hint every feature gives when its dependency is missing."""

from __future__ import annotations

from typing import Optional

__all__ = ["EXTRAS", "install_hint"]

#: Optional top-level modules and the extra that installs each.
EXTRAS = {
    "matplotlib": "plots",
    "scipy": "plots",
    "tqdm": "plots",
    "pygame": "human",
    "stable_baselines3": "sb3",
    "torch": "sb3",
    "ray": "rllib",
}


def install_hint(error: ImportError, feature: str) -> Optional[str]:
    """``'<feature> needs <module>, which is not installed; install it with: pip install
    "krang-env[<extra>]"'`` for an ``error`` raised by importing an optional module, or
    ``None`` when the missing module is none of :data:`EXTRAS` (a real bug, not a missing
    extra)."""
    module = (error.name or "").split(".")[0]
    extra = EXTRAS.get(module)
    if extra is None:
        return None
    return f'{feature} needs {module}, which is not installed; install it with: pip install "krang-env[{extra}]"'
