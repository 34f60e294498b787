"""What krang-env uses of Gymnasium that not every supported version (1.0 onwards) has."""

from __future__ import annotations

from enum import Enum

__all__ = ["AutoresetMode"]

try:
    from gymnasium.vector import AutoresetMode
except ImportError:  # Gymnasium 1.0, before autoreset modes were named

    class AutoresetMode(Enum):  # type: ignore[no-redef]
        """Gymnasium 1.1's enum, with its values: the native vector env implements all three
        modes itself; Gymnasium 1.0's own vector envs know only the next-step one."""

        NEXT_STEP = "NextStep"
        SAME_STEP = "SameStep"
        DISABLED = "Disabled"
