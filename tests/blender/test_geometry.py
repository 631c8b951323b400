"""Bark and leaves made by geometry nodes: one closed piece per chain, UVs, budget and
level of detail, leaves (built-in, own object, collection, off), leaves follow the pose."""
import numpy as np
import pytest

import bpy

from tree_growth.core import ellipsoid
from tree_growth.core import chains
from tree_growth.core.chains import chain_attributes, chain_layout
from tree_growth.core.pipeline import grow_tree
from tree_growth.core.radii import assign_radii
from tree_growth.core.skeleton import Skeleton
from tree_growth.blender import geometry_nodes, materials, tree_object


def fork_tree():
    """Trunk 0 -> 1 -> 2 -> 4, a side limb 1 -> 3 -> 5."""
    positions = np.array([[0, 0, 0], [0, 0, 1.0], [0.15, 0.05, 2.0], [0.6, 0.1, 1.6], [0.2, 0.3, 2.6],
                          [1.0, 0.2, 2.0]])
    return assign_radii(Skeleton(positions, [-1, 0, 1, 1, 2, 3]), tip_radius=0.04)


_grown = {}


def grown_tree(generator="space_colonization"):
    if generator not in _grown:
        volume = ellipsoid(center=(0, 0, 3), size=(3, 3, 3), resolution=48)
        _grown[generator] = grow_tree(volume, generator, seed=2)[0]
    return _grown[generator].copy()


def arrays(obj):
    mesh = tree_object.evaluated_tube_mesh(obj)
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    return mesh, co.reshape(-1, 3).astype(np.float64)


def attr(mesh, name, dtype=np.float32, domain_len=None, width=1, field="value"):
    out = np.empty((domain_len or len(mesh.vertices)) * width, dtype)
    mesh.attributes[name].data.foreach_get(field, out)
    return out.reshape(-1, width) if width > 1 else out


def face_materials(mesh):
    index = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("material_index", index)
    return np.array([mesh.materials[i].name for i in index]) if len(index) else np.array([])


def components(mesh, face_mask=None):
    """Number of connected pieces among the faces in ``face_mask`` (vertex-connected)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    start = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", start)
    total = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_total", total)
    corner_vert = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", corner_vert)
    face_of_corner = np.repeat(np.arange(len(start)), total)
    keep = np.ones(len(corner_vert), bool) if face_mask is None else face_mask[face_of_corner]
    nv = len(mesh.vertices)
    graph = coo_matrix((np.ones(keep.sum()), (corner_vert[keep], nv + face_of_corner[keep])),
                       shape=(nv + len(start),) * 2)
    _, labels = connected_components(graph, directed=False)
    return len(np.unique(labels[nv + face_of_corner[keep]]))


def bark_only(obj):
    geometry_nodes.set_look(obj, leaves=False)
    return arrays(obj)


def test_one_closed_piece_per_chain_with_no_nan():
    skel = grown_tree()
    obj = tree_object.build_tree_object(skel)
    mesh, co = bark_only(obj)
    layout = chain_layout(skel.parents, skel.radii)
    assert components(mesh) == layout.chain_count
    # closed: every edge has exactly two faces (the tip caps are dots, the lateral starts hidden)
    corner_edge = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("edge_index", corner_edge)
    assert np.all(np.bincount(corner_edge, minlength=len(mesh.edges)) == 2)
    normals = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("normal", normals)
    assert np.all(np.isfinite(co)) and np.all(np.isfinite(normals))
    # every bark vertex names a node close to it (its limb's nearest kept node), never another limb's
    node = attr(mesh, "tg_node", np.int32)
    assert node.min() >= 0 and node.max() < len(skel)
    local = skel.positions - skel.positions[0]
    reach = 2.5 * _longest_kept_span(skel, layout) + 2.0 * skel.radii.max()
    assert np.linalg.norm(co - local[node], axis=1).max() < reach


def _longest_kept_span(skel, layout):
    """The longest distance between consecutive control points the bark keeps (a straight run of
    nodes is one span once the level of detail drops its inner points)."""
    keep = chain_attributes(skel, layout)["keep"] >= geometry_nodes.KEEP_TOLERANCE
    points = skel.positions[layout.node]
    longest = 0.0
    for c in range(layout.chain_count):
        kept = points[layout.offsets[c]:layout.offsets[c + 1]][keep[layout.offsets[c]:layout.offsets[c + 1]]]
        if len(kept) > 1:
            longest = max(longest, float(np.linalg.norm(np.diff(kept, axis=0), axis=1).max()))
    return longest


def test_uvs_wrap_once_and_v_runs_along():
    obj = tree_object.build_tree_object(fork_tree(), look={"sides": 8})
    mesh, co = bark_only(obj)
    uv = attr(mesh, geometry_nodes.UV_NAME, domain_len=len(mesh.loops), width=2, field="vector")
    assert np.all(np.isfinite(uv)) and uv[:, 0].min() >= 0 and uv[:, 0].max() <= 1.0 + 1e-6
    start = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", start)
    total = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_total", total)
    quads = total == 4
    u = uv[start[quads][:, None] + np.arange(4)][..., 0]
    u = u[(np.abs(u - u[:, :1]) > 1e-6).sum(1) == 2]  # the tubes' sides (a twig's cap is a quad too)
    fewest = max(round(8 / geometry_nodes.TWIG_RINGS), 3)  # a twig's tube has fewer sides
    assert (u.max(1) - u.min(1)).max() <= 1.0 / fewest + 1e-5  # no quad spans the whole wrap
    assert uv[:, 1].max() > 1.0  # v counts circumferences up the trunk


def test_a_twigs_tube_has_fewer_sides_and_more_rings_for_the_same_triangles():
    """A twig's chain (chains.tube_classes): TWIG_RINGS times fewer sides and as many times the
    rings along its span, so its bends read as curves; the trunk (a bough) gets BOUGH_SIDES times
    the sides, a limb the Sides setting."""
    from support import forked_tree
    skel, side, twig, top = forked_tree()
    obj = tree_object.build_tree_object(skel, look={"flare": 0.0, "leaves": False, "sides": 10, "rings": 2})
    mesh, co = arrays(obj)
    piece = _pieces(mesh)
    node = attr(mesh, "tg_node", np.int32)
    children = np.flatnonzero(skel.parents == twig)
    tip = children[np.argmin(skel.radii[children])]  # the twig (the trunk goes on in the other)
    twig_piece = piece[np.flatnonzero(node == tip)[0]]
    trunk_piece = piece[np.flatnonzero(node == 0)[0]]
    twig_sides = 10 // geometry_nodes.TWIG_RINGS
    # the twig: one span (its fork copy and its tip), 2 x TWIG_RINGS rings along it
    assert (piece == twig_piece).sum() == (1 + 2 * geometry_nodes.TWIG_RINGS) * twig_sides
    assert (piece == trunk_piece).sum() % round(10 * geometry_nodes.BOUGH_SIDES) == 0


def test_triangle_budget_and_levels_of_detail():
    skel = grown_tree()
    obj = tree_object.build_tree_object(skel)
    geometry_nodes.set_look(obj, leaves=False)
    counts = {}
    for level in ("high", "medium", "low"):
        geometry_nodes.set_look(obj, detail=level)
        counts[level] = tree_object.evaluated_mesh_stats(obj)["triangles"]
    assert counts["high"] / len(skel) <= 60
    assert counts["medium"] < 0.6 * counts["high"] and counts["low"] < 0.25 * counts["high"]
    assert counts["low"] > 0


def test_the_twigs_end_in_a_point_and_the_trunk_flares():
    skel = fork_tree()
    obj = tree_object.build_tree_object(skel, look={"flare": 1.0})
    mesh, co = bark_only(obj)
    node = attr(mesh, "tg_node", np.int32)
    radius = attr(mesh, "tg_radius")
    for tip in skel.tips():
        assert radius[node == tip].min() < 0.15 * skel.radii[tip]
    base = radius[(node == 0) & (np.abs(co[:, 2]) < 1e-6)]
    assert base.max() > 1.8 * skel.radii[0]  # flare 1.0: about twice as wide at the ground
    geometry_nodes.set_look(obj, flare=0.0)
    mesh, co = arrays(obj)
    assert attr(mesh, "tg_radius").max() <= skel.radii[0] * 1.0001


def test_leaves_on_by_default_with_their_own_material_and_a_switch():
    obj = tree_object.build_tree_object(grown_tree())
    mesh, co = arrays(obj)
    names = face_materials(mesh)
    assert {materials.BARK_NAME, materials.LEAF_NAME} == set(names)
    leaf_faces = names == materials.LEAF_NAME
    assert leaf_faces.sum() > 100
    assert "leaf" in materials.LEAF_NAME.lower()
    node = attr(mesh, "tg_node", np.int32)
    assert node.min() >= 0 and node.max() < obj["tg_nodes"]
    for material in mesh.materials:  # coloured in Workbench
        assert max(material.diffuse_color[:3]) > 0.1 and material.diffuse_color[:3] != (0.8, 0.8, 0.8)
    geometry_nodes.set_look(obj, leaves=False)
    assert materials.LEAF_NAME not in face_materials(arrays(obj)[0])


def test_leaf_density_size_and_orientation():
    obj = tree_object.build_tree_object(grown_tree())

    def leaf_vertices():
        mesh, co = arrays(obj)
        faces = face_materials(mesh) == materials.LEAF_NAME
        return faces.sum(), co

    base, _ = leaf_vertices()
    geometry_nodes.set_look(obj, leaf_density=2 * geometry_nodes.get_look(obj, "leaf_density"))
    assert leaf_vertices()[0] == pytest.approx(2 * base, rel=0.15)
    def level(orientation):  # mean |z| of the leaves' face normals: 1 = lying flat
        geometry_nodes.set_look(obj, leaf_orientation=orientation)
        mesh, co = arrays(obj)
        normals = np.empty(len(mesh.polygons) * 3, np.float32)
        mesh.polygons.foreach_get("normal", normals)
        leaf = face_materials(mesh) == materials.LEAF_NAME
        assert leaf.sum() > 0 and np.all(np.isfinite(co))
        return np.abs(normals.reshape(-1, 3)[leaf, 2]).mean()

    levels = {o: level(o) for o in ("up", "outward", "random", "along")}
    assert levels["up"] > 0.85 and levels["along"] > 0.7 and levels["outward"] > 0.7
    assert 0.3 < levels["random"] < 0.7  # random directions: |cos| averages 1/2
    geometry_nodes.set_look(obj, leaf_reach=1.0)
    assert 0 < leaf_vertices()[0] < 2 * base


def test_own_leaf_object_and_collection():
    obj = tree_object.build_tree_object(fork_tree(), look={"leaf_density": 5.0, "leaf_reach": 100.0})
    bpy.ops.mesh.primitive_cube_add(size=0.5)
    cube = bpy.context.active_object
    cube.data.materials.append(bpy.data.materials.new("Cube leaf"))
    geometry_nodes.set_look(obj, leaf_object=cube)
    mesh, _ = arrays(obj)
    names = set(face_materials(mesh))
    assert "Cube leaf" in names and materials.LEAF_NAME not in names
    leaves = bpy.data.collections.new("Leaves")
    for name in ("A leaf", "B leaf"):
        bpy.ops.mesh.primitive_plane_add(size=0.3)
        plane = bpy.context.active_object
        plane.name = name
        plane.data.materials.append(bpy.data.materials.new(name))
        leaves.objects.link(plane)
    geometry_nodes.set_look(obj, leaf_collection=leaves, leaf_density=40.0)
    names = set(face_materials(arrays(obj)[0]))
    assert {"A leaf", "B leaf"} <= names and "Cube leaf" not in names


def test_leaves_follow_their_twigs_when_the_tree_is_posed():
    skel = fork_tree()
    obj = tree_object.build_tree_object(skel, look={"leaf_density": 20.0, "leaf_reach": 100.0})
    mesh, co = arrays(obj)
    leaf = np.zeros(len(mesh.vertices), bool)
    corner_vert = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", corner_vert)
    start = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_start", start)
    leaf[corner_vert[start[face_materials(mesh) == materials.LEAF_NAME]]] = True
    node = attr(mesh, "tg_node", np.int32)
    on_side_limb = leaf & (node == 5)  # on the edge 3 -> 5: both ends move
    assert on_side_limb.sum() > 0
    before = co[on_side_limb].copy()
    moved = skel.positions.copy()
    moved[[3, 5]] += [0.0, 0.0, 0.5]
    tree_object.set_pose(obj, moved)
    mesh, co_after = arrays(obj)
    assert len(co_after) == len(co)  # same leaves (placed by rest length)
    assert np.allclose(co_after[on_side_limb] - before, [0.0, 0.0, 0.5], atol=1e-4)
    assert np.allclose(co_after[leaf & (node == 4)], co[leaf & (node == 4)], atol=1e-5)  # the others stay


def test_group_is_shared_and_rebuilt_when_outdated():
    a = tree_object.build_tree_object(fork_tree(), name="A")
    b = tree_object.build_tree_object(fork_tree(), name="B")
    group = a.modifiers[geometry_nodes.MODIFIER_NAME].node_group
    assert b.modifiers[geometry_nodes.MODIFIER_NAME].node_group is group
    extra = group.nodes.new("NodeFrame").name
    assert geometry_nodes.tree_group() is group and extra in group.nodes
    group[geometry_nodes.VERSION_KEY] = 0  # made by an older version: rebuilt in place
    nested = sorted(g.name for g in bpy.data.node_groups)
    assert geometry_nodes.tree_group() is group and extra not in group.nodes
    assert sorted(g.name for g in bpy.data.node_groups) == nested  # its parts rebuilt in place too
    assert tree_object.evaluated_mesh_stats(a)["vertices"] > 0


def test_the_tree_is_made_of_small_node_groups():
    """Blender updates a whole node tree after every node, link and value a script sets: one group
    of 407 nodes took 1.0 s of make demo's 4.5 s to build (quadratic), in parts 0.27 s."""
    tree_object.build_tree_object(fork_tree(), name="A")
    sizes = {g.name: len(g.nodes) for g in bpy.data.node_groups}
    assert sum(sizes.values()) > 300 and max(sizes.values()) <= 100, sizes
    assert all(name.startswith(".") for name in sizes if name != geometry_nodes.GROUP_NAME)  # not in Add menus


def _pieces(mesh):
    """Each vertex's tube piece (connected component of the bark)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    ev = np.empty(len(mesh.edges) * 2, np.int32)
    mesh.edges.foreach_get("vertices", ev)
    ev = ev.reshape(-1, 2)
    n = len(mesh.vertices)
    graph = coo_matrix((np.ones(len(ev)), (ev[:, 0], ev[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _rings(co, piece, which, sides):
    """(centres, radii) of one piece's rings, in order along its curve (Curve to Mesh lays a
    tube's vertices ring after ring)."""
    ring = co[piece == which].reshape(-1, sides, 3)
    centre = ring.mean(1)
    return ring, centre, np.linalg.norm(ring - centre[:, None], axis=2).mean(1)


def _beyond_tube(points, centre, radius):
    """How far each point lies outside the tube through ``centre`` (ring centres) of ``radius``."""
    a, b = centre[:-1], centre[1:]
    ab = b - a
    out = np.empty(len(points))
    for k, x in enumerate(points):
        t = np.clip(np.einsum("ij,ij->i", x - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0.0, 1.0)
        d = np.linalg.norm(x - (a + t[:, None] * ab), axis=1) - (radius[:-1] + t * (radius[1:] - radius[:-1]))
        out[k] = d.min()
    return out


def test_a_thick_side_limb_grows_out_of_its_parent_with_a_collar_and_no_cap_showing():
    """The known fork (tests/support.py): the side limb's tube starts inside the trunk's bark (its
    start cap and first rings hidden), swells into a collar where it leaves the trunk, eases back
    to its own radius a few radii out, and the drag's skinning moves the collar with the limb."""
    from support import forked_tree
    from tree_growth.core import skinning
    skel, side, twig, top = forked_tree()
    obj = tree_object.build_tree_object(skel, look={"flare": 0.0, "leaves": False})
    mesh, co = arrays(obj)
    # the trunk and the side limb are boughs (chains.tube_classes): BOUGH_SIDES times the sides
    sides = round(geometry_nodes.get_look(obj, "sides") * geometry_nodes.BOUGH_SIDES)
    node = attr(mesh, "tg_node", np.int32)
    radius = attr(mesh, "tg_radius")
    piece = _pieces(mesh)
    trunk_piece = piece[np.flatnonzero(node == 0)[0]]
    trunk_ring, trunk_centre, trunk_radius = _rings(co, piece, trunk_piece, sides)
    trunk_inner = trunk_radius * np.cos(np.pi / sides)  # a ring's flat sides lie this far in
    local = skel.positions - skel.positions[0]
    children = np.flatnonzero(skel.parents == side)
    limb = children[np.argmax(np.linalg.norm(local[children, :2], axis=1))]  # the one leaving the trunk
    others = np.flatnonzero(piece != trunk_piece)
    limb_piece = piece[others[np.argmin(np.linalg.norm(co[others] - local[limb], axis=1))]]
    ring, centre, ring_radius = _rings(co, piece, limb_piece, sides)
    # the start cap (first ring) and every ring below the fork lie inside the trunk's bark; the
    # collar, welded to the trunk's side, stands at most WELD_PROUD of its width proud of it at the fork
    fork_at = int(np.argmin(np.abs(centre[:, 2] - local[side, 2])))
    hidden = _beyond_tube(ring[:fork_at].reshape(-1, 3), trunk_centre, trunk_inner)
    assert hidden.max() < 0.0, hidden.max()
    proud = _beyond_tube(ring[fork_at], trunk_centre, trunk_radius)
    assert proud.max() <= chains.WELD_PROUD * ring_radius[fork_at] * 1.05
    # the collar: just outside the trunk the limb is clearly wider than a few radii further out
    own = skel.radii[limb]
    off_axis = np.linalg.norm(centre[:, :2] - trunk_centre[np.argmin(np.abs(trunk_centre[:, 2] - local[side, 2])), :2],
                              axis=1)
    r_trunk = skel.radii[side]
    near = (off_axis > r_trunk) & (off_axis < r_trunk + own)
    first_span = np.linalg.norm(local[limb, :2] - local[side, :2])
    far = (off_axis > 0.99 * first_span) & (off_axis < 2.5 * first_span)  # its own radius again by its first node
    assert near.any() and far.any()
    assert ring_radius[near].min() > 1.2 * own
    assert ring_radius[far].max() < 1.05 * own
    # the drag's skinning: the collar's visible rings ride on the limb's segments, not the trunk's
    start, index = skinning_csr(skel.parents)
    segment = skinning.segment_of_vertex(co, node, local, skel.parents, skel.radii, start, index, own_radius=radius)
    collar = (piece == limb_piece) & (_beyond_tube(co, trunk_centre, trunk_radius) > 0.02 * r_trunk)
    in_limb = np.zeros(len(skel), bool)
    in_limb[limb] = True
    for k in range(limb + 1, len(skel)):
        in_limb[k] = in_limb[skel.parents[k]]
    assert collar.sum() > 2 * sides and np.all(in_limb[segment[collar]])


def skinning_csr(parents):
    from tree_growth.blender.drag_draw import children_csr
    return children_csr(parents)


def test_without_collars_the_old_layout_comes_back(monkeypatch):
    """COLLAR_RATIO past 1: no lateral gets a collar, the bark is the plain tubes of before."""
    from support import forked_tree
    from tree_growth.core import chains
    skel = forked_tree()[0]
    with_collars = tree_object.build_tree_object(skel, look={"leaves": False})
    tris = tree_object.evaluated_mesh_stats(with_collars)["triangles"]
    monkeypatch.setattr(chains, "COLLAR_RATIO", 2.0)
    plain = tree_object.build_tree_object(skel, look={"leaves": False})
    assert len(plain.data.vertices) == len(skel) + len(skel.tips()) - 1
    assert np.all(attr(plain.data, "tg_slide") == 0.0)
    plain_tris = tree_object.evaluated_mesh_stats(plain)["triangles"]
    # (the collars' spans, and the first nodes of an even fork's children, where they have
    # eased back to their own radius, stay at every level of detail)
    assert plain_tris < tris < 1.4 * plain_tris


def test_an_even_fork_flows_into_both_children_from_the_current_pose_and_skins_with_them():
    """The known fork's top (tests/support.py), two even children: the geometry nodes shift each
    child's first vertex out to the trunk's side where core/chains.py says (its rest pose), and
    again from the current pose when a limb is bent; the bark clearly past the fork rides on its
    own limb's segments in the drag's skinning."""
    from support import forked_tree
    from tree_growth.core import chains, skinning
    skel, _side, _twig, top = forked_tree()
    obj = tree_object.build_tree_object(skel, look={"flare": 0.0, "leaves": False})
    sides = round(geometry_nodes.get_look(obj, "sides") * geometry_nodes.BOUGH_SIDES)  # boughs
    children = np.flatnonzero(skel.parents == top)
    layout = chain_layout(skel.parents, skel.radii)

    def fork_rings(positions):
        """(centre of the trunk's ring at the fork, of the lateral's ring at its fork copy) as the
        bark has them, and where core/chains.py places those vertices, for ``positions``."""
        mesh, co = arrays(obj)
        piece = _pieces(mesh)
        node = attr(mesh, "tg_node", np.int32)
        posed = Skeleton(positions, skel.parents, skel.radii, skel.depth)
        placed = chain_attributes(posed, layout)["placed"]
        trunk_vertex = int(np.flatnonzero(layout.node[:layout.offsets[1]] == top)[0])
        (c,) = [c for c in range(1, layout.chain_count) if layout.node[layout.own_start[c] - 1] == top]
        wanted = (placed[trunk_vertex], placed[layout.offsets[c] + 1])
        got = []
        for lead_node, want in zip((0, int(layout.node[layout.own_start[c]])), wanted):
            which = piece[np.flatnonzero(node == lead_node)[0]] if lead_node == 0 else \
                piece[np.argmin(np.linalg.norm(co - positions[lead_node], axis=1))]
            _ring, centre, _r = _rings(co, piece, which, sides)
            got.append(centre[np.argmin(np.linalg.norm(centre - want, axis=1))])
        return np.array(got), np.array(wanted), mesh, co, piece, node

    got, wanted, mesh, co, piece, node = fork_rings(skel.positions)
    r_top = skel.radii[top]
    assert np.linalg.norm(got - wanted, axis=1).max() < 1e-3 * r_top
    assert np.linalg.norm(wanted[:, :2] - skel.positions[top, :2], axis=1).min() > 0.05 * r_top  # shifted out
    # the drag's skinning: past the fork, each child's bark rides on its own limb
    start, index = skinning_csr(skel.parents)
    segment = skinning.segment_of_vertex(co, node, skel.positions, skel.parents, skel.radii, start, index,
                                         own_radius=attr(mesh, "tg_radius"))
    subtree = np.full(len(skel), -1)
    for child in children:
        subtree[child] = child
    for k in range(len(skel)):
        if subtree[k] < 0 and skel.parents[k] >= 0 and subtree[skel.parents[k]] >= 0:
            subtree[k] = subtree[skel.parents[k]]
    past = (co[:, 2] > skel.positions[top, 2] + 1.5 * r_top) & (np.linalg.norm(co - skel.positions[top], axis=1)
                                                                  < 8 * r_top)  # the crotch, not the side limb
    for child in children:
        side = np.sign(skel.positions[child, 0] - skel.positions[top, 0])
        mine = past & (np.sign(co[:, 0] - skel.positions[top, 0]) == side) & \
            (np.abs(co[:, 0] - skel.positions[top, 0]) > r_top)
        assert mine.sum() > 2 * sides
        assert np.mean(subtree[segment[mine]] == child) > 0.99
    # bend the lateral 20 degrees further out about the fork: the shift follows the pose
    lateral = [k for k in children if k != layout.node[np.flatnonzero(layout.node[:layout.offsets[1]] == top)[0] + 1]][0]
    moving = subtree == lateral
    a = np.radians(20.0) * -np.sign(skel.positions[lateral, 0])
    turn = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    bent = skel.positions.copy()
    bent[moving] = (bent[moving] - bent[top]) @ turn.T + bent[top]
    tree_object.set_pose(obj, bent)
    got, wanted, *_ = fork_rings(bent)
    assert np.linalg.norm(got - wanted, axis=1).max() < 1e-3 * r_top
