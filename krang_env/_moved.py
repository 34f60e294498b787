"""The old import paths of the package from before it was laid out in layers.

Each old module is a small alias that calls :func:`warn` once when imported and forwards every
attribute to the module that now holds it through :func:`forward` (a module ``__getattr__``,
so that nothing is imported before it is used and no alias can close an import cycle; pickles
that name an old path still find their classes).
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Mapping
from typing import Any, Optional

__all__ = ["forward", "warn"]


def warn(old: str, new: str) -> None:
    """Warn that ``old`` is deprecated in favour of ``new``. The warning is attributed to the
    module that imported ``old`` (stack level 3: this function, the alias's body, then the
    importer, with the import machinery's frames skipped by :mod:`warnings`), so that
    ``-W error::DeprecationWarning:krang_env.*`` turns any use inside the package into an error."""
    warnings.warn(f"{old} is deprecated; import {new} instead", DeprecationWarning, stacklevel=3)


def forward(old: str, new: str, name: str, elsewhere: Optional[Mapping[str, str]] = None) -> Any:
    """Attribute ``name`` of the alias ``old``: that of ``new``, or of the module ``elsewhere``
    names for it. ``__all__`` is the new module's with those of ``elsewhere`` added."""
    elsewhere = elsewhere or {}
    if name == "__all__":
        return [*getattr(importlib.import_module(new), "__all__", ()), *sorted(elsewhere)]
    if not (name.startswith("__") and name.endswith("__")):
        module = importlib.import_module(elsewhere.get(name, new))
        if hasattr(module, name):
            return getattr(module, name)
    raise AttributeError(f"module {old!r} has no attribute {name!r}")
