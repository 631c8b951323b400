"""Run in a fresh interpreter by test_extension_install.py: install the built zip into the
bpy module as an extension, grow a tree through the installed copy, then remove it."""
import importlib
import json
import sys

import bpy

zip_path = sys.argv[1]
report = {}
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
import addon_utils  # noqa: E402

report["enabled"] = "bl_ext.user_default.tree_growth" in {m.__name__ for m in addon_utils.modules()} and \
    bool(addon_utils.check("bl_ext.user_default.tree_growth")[1])
mod = sys.modules.get("bl_ext.user_default.tree_growth")
report["module_file"] = getattr(mod, "__file__", None)
bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(0, 0, 3))
scene = bpy.context.scene
scene.tree_growth.voxels.resolution = 64  # the settings schema groups it under "voxels"
scene.tree_growth.space_colonization.attraction_points = 500
report["grow"] = list(bpy.ops.tree.grow())
import numba  # noqa: E402

report["numba_cache_dir"] = mod.core._numba_setup.CACHE_DIR  # where our kernels cache
report["numba_config_after"] = numba.config.CACHE_DIR  # the process keeps its own setting
tree = bpy.context.active_object
tree_object = importlib.import_module("bl_ext.user_default.tree_growth.blender.tree_object")
report["is_tree"] = bool(tree_object.is_tree(tree))
report["tree_nodes"] = len(tree_object.read_skeleton(tree))
report["tree_module"] = type(tree).__module__
repos = [r.module for r in bpy.context.preferences.extensions.repos]
bpy.ops.extensions.package_uninstall(repo_index=repos.index("user_default"), pkg_id="tree_growth")
report["operator_after_uninstall"] = hasattr(bpy.types, "TREE_OT_grow")
report["module_after_uninstall"] = "bl_ext.user_default.tree_growth" in sys.modules and \
    bool(addon_utils.check("bl_ext.user_default.tree_growth")[1])
print("REPORT " + json.dumps(report))
