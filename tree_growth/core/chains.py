"""The tree object's skeleton in "chain layout": one polyline per limb.

A chain starts at the root or at a fork and follows its leader at every fork (the thickest
child, or the straightest one nearly as thick: ``_dominant_children``) until it reaches a
tip, so a limb is one polyline and becomes one smooth tube. Every other child of a fork
starts a chain of its own whose first vertex is a copy of the fork node: the copy sits on
the parent's centreline, so the child's tube starts inside the parent's surface and no cap
or seam shows.

A thick lateral (``COLLAR_RATIO`` of its fork's radius, ``COLLAR_TWIGS`` twigs thick)
grows out of its parent with a collar instead of meeting it as a plain tube: its chain
starts with three copies, a *lead* (a copy of a node before the fork, ``_lead_far_enough``), the fork, and
the collar's *end* (the fork again). The geometry nodes slide the lead along the parent
to ``LEAD_DEPTH`` parent radii before the fork and the end out along the limb to just
past the parent's surface (``slide``, from the current pose, so a dragged limb keeps its
collar). The three are ``COLLAR_SWELL`` times as wide as the limb (never wider than the
parent's tube at the fork, nor than the parent just past it, so an even fork's two
children leave alike), and the limb eases to its own radius along its first span. The
tube so starts inside the parent, leaves through the fork with the parent's direction
half kept (the curve's automatic handle there), and is wider where it meets the parent,
as a branch collar is. The parent keeps its vertex at such a fork at every level of
detail, so its curve runs through the fork rather than bowing past the limb's start.
A node's own vertex always comes before its copies (the fork lies on an earlier chain).

At an *even* fork (a collared lateral at least ``EVEN_RATIO`` as thick as the parent's
continuation) no child is a side limb: the continuation's vertex on the parent's chain and
each even lateral's fork copy are ``_even_width`` wide (a collar, and at least
``EVEN_FILL`` of the parent, so three or four thin children still fill its section) and
are shifted out across the parent toward their child until their side is flush with the
parent's just below the fork (``shift``, placed by the geometry nodes from the current
pose). The parent's bark so runs on into every child: no rounded shoulder with the limbs
on top, no waist past the fork. An even lateral's lead lies at the node before the fork
(as wide as the parent lets it be there) and takes the parent's side over on the way up,
where the parent's tube narrows toward its shifted vertex; its collar's end is shifted
along, so the collar runs straight into the limb.

Everything here is bpy-free: flat arrays in, flat arrays out, numba kernels for the
per-node passes. The Blender side (blender/tree_object.py) moves these arrays in and
out of a mesh with ``foreach_set`` / ``foreach_get``.

Per-vertex arrays the geometry nodes read (besides the position):

* ``radius``: the tube radius, smooth along a chain (a limb never widens toward its tip,
  a fork's step is spread over the neighbouring spans), a lateral chain's copy vertex as
  wide as the child (a collar's copies wider), a tip a point;
* ``slide``: how far the geometry nodes slide a collar's lead (> 0) and end (< 0), 0 elsewhere;
* ``shift``: how far they shift an even fork's vertex out (> 0; an even lateral's collar
  end: < 0, along with its fork copy), 0 elsewhere;
* ``weld``: how far they move a collared side limb's lead, fork copy and (for a steep limb) its
  collar's end across the parent toward the limb (> 0, see ``_weld_collars``), 0 elsewhere;
* ``tube``: its chain's kind of tube, ``LIMB``, ``TWIG`` (fewer sides, more rings) or
  ``BOUGH`` (more sides), see ``tube_classes``;
* ``placed``: the points where the geometry nodes put them (the rest pose);
* ``length``: arc length from the root in metres (the bark shader's "along");
* ``bark_v``: length over circumference, accumulated from the root (the UV map's v);
* ``base``: arc length from the root over the root radius on the trunk chain, large
  elsewhere (the trunk flare reads it);
* ``keep``: how much the tube's shape changes if this vertex is left out, in radii
  (a Douglas-Peucker significance; chain ends, copies and a collared fork's parent vertex
  are infinite), so a level of detail is a threshold and straight spans get few rings;
* ``twig``: the square root of the number of tips a node carries, i.e. how many times as
  thick as a twig da Vinci's rule (exponent 2, no taper) makes it; leaves grow where it is
  small (a lead: infinite, it doubles its parent's span).
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

#: how thin a twig ends, as a fraction of its last node's radius (a point, not a cap)
TIP_FRACTION = 0.08
#: a chain goes on in the straightest child at least this thick (its radius over the thickest
#: one's), the thickest counting this much straighter (a cosine: about 15 degrees at 45)
LEADER_RATIO = 0.7
LEADER_BONUS = 0.2
#: a lateral chain starts at most this fraction of its parent's local radius wide
START_FRACTION = 0.92
#: a lateral at least this thick (its radius over its fork node's) and this many times as
#: thick as the thinnest twig gets a collar (see the module docstring)
COLLAR_RATIO = 0.3
COLLAR_TWIGS = 2.0
#: the collar: the lateral's radius at the fork over its own, and where its end sits (the
#: parent's radius plus this many of its own radii out from the fork, at most half the span)
COLLAR_SWELL = 1.35
COLLAR_LENGTH = 0.5
#: an even fork: a collared lateral at least this thick (its radius over its fork's
#: continuation's); its children all leave side by side, each shifted out to the parent's side
EVEN_RATIO = 0.7
#: an even fork's children leave at least this share of the parent's radius wide, so that
#: three or four thin ones still fill its section (they ease to their own over their first span)
EVEN_FILL = 0.7
#: an even lateral's lead (at the node before the fork, on the parent's axis) is this share of
#: the parent's width there: wide enough to take the parent's side over on the way up, narrow
#: enough that its flat start cap stays inside the parent where the parent's curve bends
EVEN_LEAD_FRACTION = 0.92
#: the bend (sine of the angle between a vertex's incoming and outgoing spans) from which an
#: even fork's vertex is shifted all the way (less, less: a straight continuation stays put)
SHIFT_FULL_SINE = 0.34
#: a collared lateral starts this many parent radii back along its parent (a lead inside it)
COLLAR_LEAD = True
LEAD_DEPTH = 2.0
#: how many spans back along the parent a side limb's lead may go to lie LEAD_DEPTH radii back,
#: and how far (radians) the chord from it to the fork may turn from the parent's last span
LEAD_STEPS = 8
LEAD_BEND = 0.35
#: a collared side limb's weld (``weld``): its lead and fork copy lie against the parent's side
#: toward the limb, the fork copy standing this share of its width proud of the parent's surface,
#: the lead in line with it and this share of its width (sunk in: a point down the parent)
WELD_PROUD = 0.15
WELD_TIP = 0.3
#: how deep (a share of the fork copy's width) the lead's outer side lies under the parent's surface:
#: shallow, so the collar comes out of the bark well down toward the lead and narrows to a point there
#: (in line with the fork copy it lay half a width deep, and the collar showed as a blunt stub)
WELD_SINK = 0.1
#: and this share of the parent's radius deeper, so the lead stays under the parent's facets (a ring of
#: 10 sides lies 4.9 % of its radius inside its circle between its vertices)
WELD_FACET = 0.05
#: below this sine between the limb and its parent the weld fades (a limb hugging its parent)
WELD_FULL_SINE = 0.25
#: a chain's kind of tube (``tube``): a twig's has fewer sides and more rings, a bough's more
#: sides; a bough starts at least BOUGH_SHARE as thick as the trunk (a tenth: where limbs a tenth to a
#: quarter of the trunk met their parent at 10 sides, their facets cut a saw-toothed seam into its bark)
LIMB, TWIG, BOUGH = 0, 1, 2
BOUGH_SHARE = 0.1
#: a bough's tube has this many times the sides (blender/geometry_nodes.py; core/budget.py counts them)
BOUGH_SIDES = 1.6
#: most curve segments a trunk span gets for the flare's shape (blender/tree_object.py)
TRUNK_MAX_RESOLUTION = 24
#: "infinitely" significant (chain ends) and "far from the base" markers
ALWAYS = 1.0e9


@dataclass(frozen=True)
class ChainLayout:
    """``node[v]``: the Skeleton node vertex ``v`` stands for; chain ``c`` is vertices
    ``offsets[c]:offsets[c+1]``; ``edges`` join consecutive vertices of a chain;
    ``own_start[c]``: chain ``c``'s first vertex that is not a copy of a node on another
    chain (its start copies are ``offsets[c]:own_start[c]``)."""
    node: np.ndarray
    offsets: np.ndarray
    edges: np.ndarray
    own_start: np.ndarray

    @property
    def vertex_count(self) -> int:
        return len(self.node)

    @property
    def chain_count(self) -> int:
        return len(self.offsets) - 1


def _dominant_children(parents, radii, positions=None):
    """Each node's leader, the child its chain goes on in (-1 for a tip): the thickest child
    (the first one on a tie), or with ``positions`` the straightest of the children at least
    ``LEADER_RATIO`` as thick, the thickest counting ``LEADER_BONUS`` straighter (a cosine)
    than it is. A limb then runs on the way it grows, and a side limb, not the limb itself,
    takes the sharp turn: no elbow showing the tube's end. numpy: once per layout, and its
    kernel cost every first tree 0.2-0.4 CPU s of compile."""
    n = parents.shape[0]
    kids = np.arange(1, n, dtype=np.int32)
    owner = parents[1:]
    widest = np.full(n, -np.inf)
    np.maximum.at(widest, owner, radii[1:])
    top = radii[1:] == widest[owner]
    if positions is not None:
        score = _straightness(parents, positions) + LEADER_BONUS * top
        score[radii[1:] < LEADER_RATIO * widest[owner]] = -np.inf
        best = np.full(n, -np.inf)
        np.maximum.at(best, owner, score)
        top = score == best[owner]
    first = np.full(n, n, np.int32)
    np.minimum.at(first, owner[top], kids[top])
    return np.where(first < n, first, -1).astype(np.int32)


def _straightness(parents, positions):
    """Per node but the root: the cosine between its branch and its parent's (the root's
    children: 1, all alike)."""
    positions = np.asarray(positions, dtype=np.float64)
    owner = parents[1:]
    out = positions[1:] - positions[owner]
    into = positions[owner] - positions[np.maximum(parents[owner], 0)]
    lengths = np.linalg.norm(out, axis=1) * np.linalg.norm(into, axis=1)
    cos = np.einsum("ij,ij->i", out, into) / np.maximum(lengths, 1e-300)
    return np.where((owner > 0) & (lengths > 0.0), cos, 1.0)


@numba.njit(cache=True, nogil=True, inline="always")
def _collar_copies(h, parents, radii, ratio, min_radius, lead):
    """How many copies of parent nodes lateral chain ``h`` starts with: 1 (the fork) for a
    thin one; a thick one 2 (the fork, then its collar's end), 3 with a lead before them."""
    p = parents[h]
    if radii[h] < ratio * radii[p] or radii[h] < min_radius:
        return 1
    return 3 if lead and p > 0 else 2


@numba.njit(cache=True, nogil=True)
def _layout_kernel(parents, dominant, radii, ratio, min_radius, lead):
    n = parents.shape[0]
    heads = np.empty(n, np.int32)
    chains = 0
    copies = 0
    for i in range(n):
        if i == 0 or dominant[parents[i]] != i:
            heads[chains] = i
            chains += 1
            if i != 0:
                copies += _collar_copies(i, parents, radii, ratio, min_radius, lead)
    offsets = np.empty(chains + 1, np.int32)
    own_start = np.empty(chains, np.int64)
    node = np.empty(n + copies, np.int32)
    v = 0
    for c in range(chains):
        h = heads[c]
        offsets[c] = v
        if h != 0:  # a lateral chain starts at copies of its fork node (and of the node before it)
            p = parents[h]
            k = _collar_copies(h, parents, radii, ratio, min_radius, lead)
            if k == 3:
                node[v] = parents[p]
                v += 1
            for _ in range(min(k, 2)):
                node[v] = p
                v += 1
        own_start[c] = v
        while h >= 0:
            node[v] = h
            v += 1
            h = dominant[h]
    offsets[chains] = v
    edges = np.empty((v - chains, 2), np.int32)
    e = 0
    for c in range(chains):
        for k in range(offsets[c], offsets[c + 1] - 1):
            edges[e, 0] = k
            edges[e, 1] = k + 1
            e += 1
    return node, offsets, edges, own_start


def own_starts_from_slides(offsets, slide) -> np.ndarray:
    """``own_start`` of a layout read back from a tree mesh, from its ``slide``s: a lateral
    starts with one copy of its fork, or with its collar's copies, which end in the collar's
    end (the only copy that slides back, ``slide`` < 0); the root chain with none."""
    offsets = np.asarray(offsets, dtype=np.int64)
    slide = np.asarray(slide)
    starts = offsets[:-1].copy()
    starts[1:] += 1
    ends = offsets[1:]
    for k in (1, 2):  # the collar's end is a lateral's second (no lead) or third vertex
        at = offsets[1:-1] + k
        inside = at < ends[1:] - 1
        hit = inside & (slide[np.minimum(at, len(slide) - 1)] < 0.0)
        starts[1:][hit] = at[hit] + 1
    return starts


def chain_layout(parents, radii, collars=True, positions=None) -> ChainLayout:
    """Chains of a tree given by ``parents`` (parents first, root 0) and ``radii``: the
    thickest child continues its parent's chain (the first one on a tie), or with ``positions``
    the straightest nearly as thick one (``_dominant_children``)."""
    parents = np.ascontiguousarray(parents, dtype=np.int32)
    radii = np.ascontiguousarray(radii, dtype=np.float64)
    if len(parents) < 2 or len(radii) != len(parents):
        raise ValueError("a chain layout needs at least two nodes and one radius per node")
    ratio = COLLAR_RATIO if collars else np.inf
    leaders = _dominant_children(parents, radii, positions)
    node, offsets, edges, own_start = _layout_kernel(parents, leaders, radii, ratio,
                                                     COLLAR_TWIGS * float(radii.min()), bool(COLLAR_LEAD))
    if positions is not None:
        _lead_far_enough(node, offsets, own_start, parents, leaders, radii, np.asarray(positions, dtype=np.float64))
    return ChainLayout(node, offsets, edges, own_start)


def _lead_far_enough(node, offsets, own_start, parents, leaders, radii, positions):
    """A side limb's lead copies a node far enough back along its parent for the weld to run
    ``LEAD_DEPTH`` parent radii down it: on short spans (space colonization's, shorter than the
    parent's radius) the node just before the fork is too near, and the collar ended in a
    flat-bottomed stub. Back along the parent's own chain only (never past its start), while the
    chord to the fork stays within ``LEAD_BEND`` of the parent's last span (the lead slides along
    the chord, inside the parent). An even fork's laterals keep the node before the fork (their
    lead takes the parent's side over on that one span). In numpy, one step back at a time for
    all leads at once: a kernel would add compile time to every first tree."""
    chains_ = np.flatnonzero(own_start[1:] - offsets[1:-1] == 3) + 1
    if not len(chains_):
        return
    child = node[own_start[chains_]]
    fork = parents[child]
    going_on = leaders[fork]
    side = ((fork > 0) & (going_on >= 0) & (radii[child] < EVEN_RATIO * radii[np.maximum(going_on, 0)])
            & (leaders[parents[fork]] == fork))  # the fork on its parent's chain, past its start
    lead_vertex, fork = offsets[chains_][side], fork[side]
    lead = parents[fork]
    into = positions[fork] - positions[lead]
    into /= np.maximum(np.linalg.norm(into, axis=1), 1e-300)[:, None]
    wanted = LEAD_DEPTH * radii[fork]
    for _ in range(LEAD_STEPS):
        back = parents[np.maximum(lead, 0)]
        chord = positions[fork] - positions[np.maximum(back, 0)]
        reach = np.linalg.norm(chord, axis=1)
        cosine = np.einsum("ij,ij->i", chord, into) / np.maximum(reach, 1e-300)
        go = ((np.linalg.norm(positions[fork] - positions[lead], axis=1) < wanted) & (lead > 0) & (back >= 0)
              & (leaders[np.maximum(back, 0)] == lead) & (cosine >= np.cos(LEAD_BEND)))
        if not go.any():
            break
        lead = np.where(go, back, lead)
    node[lead_vertex] = lead


def even_forks(layout: ChainLayout, radii) -> np.ndarray:
    """Per vertex: does it leave an even fork side by side with its siblings (the parent's
    own vertex at the fork, for its continuation, and each even lateral's fork copy)? In
    numpy: there are few, and a kernel would add compile time to every first tree."""
    node, offsets, own_start = layout.node, layout.offsets, layout.own_start
    copy = np.zeros(layout.vertex_count, bool)
    lateral_start = offsets[1:-1]
    for k in range(3):  # a lateral's start copies: at most three
        at = lateral_start + k
        copy[at[at < own_start[1:]]] = True
    first_vertex = np.empty(len(radii), np.int64)
    own = np.flatnonzero(~copy)
    first_vertex[node[own]] = own
    even = np.zeros(layout.vertex_count, bool)
    collared = np.flatnonzero(own_start[1:] - lateral_start == 3) + 1  # chains with a lead
    if not len(collared):
        return even
    fork = first_vertex[node[own_start[collared] - 1]]
    last = np.zeros(layout.vertex_count, bool)
    last[offsets[1:] - 1] = True
    going_on = np.minimum(fork + 1, layout.vertex_count - 1)
    # (a fork right where a lateral leaves its parent is no even fork: its "parent just
    # below" is a collar inside another limb's bark)
    is_even = (~last[fork] & ~copy[fork - 1]
               & (radii[node[own_start[collared]]] >= EVEN_RATIO * radii[node[going_on]]))
    even[fork[is_even]] = True
    even[offsets[collared[is_even]] + 1] = True
    return even


@numba.njit(cache=True, nogil=True)
def _radius_kernel(node, offsets, own_start, radii, out, even):
    """Tube radii: own radius, never wider than the vertex before, a 1-2-1 smoothing,
    then lateral starts clamped inside the parent and tips pulled to a point.

    ``even``: the vertices that leave an even fork side by side (``even_forks``): the
    parent's own vertex there, for its continuation, and each even lateral's fork copy."""
    chains = offsets.shape[0] - 1
    first_vertex = np.empty(radii.shape[0], np.int64)  # each node's own vertex (not a copy)
    for c in range(chains):
        for v in range(own_start[c], offsets[c + 1]):
            first_vertex[node[v]] = v
    for c in range(chains):
        a, b, s = offsets[c], offsets[c + 1], own_start[c]
        for v in range(a, s):  # the copies: as wide as the child's first node, a collar's wider
            out[v] = radii[node[s]] * (COLLAR_SWELL if s - a > 1 else 1.0)
        out[s] = radii[node[s]] if s == a else min(radii[node[s]], out[s - 1])
        for v in range(s + 1, b):
            out[v] = min(radii[node[v]], out[v - 1])
            if even[v - 1]:  # the continuation of an even fork: a collar of its own
                out[v - 1] = _even_width(radii[node[v]], out[v - 1])
        for _ in range(2):  # spread a fork's step over the spans around it
            first = s if s > a else a + 1
            prev = min(out[first - 1], radii[node[s]])  # a collar's swelling stays its own
            for v in range(first, b - 1):
                here = out[v]
                if even[v]:  # an even fork's vertex keeps its collar, its child eases from it
                    prev = min(here, radii[node[v + 1]])
                    continue
                after = out[v + 1]
                if even[v + 1]:  # below an even fork the parent is its own width
                    after = min(radii[node[v + 1]], here)
                out[v] = 0.25 * prev + 0.5 * here + 0.25 * after
                prev = here
        out[b - 1] = out[b - 1] * TIP_FRACTION
    last = np.empty(out.shape[0], np.bool_)  # a chain's last vertex
    for v in range(out.shape[0]):
        last[v] = False
    for c in range(chains):
        last[offsets[c + 1] - 1] = True
    for c in range(1, chains):  # inside the parent's tube at the fork
        fork = first_vertex[node[own_start[c] - 1]]
        even_lateral = own_start[c] - offsets[c] == 3 and even[offsets[c] + 1]
        if even_lateral:  # side by side with the continuation, as wide as the parent allows
            widest = START_FRACTION * min(radii[node[fork]], out[fork - 1])
        else:
            widest = START_FRACTION * out[fork]
            if own_start[c] - offsets[c] > 1 and not last[fork]:
                # a collar no wider than the parent just past the fork: at an even fork the two
                # children leave alike (a Y), not a fat lateral beside a thin continuation
                widest = min(widest, out[fork + 1])
        for v in range(offsets[c], own_start[c]):
            out[v] = _even_width(radii[node[own_start[c]]], radii[node[fork]]) if even_lateral else out[v]
            out[v] = min(out[v], widest)
        if even_lateral:  # its lead, at the node before the fork: as wide as the parent lets it
            out[offsets[c]] = EVEN_LEAD_FRACTION * out[fork - 1]
    return first_vertex


@numba.njit(cache=True, nogil=True, inline="always")
def _even_width(child, parent):
    """How wide a child leaves an even fork: a collar, and together with its siblings
    (each flush with one side of the parent) wide enough to fill the parent's section."""
    return min(START_FRACTION * parent, max(COLLAR_SWELL * child, EVEN_FILL * parent))


@numba.njit(cache=True, nogil=True)
def _slide_kernel(points, node, offsets, own_start, first_vertex, radius, even, slide, placed):
    """Where the geometry nodes put a collared lateral's copies (blender/geometry_nodes.py):
    ``slide`` > 0 (its lead) slides from the next vertex toward its own node, that far,
    at most the whole span; < 0 (its collar's end) from its node toward the next vertex,
    -slide far, at most half the span; 0 stays. ``placed``: the points so placed."""
    for v in range(points.shape[0]):
        slide[v] = 0.0
        for k in range(3):
            placed[v, k] = points[v, k]
    for c in range(1, offsets.shape[0] - 1):
        a, s = offsets[c], own_start[c]
        if s - a < 2:
            continue
        parent_radius = radius[first_vertex[node[s - 1]]]
        slide[s - 1] = -(parent_radius + COLLAR_LENGTH * radius[s])
        if s - a == 3:
            # an even lateral's lead goes all the way back to the node before the fork: the
            # parent's tube narrows over that whole span toward its shifted fork vertex, and
            # the lateral's widens over the same span to take its side over (no waist, no rim)
            slide[a] = ALWAYS if even[a + 1] else LEAD_DEPTH * parent_radius
        for v in range(a, s):
            if slide[v] == 0.0:
                continue
            dx, dy, dz = points[v + 1, 0] - points[v, 0], points[v + 1, 1] - points[v, 1], points[v + 1, 2] - points[v, 2]
            span = np.sqrt(dx * dx + dy * dy + dz * dz)
            if span <= 0.0:
                continue
            if slide[v] > 0.0:  # from the next vertex back toward this one
                t = 1.0 - min(slide[v], span) / span
            else:
                t = min(-slide[v], 0.5 * span) / span
            placed[v, 0] = points[v, 0] + t * dx
            placed[v, 1] = points[v, 1] + t * dy
            placed[v, 2] = points[v, 2] + t * dz


def _weld_collars(points, placed, layout, first_vertex, radius, even, weld):
    """A collared side limb (not an even one) lies against its parent where it leaves:
    its fork copy moves across the parent toward the limb until it stands ``WELD_PROUD``
    of its width proud of the parent's surface, its lead (made ``WELD_TIP`` as wide) until its
    outer side lies just under the parent's surface (``lead_sink``) (as far as the fork copy
    when that was held back),
    its collar's end at least as far from the parent's axis; never farther out than the limb's
    first own node. The limb's base so swells out of the parent's side and runs down
    it to a point, as a branch collar does, instead of a round tube end lying on the bark.
    ``weld``: how far (in metres) the geometry nodes move them (from the current pose, see
    blender/geometry_nodes.py), 0 elsewhere; ``placed`` and the leads' ``radius`` are set
    to match. In numpy: a few per tree, and a kernel would add compile time to every first tree."""
    weld[:] = 0.0
    offsets, own_start, node = layout.offsets, layout.own_start, layout.node
    lateral = np.arange(1, layout.chain_count)
    lead = offsets[lateral]
    side = lead[(own_start[lateral] - lead == 3) & ~even[np.minimum(lead + 1, len(even) - 1)]]
    if not len(side):
        return
    fork_copy, own = side + 1, side + 3
    across = _across(points[fork_copy] - points[side], points[own] - points[fork_copy])
    parent = radius[first_vertex[node[fork_copy]]]
    radius[side] = WELD_TIP * radius[fork_copy]
    weld[fork_copy] = across[1] * np.maximum(parent - (1.0 - WELD_PROUD) * radius[fork_copy], 0.0)
    # no farther out than the limb's first own node: a steep limb on short spans (space colonization)
    # leaves the parent above it, and a collar standing proud below that was an island of bark
    reach = np.einsum("ij,ij->i", points[own] - points[fork_copy], across[0])
    weld[fork_copy] = np.minimum(weld[fork_copy], np.maximum(reach, 0.0))
    # the lead just under the parent's surface, so the swelling rises out of the parent's side from
    # near it; in line with the fork copy (no farther out) where the fork copy was held back above
    flush = across[1] * np.maximum(parent - radius[side] - lead_sink(radius[fork_copy], parent), 0.0)
    held = weld[fork_copy] < across[1] * np.maximum(parent - (1.0 - WELD_PROUD) * radius[fork_copy], 0.0) - 1e-12
    weld[side] = np.where(held, weld[fork_copy], np.maximum(flush, weld[fork_copy]))
    # the collar's end no nearer the parent's axis than the fork copy: a steep limb's end (just
    # past the parent's surface along the limb, from the axis) lay back inside, and the weld
    # showed as an island of bark on the parent below the limb
    end = side + 2
    lateral = np.einsum("ij,ij->i", placed[end] - points[fork_copy], across[0])
    weld[end] = np.maximum(weld[fork_copy] - lateral, 0.0)
    for v in (fork_copy, side, end):
        placed[v] += across[0] * weld[v][:, None]


def lead_sink(width, parent):
    """How deep a welded lead's outer side lies under its parent's surface (``WELD_SINK``,
    ``WELD_FACET``), for a fork copy ``width`` wide on a parent of radius ``parent``."""
    return WELD_SINK * width + WELD_FACET * parent


def _across(into, out):
    """Unit vectors across ``into`` toward ``out`` (rows), and how fully to use them: 1 from
    a sine of ``WELD_FULL_SINE`` between the two on, less below (0 for parallel ones)."""
    into = into / np.maximum(np.linalg.norm(into, axis=1), 1e-300)[:, None]
    across = out - np.einsum("ij,ij->i", out, into)[:, None] * into
    length = np.linalg.norm(across, axis=1)
    sine = length / np.maximum(np.linalg.norm(out, axis=1), 1e-300)
    return across / np.maximum(length, 1e-300)[:, None], np.minimum(sine / WELD_FULL_SINE, 1.0)


def _shift_even(placed, even, slide, first_vertex, node, radius, shift):
    """An even fork's vertices, after the slides (the geometry nodes do the same): ``shift``
    > 0 (an even fork's vertex) moves it that far out across its incoming span toward its
    outgoing one (all of it from a bend of ``SHIFT_FULL_SINE``, less below); < 0 (an even
    lateral's collar end) along with the vertex before it, by the share of the way to the
    next one it has left (all from the unslid points). Also sets those ends' widths. In
    numpy: there are few, and a kernel would add compile time to every first tree."""
    shift[:] = 0.0
    fork = np.flatnonzero(even)
    if not len(fork):
        return
    # an even lateral's collar end: between its fork copy's width and the limb's, by how far
    # on it lies, then shifted along with the fork copy, the less the farther on it lies (so
    # the collar runs straight into the limb)
    end = fork[slide[np.minimum(fork + 1, len(slide) - 1)] < 0.0] + 1
    here = np.linalg.norm(placed[end] - placed[end - 1], axis=1)
    whole = np.linalg.norm(placed[end + 1] - placed[end - 1], axis=1)
    along = np.divide(here, whole, out=np.ones_like(here), where=whole > 0.0)
    radius[end] = radius[end - 1] + along * (radius[end + 1] - radius[end - 1])
    shift[fork] = np.maximum(radius[first_vertex[node[fork]] - 1] - radius[fork], 0.0)  # flush below the fork
    into = placed[fork] - placed[fork - 1]
    out = placed[fork + 1] - placed[fork]
    into_length = np.linalg.norm(into, axis=1)
    into = into / np.maximum(into_length, 1e-300)[:, None]
    across = out - np.einsum("ij,ij->i", out, into)[:, None] * into
    across_length = np.linalg.norm(across, axis=1)
    out_length = np.linalg.norm(out, axis=1)
    ok = (into_length > 0.0) & (out_length > 0.0) & (across_length > 0.0)
    bend = np.where(ok, across_length / np.maximum(out_length, 1e-300), 0.0)
    moves = np.zeros((len(placed), 3))
    moves[fork] = across * (np.where(ok, shift[fork] * np.minimum(1.0, bend / SHIFT_FULL_SINE), 0.0)
                            / np.maximum(across_length, 1e-300))[:, None]
    shift[end] = -shift[end - 1]
    moves[end] = moves[end - 1] * (1.0 - along)[:, None]
    placed += moves


@numba.njit(cache=True, nogil=True)
def _along_kernel(points, node, offsets, first_vertex, tube_radius, root_radius, length, bark_v, base):
    chains = offsets.shape[0] - 1
    two_pi = 2.0 * np.pi
    for c in range(chains):
        a, b = offsets[c], offsets[c + 1]
        if c == 0:
            length[a] = 0.0
            bark_v[a] = 0.0
        else:  # the first copy: where its node is on the parent (a lead: a little along it)
            fork = first_vertex[node[a]]
            d = np.sqrt((points[a, 0] - points[fork, 0]) ** 2 + (points[a, 1] - points[fork, 1]) ** 2
                        + (points[a, 2] - points[fork, 2]) ** 2)
            length[a] = length[fork] + d
            bark_v[a] = bark_v[fork] + d / (two_pi * max(tube_radius[fork], 1e-6))
        base[a] = 0.0 if c == 0 else ALWAYS
        for v in range(a + 1, b):
            d = np.sqrt((points[v, 0] - points[v - 1, 0]) ** 2 + (points[v, 1] - points[v - 1, 1]) ** 2
                        + (points[v, 2] - points[v - 1, 2]) ** 2)
            length[v] = length[v - 1] + d
            mean_r = 0.5 * (tube_radius[v] + tube_radius[v - 1])
            circumference = two_pi * max(mean_r, 1e-6)
            bark_v[v] = bark_v[v - 1] + d / circumference
            base[v] = (length[v] / root_radius) if c == 0 else ALWAYS


@numba.njit(cache=True, nogil=True)
def _significance_kernel(points, radius, offsets, keep, stack, caps):
    """Douglas-Peucker per chain: a vertex's value is the deviation (in local radii, plus
    the radius' own deviation) at which the recursion picked it; ends are ALWAYS."""
    chains = offsets.shape[0] - 1
    for c in range(chains):
        a, b = offsets[c], offsets[c + 1] - 1
        keep[a] = ALWAYS
        keep[b] = ALWAYS
        top = 0
        stack[top, 0], stack[top, 1], caps[top] = a, b, ALWAYS
        top += 1
        while top > 0:
            top -= 1
            i, j, cap = stack[top, 0], stack[top, 1], caps[top]
            if j - i < 2:
                continue
            ax, ay, az = points[i, 0], points[i, 1], points[i, 2]
            dx, dy, dz = points[j, 0] - ax, points[j, 1] - ay, points[j, 2] - az
            dd = dx * dx + dy * dy + dz * dz
            best, best_k = -1.0, i + 1
            for k in range(i + 1, j):
                px, py, pz = points[k, 0] - ax, points[k, 1] - ay, points[k, 2] - az
                t = (px * dx + py * dy + pz * dz) / dd if dd > 0.0 else 0.0
                t = min(max(t, 0.0), 1.0)
                ex, ey, ez = px - t * dx, py - t * dy, pz - t * dz
                r = max(radius[k], 1e-9)
                r_line = radius[i] + t * (radius[j] - radius[i])
                dev = np.sqrt(ex * ex + ey * ey + ez * ez) / r + 2.0 * abs(radius[k] - r_line) / r
                if dev > best:
                    best, best_k = dev, k
            value = min(best, cap)  # never above the vertex that split the span: levels nest
            keep[best_k] = value
            stack[top, 0], stack[top, 1], caps[top] = i, best_k, value
            top += 1
            stack[top, 0], stack[top, 1], caps[top] = best_k, j, value
            top += 1


@numba.njit(cache=True, nogil=True)
def _tips_carried(parents, out):
    n = parents.shape[0]
    for i in range(n):  # (a loop, not out[:] = 0.0: that compiles again in every process)
        out[i] = 0.0
    for i in range(n - 1, 0, -1):  # children come after their parents
        if out[i] == 0.0:
            out[i] = 1.0  # nothing below: a tip
        out[parents[i]] += out[i]
    if out[0] == 0.0:
        out[0] = 1.0


def twig_measure(parents) -> np.ndarray:
    """sqrt(tips carried) per node (1 at a tip)."""
    out = np.empty(len(parents))
    _tips_carried(np.ascontiguousarray(parents, dtype=np.int32), out)
    return np.sqrt(out)


def significance(points, tube_radius, layout: ChainLayout) -> np.ndarray:
    """Per-vertex Douglas-Peucker significance (see the module docstring); a lateral's
    copies of nodes on its parent are always kept (it bends out of its parent there)."""
    keep = np.empty(layout.vertex_count)
    stack = np.empty((layout.vertex_count + 2, 2), np.int64)
    caps = np.empty(layout.vertex_count + 2)
    _significance_kernel(np.ascontiguousarray(points, dtype=np.float64),
                         np.ascontiguousarray(tube_radius, dtype=np.float64), layout.offsets, keep, stack, caps)
    _keep_copies(layout.node, layout.offsets, layout.own_start, keep)
    return keep


def _keep_copies(node, offsets, own_start, keep):
    """Copies are always kept, and so is the parent's own vertex of a collared lateral's
    fork: the parent's curve then runs through the fork instead of bowing past it (a
    Bezier span's automatic handles bend it off the straight line the simplification saw).
    (numpy: once per tree, and its kernel cost every first tree 0.15 CPU s of compile.)"""
    chain_of = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    vertex = np.arange(len(chain_of))
    copy = vertex < own_start[chain_of]
    own = np.empty(node.shape[0], np.int64)  # each node's own vertex (every node has one)
    own[node[~copy]] = vertex[~copy]
    keep[copy] = ALWAYS
    collared = own_start - offsets[:-1] >= 2
    keep[own[node[own_start[collared] - 1]]] = ALWAYS


def chain_attributes(skeleton, layout: ChainLayout) -> dict:
    """Every per-vertex array the tree object stores, for ``skeleton``'s current pose."""
    radii = np.ascontiguousarray(skeleton.radii, dtype=np.float64)
    points = skeleton.positions[layout.node]
    radius = np.empty(layout.vertex_count)
    even = even_forks(layout, radii)
    first_vertex = _radius_kernel(layout.node, layout.offsets, layout.own_start, radii, radius, even)
    slide, shift = np.empty(layout.vertex_count), np.empty(layout.vertex_count)
    placed = np.empty((layout.vertex_count, 3))
    _slide_kernel(points, layout.node, layout.offsets, layout.own_start, first_vertex, radius, even, slide, placed)
    _shift_even(placed, even, slide, first_vertex, layout.node, radius, shift)
    weld = np.empty(layout.vertex_count)
    _weld_collars(points, placed, layout, first_vertex, radius, even, weld)
    length, bark_v, base = (np.empty(layout.vertex_count) for _ in range(3))
    _along_kernel(placed, layout.node, layout.offsets, first_vertex, radius, max(float(radii[0]), 1e-9),
                  length, bark_v, base)
    twig = twig_measure(skeleton.parents)[layout.node]
    twig[slide > 0.0] = ALWAYS  # a lead doubles its parent's span: no leaves on it
    return {
        "points": points,
        "radius": radius,
        "length": length,
        "bark_v": bark_v,
        "base": base,
        "keep": significance(placed, radius, layout),
        "twig": twig,
        "slide": slide,
        "shift": shift,
        "weld": weld,
        "tube": tube_classes(layout, radii),
        "placed": placed,
    }


def tube_classes(layout: ChainLayout, radii) -> np.ndarray:
    """Per vertex, its chain's tube: ``LIMB``; ``TWIG``, a side limb starting less than
    ``COLLAR_TWIGS`` times as thick as the thinnest twig (too thin for a collar); ``BOUGH``,
    the trunk or a limb (not a twig) starting at least ``BOUGH_SHARE`` as thick as the trunk. The geometry
    nodes give a twig fewer sides and more rings (its bends read as curves for the same
    triangles) and a bough more sides (a round trunk, fine seams where boughs meet it)."""
    radii = np.asarray(radii)
    start = radii[layout.node[layout.own_start]]
    tube = np.full(layout.chain_count, LIMB, np.int32)
    tube[start < COLLAR_TWIGS * float(radii.min())] = TWIG
    tube[(start >= BOUGH_SHARE * float(radii[0])) & (tube != TWIG)] = BOUGH  # a twig has no collar, no seam
    tube[0] = BOUGH  # the trunk
    return np.repeat(tube, np.diff(layout.offsets))


def node_positions(vertex_points, vertex_node, count) -> np.ndarray:
    """(count, 3) node positions from per-vertex points (a fork's copies agree with it)."""
    out = np.zeros((count, 3))
    out[vertex_node] = vertex_points
    return out
