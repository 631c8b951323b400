"""Run in a fresh interpreter by test_extension_install.py: install the built zip into the
bpy module as an extension, let its background kernel warm-up finish, grow a tree through
the installed copy (its kernels must come from the warm-up's cache), then remove it."""
import importlib
import json
import sys
import time

import bpy

PKG = "bl_ext.user_default.tree_growth"
zip_path = sys.argv[1]
report = {}
t0 = time.perf_counter()
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
report["install_seconds"] = time.perf_counter() - t0
import addon_utils  # noqa: E402

report["enabled"] = PKG in {m.__name__ for m in addon_utils.modules()} and bool(addon_utils.check(PKG)[1])
mod = sys.modules.get(PKG)
report["module_file"] = getattr(mod, "__file__", None)
warmup = importlib.import_module(PKG + ".blender.warmup")
report["warmup_started"] = warmup.busy()
report["warmup_waited"] = warmup.wait_until_ready(timeout=800)
report["warmup_status"] = warmup.status()
report["cache_is_warm"] = warmup.cache_is_warm()
report["warmup_starts_again"] = warmup.start()  # a warm cache needs no second run

bpy.ops.mesh.primitive_monkey_add(size=2.0, location=(0, 0, 3))
scene = bpy.context.scene
scene.tree_growth.voxels.resolution = 64  # the settings schema groups it under "voxels"
scene.tree_growth.space_colonization.attraction_points = 500
t0 = time.perf_counter()
report["grow"] = list(bpy.ops.tree.grow())
report["grow_seconds"] = time.perf_counter() - t0
import numba  # noqa: E402

report["numba_cache_dir"] = mod.core._numba_setup.CACHE_DIR  # where our kernels cache
report["numba_config_after"] = numba.config.CACHE_DIR  # the process keeps its own setting
# every kernel the grow ran was loaded from the warm-up's cache, none compiled here
misses, hits = [], 0
for name, module in list(sys.modules.items()):
    if name.startswith(PKG + ".core"):
        for attr in vars(module).values():
            stats = getattr(attr, "stats", None)
            if isinstance(attr, numba.core.registry.CPUDispatcher) and attr.signatures:
                hits += sum(stats.cache_hits.values())
                misses += [f"{name}.{attr.__name__}"] * sum(stats.cache_misses.values())
report["kernels_from_cache"], report["kernels_compiled"] = hits, misses
tree = bpy.context.active_object
tree_object = importlib.import_module(PKG + ".blender.tree_object")
report["is_tree"] = bool(tree_object.is_tree(tree))
report["tree_nodes"] = len(tree_object.read_skeleton(tree))
repos = [r.module for r in bpy.context.preferences.extensions.repos]
bpy.ops.extensions.package_uninstall(repo_index=repos.index("user_default"), pkg_id="tree_growth")
report["operator_after_uninstall"] = hasattr(bpy.types, "TREE_OT_grow")
report["module_after_uninstall"] = PKG in sys.modules and bool(addon_utils.check(PKG)[1])
print("REPORT " + json.dumps(report))
