"""The lock of an object that threads share, and how such an object pickles: a lock does not
pickle, so a copy leaves it behind and makes a fresh one of the same kind."""

from __future__ import annotations

import threading
from typing import Any, ClassVar, Union

__all__ = ["Locked"]


class Locked:
    """Base for classes whose calls take turns under ``self._lock``.

    A subclass calls :meth:`_init_lock` in its ``__init__``; pickling, ``copy.copy`` and
    ``copy.deepcopy`` then leave the lock out and give the copy a new, unheld one. A subclass
    whose ``__setstate__`` does more calls ``super().__setstate__(state)`` first.
    """

    #: True for a re-entrant lock (a method that holds it calls another that takes it).
    _reentrant_lock: ClassVar[bool] = False

    _lock: Union[threading.Lock, threading.RLock]

    def _init_lock(self) -> None:
        self._lock = threading.RLock() if self._reentrant_lock else threading.Lock()

    def __getstate__(self) -> dict[str, Any]:
        return {key: value for key, value in self.__dict__.items() if key != "_lock"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._init_lock()
