"""tree_growth: grow trees into the shape of a mesh.

As a library: ``from tree_growth import voxelize, grow, Skeleton`` (numpy + numba only).
As a Blender extension: ``register()`` adds the sidebar's "Tree" tab and starts a background
process that compiles the numba kernels into the cache (``blender/warmup.py``); nothing heavy
runs in Blender itself.
"""
import os
import sys


def _blender_cache_dir():
    """Inside Blender, keep numba's cache in the extension's user folder (the install may be read-only)."""
    bpy = sys.modules.get("bpy")  # inside Blender it is always loaded; elsewhere never import it here
    if bpy is None:
        return None
    try:
        return bpy.utils.extension_path_user(__package__, path="numba_cache", create=True)
    except (ValueError, AttributeError):
        return None  # plain Python, or not loaded as an extension: core picks a user cache dir


if "TREE_GROWTH_CACHE_DIR" not in os.environ:
    _dir = _blender_cache_dir()
    if _dir:
        os.environ["TREE_GROWTH_CACHE_DIR"] = _dir

from .core import *  # noqa: E402,F401,F403  (the public API)
from .core import __all__  # noqa: E402


def register():
    from . import ui
    from .blender import warmup
    ui.register()
    warmup.start()  # compiles the kernels in a background process, once per install


def unregister():
    from . import ui
    from .blender import warmup
    warmup.stop()
    ui.unregister()
