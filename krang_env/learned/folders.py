"""Where a balancer's folder is: a shipped name (``"ppo"``) inside the package, or a path; and
its checked settings, read without loading anything else.
"""

from __future__ import annotations

import os
import warnings
from importlib import resources
from pathlib import Path
from typing import Optional, Union

from krang_env.learned.model_files import (
    MAX_SETTINGS_BYTES,
    parse_json,
    read_regular_file,
)
from krang_env.learned.settings import ACTOR_FILE, MODEL_FILE, SETTINGS_FILE, SHIPPED_MODELS, ModelError, Settings


def shipped_model_path(name: str) -> Path:
    """The folder of a model shipped inside the package (one of :data:`SHIPPED_MODELS`, in
    any case)."""
    key = name.lower() if isinstance(name, str) else name
    if key not in SHIPPED_MODELS:
        raise ModelError(f"unknown shipped model {name!r}; shipped: {', '.join(SHIPPED_MODELS)}")
    return Path(str(resources.files("krang_env") / "models" / key))


def _is_bare_name(spec: Union[str, os.PathLike]) -> bool:
    """A string with no path separator: a name, not a path (``"ppo"``, not ``"./ppo"``)."""
    if not isinstance(spec, str):
        return False  # a Path object is a path
    separators = [os.sep] + ([os.altsep] if os.altsep else [])
    return not any(sep in spec for sep in separators)


def balancer_folder(name_or_path: Union[str, os.PathLike]) -> Optional[Path]:
    """The folder a spec names, or ``None``: a shipped model's name (a string without a path
    separator, in any case), a folder holding a ``krang.json``, or the ``model.zip``/
    ``krang.json`` inside one.

    A shipped name always means the shipped model, so that a folder of that name in the
    working directory (an untrusted checkout, say) cannot stand in for it; where such a path
    exists, a :class:`UserWarning` says that it is ignored and how to load it (``./ppo``).
    """
    text = os.fspath(name_or_path)
    if _is_bare_name(name_or_path) and text.lower() in SHIPPED_MODELS:
        local = Path(text)
        if local.exists() or local.is_symlink():
            kind = "folder" if local.is_dir() else "file"
            warnings.warn(
                f"{text!r} names the shipped {text.lower().upper()} model; the local {kind} {text!r} is ignored "
                f"(give it as a path, ./{text}, to load it)",
                UserWarning,
                stacklevel=4,  # the caller of load()
            )
        return shipped_model_path(text)
    path = Path(text)
    folder = path.parent if path.name in (MODEL_FILE, SETTINGS_FILE) else path
    return folder if (folder / SETTINGS_FILE).is_file() else None


def resolve_folder(name_or_path: Union[str, os.PathLike]) -> Path:
    """The folder :func:`load` reads for a shipped name or a path: a balancer's folder, or any
    existing folder (whose missing files the reader then names); otherwise :class:`ModelError`."""
    folder = balancer_folder(name_or_path)
    if folder is not None:
        return folder
    path = Path(os.fspath(name_or_path))
    if path.is_dir():
        return path  # read_settings names the missing krang.json
    raise ModelError(
        f"{os.fspath(name_or_path)!r} is neither a shipped model ({', '.join(SHIPPED_MODELS)}) "
        f"nor a folder holding {MODEL_FILE} and {SETTINGS_FILE}"
    )


def read_settings(name_or_path: Union[str, os.PathLike]) -> Settings:
    """The settings of a shipped model (by name) or of a trained balancer's folder; needs no
    Stable-Baselines3."""
    folder = resolve_folder(name_or_path)
    path = folder / SETTINGS_FILE
    try:
        document = parse_json(read_regular_file(path, MAX_SETTINGS_BYTES))
    except FileNotFoundError:
        raise ModelError(
            f"{path}: no such settings file (a trained balancer's folder holds {SETTINGS_FILE} and {ACTOR_FILE})"
        ) from None
    except (OSError, ValueError) as exc:
        raise ModelError(f"{path}: unreadable settings file ({exc})") from None
    return Settings.from_json(document, str(path))
