"""Point numba's on-disk cache somewhere writable before any kernel module is imported.

numba reads ``config.CACHE_DIR`` when a ``cache=True`` function is decorated, so this
module must run first (``core/__init__`` imports it before the kernels). Inside Blender
the add-on sets ``TREE_GROWTH_CACHE_DIR`` to the extension's user folder beforehand.
"""
import os

import numba


def cache_dir() -> str:
    explicit = os.environ.get("TREE_GROWTH_CACHE_DIR")
    if explicit:
        return explicit
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "tree_growth", "numba")


def configure() -> str:
    # An explicit NUMBA_CACHE_DIR from the user wins; numba already read it at import.
    if not os.environ.get("NUMBA_CACHE_DIR"):
        path = cache_dir()
        os.makedirs(path, exist_ok=True)
        numba.config.CACHE_DIR = path
    return numba.config.CACHE_DIR


CACHE_DIR = configure()
