"""Where reachgrasp finds its bundled data (robots, objects) and where it caches what it computes.

Bundled data: the repository's top-level ``robots/`` and ``objects/``. The package reaches them through
``reachgrasp/_data/robots`` and ``reachgrasp/_data/objects``, symlinks in a checkout (so an editable install
reads the checkout's files) that setuptools copies as real files into the sdist and the wheel (package data).
``$REACHGRASP_DATA`` replaces the whole location: a directory holding ``robots/`` and ``objects/`` (for a
packager who ships the data, with its own licences, apart from the code).

Cache: ``$REACHGRASP_CACHE`` if set (empty = no cache), else ``$XDG_CACHE_HOME/reachgrasp``, else
``~/.cache/reachgrasp``. Never the current directory.

Only the standard library is imported here, so any module may use it.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["DATA_ENV", "CACHE_ENV", "data_root", "bundled_robots_dir", "bundled_objects_dir", "cache_dir"]

DATA_ENV = "REACHGRASP_DATA"
CACHE_ENV = "REACHGRASP_CACHE"

_PACKAGE = Path(__file__).resolve().parent


def data_root() -> Path:
    """The directory holding the bundled ``robots/`` and ``objects/``.

    ``$REACHGRASP_DATA`` if set; else the package's ``_data`` (installed wheel, or a checkout whose symlinks
    resolve); else the checkout root above the package (a checkout made without symlink support, where
    ``_data/robots`` is a plain text file).

    Raises:
        FileNotFoundError: ``$REACHGRASP_DATA`` is set but is not a directory.
    """
    env = os.environ.get(DATA_ENV, "")
    if env:
        root = Path(env).expanduser()
        if not root.is_dir():
            raise FileNotFoundError(f"{DATA_ENV}: not a directory: {root}")
        return root.resolve()
    packaged = _PACKAGE / "_data"
    if (packaged / "robots").is_dir():
        return packaged
    checkout = _PACKAGE.parent
    if (checkout / "robots").is_dir() and (checkout / "pyproject.toml").is_file():
        return checkout
    return packaged


def bundled_robots_dir() -> Path:
    """The directory of the bundled robots (one sub-directory with a ``robot.toml`` per robot), symlinks resolved."""
    return (data_root() / "robots").resolve()


def bundled_objects_dir() -> Path:
    """The directory of the bundled YCB objects (``<id>/mesh.obj``, ``PROVENANCE.md``, ...), symlinks resolved."""
    return (data_root() / "objects").resolve()


def cache_dir() -> Path | None:
    """Root of reachgrasp's on-disk caches; ``None`` when caching is disabled (``REACHGRASP_CACHE=""``).

    ``$REACHGRASP_CACHE``, else ``$XDG_CACHE_HOME/reachgrasp`` (an absolute path, as the XDG spec requires;
    a relative one is ignored), else ``~/.cache/reachgrasp``. The directory is not created here.
    """
    if CACHE_ENV in os.environ:
        env = os.environ[CACHE_ENV]
        return Path(env).expanduser() if env else None
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if xdg and Path(xdg).is_absolute():
        return Path(xdg) / "reachgrasp"
    return Path.home() / ".cache" / "reachgrasp"
