"""The pygame window of ``render_mode="human"``: frames from
:func:`krang_env.envs.rendering.render_frame` shown at a given rate. pygame is an optional
dependency, imported only when a window is made.
"""

from __future__ import annotations

import os
import sys

import numpy as np
from gymnasium.error import DependencyNotInstalled

from krang_env.envs.rendering import check_positive
from krang_env.extras import install_hint

__all__ = ["HumanViewer"]


class HumanViewer:
    """A pygame window that shows RGB frames, for ``render_mode="human"``.

    pygame is imported here rather than at module level so that the
    environment works without it; the window opens on the first
    :meth:`show`, sized to that frame.
    """

    def __init__(self, title: str = "krang-env") -> None:
        """Import pygame; ``title`` is the window caption.

        Raises:
            gymnasium.error.DependencyNotInstalled: if pygame is missing.
        """
        # pygame prints a banner on import, which would end up in the
        # output of every program that renders, tests included.
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        try:
            import pygame
        except ImportError as err:
            raise DependencyNotInstalled(install_hint(err, 'render_mode="human"')) from err
        self._pygame = pygame
        self._title = title
        self._screen = None
        self._clock = None

    def show(self, frame: np.ndarray, fps: float) -> None:
        """Blit ``frame``, a ``(height, width, 3)`` uint8 RGB array, and wait
        so that successive calls run at most ``fps`` frames per second.

        Raises:
            ValueError: if ``frame`` is not such an array or ``fps`` is not a
                finite positive number.
        """
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(
                f"frame must be a (height, width, 3) uint8 array, got shape {frame.shape} and dtype {frame.dtype}"
            )
        fps = check_positive("fps", fps)
        pygame = self._pygame
        size = (frame.shape[1], frame.shape[0])
        if self._screen is None or self._screen.get_size() != size:
            _choose_headless_video_driver()
            pygame.display.init()
            self._screen = pygame.display.set_mode(size)
            pygame.display.set_caption(self._title)
            self._clock = pygame.time.Clock()
        # pygame surfaces are indexed (column, row), numpy frames (row, column).
        self._screen.blit(pygame.surfarray.make_surface(frame.swapaxes(0, 1)), (0, 0))
        # Without pumping events the window manager marks the window as hung.
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(fps)

    def close(self) -> None:
        """Close the window; calling it again, or before :meth:`show`, is harmless."""
        if self._screen is not None:
            self._pygame.display.quit()
            self._screen = None
            self._clock = None


def _choose_headless_video_driver() -> None:
    """Without a display (Linux and the BSDs with neither ``DISPLAY`` nor ``WAYLAND_DISPLAY``)
    no window can open: SDL would probe Wayland, print "error: XDG_RUNTIME_DIR is invalid" and
    fall back to drawing offscreen. Ask for the offscreen driver directly, unless the user
    chose a driver (``SDL_VIDEODRIVER``)."""
    on_desktop_unix = os.name == "posix" and not sys.platform.startswith("darwin")
    if on_desktop_unix and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
