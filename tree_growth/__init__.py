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

from ._api_names import NAMES as _API_NAMES

#: the public API, core's (imported on first use: enabling the add-on starts the kernel warm-up
#: before numba and the kernel modules load, see register)
__all__ = list(_API_NAMES)


def __getattr__(name):
    if name in __all__:
        from . import core
        return getattr(core, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def register():
    from .blender import warmup
    # the warm-up first: its workers start compiling while Blender imports numba and the rest
    warmup.start()  # compiles the kernels in background processes, once per install
    from . import ui
    try:
        ui.register()
    except BaseException:
        warmup.stop()
        raise


def unregister():
    from . import ui
    from .blender import warmup
    warmup.stop()
    ui.unregister()
