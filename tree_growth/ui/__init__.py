"""Blender UI: properties, operators, the sidebar panels and the modal drag tool."""
import importlib.util

import bpy

from . import operators, panels, properties


def _modules():
    mods = [properties, operators]
    if importlib.util.find_spec(f"{__name__}.drag") is not None:
        from . import drag
        mods.append(drag)
    mods.append(panels)
    return mods


def register():
    for mod in _modules():
        for cls in mod.classes:
            bpy.utils.register_class(cls)
        if hasattr(mod, "register"):
            mod.register()


def unregister():
    for mod in reversed(_modules()):
        if hasattr(mod, "unregister"):
            mod.unregister()
        for cls in reversed(mod.classes):
            bpy.utils.unregister_class(cls)
