"""The whole core pipeline for one ``GrowRequest``, timed per stage: crown -> volume -> skeleton -> radii.

    request = GrowRequest.build(generator="fractal", seed=3, voxels={"resolution": 96})
    skeleton, info, volume = grow_request(request, mesh=(vertices, triangles))

A mesh-free crown (``crown.shape`` ellipsoid, box, ...) needs no mesh. ``progress(fraction)``
is called as the work goes on (it may raise ``GrowCancelled`` to stop it).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import TreeGrowthError
from .generators import grow
from .look import make_look, with_auto_leaves
from .radii import assign_radii
from .skeleton import split_long_segments
from .settings import GrowRequest, SHAPES
from .voxelize import _bounds_and_finite, voxelize

from . import budget as _budget


@dataclass
class Timings:
    """Seconds per stage, in the order they ran."""
    seconds: dict = field(default_factory=dict)

    def run(self, stage, fn, *args, **kwargs):
        start = time.perf_counter()
        result = fn(*args, **kwargs)
        self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - start
        return result


#: the automatic tip radius, as a fraction of the crown's largest extent, at most
AUTO_TIP_RADIUS = 0.002
#: the trunk's radius da Vinci's rule gives with the automatic tip radius (before the taper), at
#: most, as a fraction of the crown's largest extent: real trunks are about 1/15 of the crown across
AUTO_TRUNK_RADIUS = 0.03


def crown_extent(volume) -> float:
    """The crown's largest side in metres (what the automatic twig radius and leaves scale with)."""
    lo, hi = volume.occupied_bounds()
    return float((hi - lo).max())


def auto_tip_radius(volume, tips: int = 1, exponent: float = 2.0) -> float:
    """A tip radius that suits the crown's size and the tree's tip count.

    A sparse tree gets 0.2 % of the crown's largest side (a 5 m crown: 1 cm tips). A tree with
    thousands of tips gets thinner ones, so that da Vinci's sum over the tips gives a trunk of
    at most 3 % of that side instead of a barrel: the root's radius is tip * tips^(1/x).
    """
    extent = crown_extent(volume)
    by_trunk = AUTO_TRUNK_RADIUS * extent / max(int(tips), 1) ** (1.0 / float(exponent))
    return min(AUTO_TIP_RADIUS * extent, by_trunk)


#: a grown tree this small is checked for reaching its crown at all (above it the check is skipped:
#: a tree of this many nodes is never near-empty, and the check's cost grows with the nodes)
NEAR_EMPTY_NODES = 2000
#: ... and refused when it reaches less than this share of the crown (structure.crown_fill in blocks
#: of 1/32 of the crown: finer than the default 1/24, so that a stick stands apart from a sparse tree
#: at detail 64 too). Measured on a 3 m ellipsoid at detail 64: the settings that stop growth early
#: give 0.003-0.054 (4 to 212 nodes); the sparsest real trees 0.12-0.32 (the thesis' planar binary
#: fractal 0.12, 100 attraction points 0.32)
NEAR_EMPTY_FILL = 0.07
NEAR_EMPTY_BLOCKS = 32


def _changed_settings(request: GrowRequest) -> list:
    """``name=value`` of the generator parameters that differ from their defaults."""
    defaults = type(request.params)()
    return [f"{f.name}={getattr(request.params, f.name)!r}" for f in dataclasses.fields(request.params)
            if getattr(request.params, f.name) != getattr(defaults, f.name)]


def _thesis_rule_in_use(request: GrowRequest) -> dict:
    """The generator's THESIS_RULE when the request follows all of it (a thesis preset), else {}."""
    from .generators import _GENERATOR_MODULES
    rule = getattr(_GENERATOR_MODULES.get(request.generator), "THESIS_RULE", None) or {}
    follows = all(getattr(request.params, name, None) == value for name, value in rule.items())
    return rule if follows else {}


def _node_cap_reached(request: GrowRequest, skeleton) -> bool:
    """The user's own node cap (max_nodes / max_branches) stopped the tree: small on purpose."""
    cap = getattr(request.params, "max_nodes", None) or getattr(request.params, "max_branches", None)
    return cap is not None and len(skeleton) >= cap


def check_not_near_empty(request: GrowRequest, volume, skeleton):
    """Refuse a tree that reaches almost none of its crown (a stick of a few nodes) with one
    message that names the settings that stopped it, instead of handing the user a near-empty
    tree without a word."""
    if len(skeleton) > NEAR_EMPTY_NODES or _node_cap_reached(request, skeleton):
        return
    from .structure import crown_fill
    fill = crown_fill(volume, skeleton, NEAR_EMPTY_BLOCKS)
    if fill >= NEAR_EMPTY_FILL:
        return
    changed = _changed_settings(request)
    rule = _thesis_rule_in_use(request)
    if rule:  # (a preset user told "bring them nearer the defaults" hears "do not use the preset")
        others = [c for c in changed if c.split("=")[0] not in rule and c != "trunk_length=1.0"]
        more = "more attraction points, " if request.generator == "space_colonization" else ""
        why = (f"the thesis' own rules die out on this crown at seed {request.seed}: try another seed, {more}"
               "or the default rules" + (f" (also changed: {', '.join(others[:6])})" if others else ""))
    else:
        listed = ", ".join(changed[:6]) + (f" and {len(changed) - 6} more" if len(changed) > 6 else "")
        why = (f"the settings changed from the defaults ({listed}) stop its growth: bring them "
               "nearer the defaults" if changed else
               "this crown is too small or thin for the generator at this voxel detail: raise the detail "
               "or try another generator")
    raise TreeGrowthError(f"the {request.generator.replace('_', ' ')} tree stopped after {len(skeleton)} "
                          f"nodes, reaching {fill:.0%} of the crown: {why}")


#: a trunk wider than this share of its crown's largest side is a blob, not a tree: the automatic
#: tip radius makes it about 1/15 across (taper at its maximum 10 about 0.4); a 1 m tip radius on a
#: 3.5 m crown made it 92 m across
TRUNK_WIDTH_LIMIT = 1.0


def check_trunk_width(request: GrowRequest, volume, skeleton):
    """Refuse a tree whose trunk is wider than its crown (a tip radius meant for a far larger
    crown, or typed in the wrong unit) with what the automatic radius would do."""
    extent = crown_extent(volume)
    width = 2.0 * float(skeleton.radii[0]) if len(skeleton) else 0.0
    if width <= TRUNK_WIDTH_LIMIT * extent:
        return
    tip = request.radii.tip_radius
    raise TreeGrowthError(f"a tip radius of {tip:g} m makes the trunk {width:.3g} m across under a {extent:.3g} m "
                          f"crown: the tips of a tree this size are millimetres; use 0 (automatic: "
                          f"{auto_tip_radius(volume, len(skeleton.tips()), request.radii.exponent) * 1000:.2g} mm "
                          "here) or a smaller tip radius")


def stage_progress(progress, start, end):
    """A progress callback for one stage, mapped into [start, end] of the whole (None for None)."""
    if progress is None:
        return None
    return lambda f: progress(start + (end - start) * min(max(float(f), 0.0), 1.0))


def checked_hooks(timings, progress):
    """The caller's ``timings`` (or a new Timings) once it and ``progress`` are what the pipeline
    calls: a number or text there failed deep in a stage with a TypeError or AttributeError."""
    if progress is not None and not callable(progress):
        raise TreeGrowthError(f"progress must be a function of the fraction done (or None), not {progress!r}")
    if timings is None:
        return Timings()
    if not isinstance(timings, Timings):
        raise TreeGrowthError(f"timings must be a pipeline.Timings (or None), not {timings!r}")
    return timings


#: a crown mesh's largest side, in metres: below 0.1 mm or beyond 100 km it is a unit mistake (a
#: tree crown is centimetres to tens of metres), and the voxels or the trunk would be absurd
MESH_SIDE_RANGE = (1e-4, 1e5)
#: how far from the origin a crown mesh may reach: Blender keeps positions in 32-bit floats, which
#: are 6 cm apart at a million metres (the mesh-free crown's Base has the same range)
MESH_REACH = 1e6
#: a crown mesh thinner than this share of its size is flat (Suzanne scaled to 1e-9 on z grew a
#: tree into one voxel layer; a 5 m plane 10 um thick, 2e-6, grew 1,757 nodes in one layer of 4 cm
#: voxels, a 1 mm x 1 mm x 10 m needle a 28-node pole); the thinnest real crowns (a hedge wall) are a
#: tenth of their size, and 3 mm on a 3 m crown is thinner than its twigs
FLAT_SHARE = 1e-3


def check_crown_mesh(vertices):
    """Refuse a crown mesh of an absurd size or far out of reach, before voxelizing it (the
    voxelizer says what is wrong with an empty, malformed or non-finite mesh)."""
    try:
        v = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError):
        return
    if v.ndim != 2 or v.shape[1] != 3 or not len(v):
        return
    # the voxelizer's own kernel (compiled for it anyway): numpy's min/max down the columns took
    # 27 ms at 500k vertices, this 2 ms
    lo, hi, bad = _bounds_and_finite(np.ascontiguousarray(v))
    if bad:
        return
    sides = hi - lo
    reach = float(max(np.abs(lo).max(), np.abs(hi).max()))
    side, thin = float(sides.max()), float(sides.min())
    low, high = MESH_SIDE_RANGE
    if side > high or 0.0 < side < low:
        raise TreeGrowthError(f"the crown mesh is {side:.3g} m across: a crown between {low:g} m and {high:g} m "
                              "grows a tree; check the object's scale and the file's units")
    if 0.0 < thin < FLAT_SHARE * side:  # (exactly 0: the voxelizer's own "flat" message)
        raise TreeGrowthError(f"the crown mesh is flat or a thin line: {thin:.3g} m thick and {side:.3g} m across "
                              "(a plane, or a scale of nearly 0 on an axis?): it has no volume to grow into; "
                              "give it thickness (Solidify) or scale it up on that axis")
    if reach > MESH_REACH:
        raise TreeGrowthError(f"the crown mesh reaches {reach:.3g} m from the origin, beyond {MESH_REACH:.0e} m: "
                              "Blender keeps positions in 32-bit floats, centimetres apart out there; move "
                              "the crown nearer the origin")


def _check_pair(mesh):
    if not isinstance(mesh, (tuple, list)) or len(mesh) != 2:
        raise TreeGrowthError("a crown mesh is a pair (vertices, triangles)")


def crown_volume(request: GrowRequest, mesh=None, timings=None, progress=None):
    """The crown's voxels: the mesh's (``mesh`` = (vertices, triangles) in world space) or the
    mesh-free shape's, reporting ``progress`` as it goes (it may raise GrowCancelled)."""
    timings = checked_hooks(timings, progress)
    crown, vox = request.crown, request.voxels
    if crown.shape == "mesh":
        if mesh is None:
            raise TreeGrowthError("this crown is a mesh: give its vertices and triangles (or pick a "
                                  "mesh-free crown shape)")
        _check_pair(mesh)
        check_crown_mesh(mesh[0])
        # (progress and cancel: a file of 20,000 coincident cubes voxelizes for ~50 s)
        return timings.run("voxelize", voxelize, mesh[0], mesh[1], vox.resolution, vox.mode, progress)
    volume = timings.run("voxelize", SHAPES[crown.shape], crown.center(), crown.size, vox.resolution, progress)
    # its tree stands on its Base (the 3D cursor), not on z = 0: a Base at z = 1e5 grew a 100 km trunk
    volume.ground = float(crown.location[2])
    return volume


def grow_estimate(request: GrowRequest, volume):
    """core/budget.py's upper bound of the grow's nodes and memory."""
    return _budget.estimate_grow(volume, request.generator, request.params)


def over_budget(request: GrowRequest, volume):
    """(estimate, limit in bytes) when the grow would pass the machine's limit, else None."""
    estimate = grow_estimate(request, volume)
    if estimate.bytes <= _budget.memory_limit():
        return None
    return estimate, _budget.memory_limit()


def check_budget(request: GrowRequest, volume, limit=None):
    """Refuse before the work when the tree would not fit in memory (TreeGrowthError quoting the
    estimate). Returns the estimate."""
    return _budget.check(grow_estimate(request, volume), limit)


def check_mesh_budget(request: GrowRequest, skeleton, limit=None, crown_extent=None, **leaf_counts):
    """The same before building the tree's mesh (bark and leaves) of ``skeleton`` with the request's
    look (automatic leaves for a crown ``crown_extent`` m across); ``leaf_counts`` (leaf_vertices=,
    ...) for a leaf object other than the built-in one."""
    return _budget.check_mesh(skeleton, look_for_crown(request.look, crown_extent), limit, **leaf_counts)


def look_for_crown(look, crown_extent):
    """``look`` (a Look) with its automatic leaf size and density filled in for this crown."""
    return make_look(**with_auto_leaves(dataclasses.asdict(look), crown_extent))


def grow_in_volume(volume, request: GrowRequest, timings=None, progress=None):
    """Grow into ``volume`` and assign da Vinci radii. Returns (skeleton, info dict)."""
    timings = checked_hooks(timings, progress)
    if volume.is_empty():
        raise TreeGrowthError("the crown has no inside at this voxel detail: nothing to grow into "
                              "(is the mesh closed, or is the detail too low for a thin crown?)")
    extra = {"progress": stage_progress(progress, 0.1, 0.95)} if progress is not None else {}
    params = {k: v for k, v in vars(request.params).items()}
    skeleton = timings.run("grow", grow, volume, request.generator, request.seed, **extra, **params)
    skeleton = split_long_segments(skeleton)  # a long straight span stays straight in the bark
    tip_radius = request.radii.tip_radius or auto_tip_radius(volume, len(skeleton.tips()), request.radii.exponent)
    taper = {"taper": request.radii.taper}
    timings.run("radii", assign_radii, skeleton, tip_radius, request.radii.exponent, **taper)
    if progress is not None:
        progress(1.0)
    info = {
        "request": request.to_dict(),
        "generator": request.generator,
        "seed": request.seed,
        "params": request.to_dict()["params"],
        "tip_radius": float(tip_radius),
        "exponent": request.radii.exponent,
        "nodes": len(skeleton),
        "voxel_shape": list(volume.shape),
        "voxel_size": volume.voxel_size,
        "voxel_resolution": request.voxels.resolution,
        "voxel_mode": request.voxels.mode,
        "crown_extent": crown_extent(volume),
    }
    return skeleton, info


def grow_request(request: GrowRequest, mesh=None, timings=None, progress=None, volume=None, budget=True):
    """The one path every grow takes (Python API, Blender, CLI, batch).

    Returns (skeleton with radii, info dict, crown volume). Nothing but the returned objects
    is touched, so a failure at any stage leaves nothing behind. ``volume`` skips voxelizing
    (it must be this request's crown); ``budget=False`` grows even past the memory budget
    (the user was asked and said yes).
    """
    if not isinstance(request, GrowRequest):
        raise TreeGrowthError(f"grow_request wants a GrowRequest, not {type(request).__name__}")
    timings = checked_hooks(timings, progress)
    if volume is None:
        volume = crown_volume(request, mesh, timings, stage_progress(progress, 0.0, 0.1))
    if progress is not None:
        progress(0.1)
    if budget:
        check_budget(request, volume)
    skeleton, info = grow_in_volume(volume, request, timings, progress)
    check_not_near_empty(request, volume, skeleton)
    check_trunk_width(request, volume, skeleton)
    return skeleton, info, volume


# -- the keyword forms of before the request, kept for scripts ------------------------------
def grow_tree(volume, generator="space_colonization", seed=0, params=None, tip_radius=None,
              exponent=2.0, timings=None, progress=None):
    """Grow into ``volume`` with these settings (see ``GrowRequest``). Returns (skeleton, info)."""
    request = GrowRequest.build(generator=generator, seed=seed, params=params,
                                radii={"tip_radius": float(tip_radius or 0.0), "exponent": exponent})
    return grow_in_volume(volume, request, timings, progress)


def grow_tree_from_mesh(vertices, triangles, resolution=128, mode="robust", **kwargs):
    timings = checked_hooks(kwargs.pop("timings", None), None)
    request = GrowRequest.build(
        generator=kwargs.pop("generator", "space_colonization"), seed=kwargs.pop("seed", 0),
        params=kwargs.pop("params", None), voxels={"resolution": resolution, "mode": mode},
        radii={"tip_radius": float(kwargs.pop("tip_radius", None) or 0.0), "exponent": kwargs.pop("exponent", 2.0)})
    if kwargs:
        raise TreeGrowthError(f"unknown setting(s) {', '.join(sorted(kwargs))}")
    return grow_request(request, mesh=(vertices, triangles), timings=timings)
