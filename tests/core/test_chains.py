"""Chain layout: one polyline per limb, smooth tapering radii, level-of-detail significance."""
import numpy as np
import pytest

from tree_growth.core import Skeleton, assign_radii
from tree_growth.core import chains
from tree_growth.core.chains import ALWAYS, TIP_FRACTION, chain_attributes, chain_layout, node_positions, significance
from tree_growth.core.look import Look, make_look, with_auto_leaves
from tree_growth.core.errors import TreeGrowthError

from support import forked_tree


def random_tree(n, seed=0):
    rng = np.random.default_rng(seed)
    parents = np.concatenate([[-1], (rng.random(n - 1) * np.arange(1, n)).astype(np.int32)])
    steps = rng.normal(size=(n, 3)) * 0.1 + [0, 0, 0.2]
    pos = np.zeros((n, 3))
    for i in range(1, n):
        pos[i] = pos[parents[i]] + steps[i]
    return assign_radii(Skeleton(pos, parents), tip_radius=0.01)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("collars", [True, False])
def test_every_node_once_one_chain_per_tip_and_lateral_starts_copy_the_fork(seed, collars):
    skel = random_tree(300, seed)
    layout = chain_layout(skel.parents, skel.radii, collars=collars)
    tips = skel.tips()
    assert layout.chain_count == len(tips)
    starts = layout.own_start
    copies = np.concatenate([np.arange(layout.offsets[c], starts[c]) for c in range(layout.chain_count)])
    own = np.delete(layout.node, copies)
    assert sorted(own) == list(range(len(skel)))
    assert set(starts - layout.offsets[:-1]) <= ({0, 1, 2, 3} if collars else {0, 1})
    for c in range(layout.chain_count):
        chain = layout.node[layout.offsets[c]:layout.offsets[c + 1]]
        lead = starts[c] - layout.offsets[c]
        assert chain[-1] in tips
        body = chain[lead:]
        assert np.all(skel.parents[body[1:]] == body[:-1])  # follows parent -> child
        if c > 0:
            fork = skel.parents[body[0]]
            # starts at its fork (a collar: the fork twice, its collar's end; a lead: the node before)
            assert list(chain[:lead]) == {1: [fork], 2: [fork, fork], 3: [skel.parents[fork], fork, fork]}[lead]
            siblings = np.flatnonzero(skel.parents == fork)
            assert skel.radii[body[0]] <= skel.radii[siblings].max()  # not the thickest child
        else:
            assert lead == 0
    # the thickest child continues: the root chain ends at the tip reached by thickest steps
    assert layout.node[0] == 0
    # a layout read back from a tree mesh finds the same starts from the stored slides
    slides = chain_attributes(skel, layout)["slide"]
    assert np.array_equal(chains.own_starts_from_slides(layout.offsets, slides), starts)
    # edges join consecutive vertices of a chain and nothing else
    assert len(layout.edges) == layout.vertex_count - layout.chain_count
    assert np.all(layout.edges[:, 1] == layout.edges[:, 0] + 1)
    # a node's own vertex comes before its copies (node_positions and read-back rely on it)
    first_seen = np.full(len(skel), -1)
    for v, k in enumerate(layout.node):
        if first_seen[k] < 0:
            first_seen[k] = v
    assert np.array_equal(np.sort(first_seen), np.sort(np.delete(np.arange(layout.vertex_count), copies)))


def test_radii_taper_smoothly_end_in_a_point_and_start_inside_the_parent():
    skel = random_tree(400, 3)
    layout = chain_layout(skel.parents, skel.radii)
    a = chain_attributes(skel, layout)
    r = a["radius"]
    for c in range(layout.chain_count):
        lo, hi = layout.offsets[c], layout.offsets[c + 1]
        chain = r[lo:hi]
        if a["weld"][lo] > 0:  # a welded collar's lead: a point down the parent, widening into the collar
            assert chain[0] == pytest.approx(chains.WELD_TIP * chain[1])
            chain = chain[1:]
        assert np.all(np.diff(chain[:-1]) <= 1e-12)  # never widens toward the tip
        assert chain[-1] == pytest.approx(skel.radii[layout.node[hi - 1]] * TIP_FRACTION, rel=0.5)
        if c > 0:  # the start lies inside the parent's tube where it starts
            for v in range(lo, layout.own_start[c]):
                parent_vertex = np.flatnonzero(layout.node == layout.node[v])[0]
                if a["shift"][v] > 0:  # an even fork's child: shifted out until flush with the parent
                    assert r[v] < r[parent_vertex - 1]
                    assert r[v] + a["shift"][v] == pytest.approx(r[parent_vertex - 1])
                elif a["weld"][v] > 0:  # a collar welded to the parent's side: at most a little proud
                    assert r[v] < r[parent_vertex]
                    assert r[v] + a["weld"][v] <= r[parent_vertex] + chains.WELD_PROUD * r[lo + 1] + 1e-12
                else:
                    assert r[v] < r[parent_vertex]
    assert np.all(r > 0)


def test_length_v_and_base_accumulate_from_the_root():
    skel = random_tree(100, 1)
    layout = chain_layout(skel.parents, skel.radii)
    a = chain_attributes(skel, layout)
    assert a["length"][0] == 0 and a["bark_v"][0] == 0
    trunk = slice(layout.offsets[0], layout.offsets[1])
    seg = np.linalg.norm(np.diff(a["points"][trunk], axis=0), axis=1)
    assert np.allclose(a["length"][trunk][1:], np.cumsum(seg))
    assert np.allclose(a["base"][trunk], a["length"][trunk] / skel.radii[0])
    assert np.all(a["base"][layout.offsets[1]:] >= ALWAYS)
    assert np.all(np.diff(a["bark_v"][trunk]) > 0)
    assert np.all(a["twig"] >= 1.0) and np.all(a["twig"][np.isin(layout.node, skel.tips())] == 1.0)
    assert a["twig"][0] == pytest.approx(np.sqrt(len(skel.tips())))


def test_significance_keeps_ends_and_drops_straight_middles():
    n = 20
    pos = np.zeros((n, 3))
    pos[:, 2] = np.linspace(0, 2, n)
    pos[10, 0] = 0.3  # one bend in an otherwise straight limb
    skel = Skeleton(pos, np.arange(-1, n - 1), radii=np.full(n, 0.05))
    layout = chain_layout(skel.parents, skel.radii)
    keep = significance(skel.positions[layout.node], np.full(n, 0.05), layout)
    assert keep[0] == keep[-1] == ALWAYS
    assert keep[10] > 1.0  # the bend is six radii off the line
    straight = np.delete(np.arange(1, n - 1), [8, 9, 10])
    assert np.all(keep[straight] < 0.05)


def test_node_positions_round_trip():
    skel = random_tree(50, 2)
    layout = chain_layout(skel.parents, skel.radii)
    back = node_positions(skel.positions[layout.node], layout.node, len(skel))
    assert np.array_equal(back, skel.positions)


def test_look_is_frozen_and_validated():
    look = make_look(sides=6, leaf_orientation="up")
    assert look.sides == 6 and look.leaves and look.detail == "high"
    with pytest.raises(Exception):
        look.sides = 7  # frozen
    for bad in ({"sides": 2}, {"detail": "ultra"}, {"leaf_orientation": "down"}, {"shape": 1},
                {"leaf_size": float("inf")}):
        with pytest.raises(TreeGrowthError):
            make_look(**bad)
    assert Look().leaf_density == 0 and Look().leaf_size == 0  # automatic: worked out for the crown


def test_automatic_leaves_keep_their_share_of_the_crown_at_any_scale():
    for extent in (0.2, 3.0, 50.0):
        auto = with_auto_leaves({"leaf_size": 0.0, "leaf_density": 0.0}, extent)
        assert auto["leaf_size"] / extent == pytest.approx(0.04)          # 12 cm on a 3 m crown
        assert auto["leaf_density"] * extent == pytest.approx(120.0)      # as many leaves to a twig
    assert with_auto_leaves({}, 3.0) == {"leaf_size": pytest.approx(0.12), "leaf_density": pytest.approx(40.0)}
    assert with_auto_leaves({"leaf_size": 0.3, "leaf_density": 5.0}, 50.0) == {"leaf_size": 0.3, "leaf_density": 5.0}


def _chain_at(layout, node):
    """The lateral chain whose first own node's parent is ``node`` (the thickest such)."""
    found = [c for c in range(1, layout.chain_count)
             if layout.node[layout.own_start[c] - 1] == node]
    return found


def test_a_thick_side_limb_gets_a_collar_and_a_lead_a_thin_twig_does_not():
    skel, side, twig, top = forked_tree()
    layout = chain_layout(skel.parents, skel.radii)
    a = chain_attributes(skel, layout)
    (c_side,) = _chain_at(layout, side)
    (c_twig,) = _chain_at(layout, twig)
    (c_top,) = _chain_at(layout, top)
    assert layout.own_start[c_side] - layout.offsets[c_side] == 3  # lead, fork, collar end
    assert layout.own_start[c_top] - layout.offsets[c_top] == 3  # the even fork's lateral too
    assert layout.own_start[c_twig] - layout.offsets[c_twig] == 1  # a twig: only the fork copy
    assert np.all(a["slide"][layout.offsets[c_twig]:layout.offsets[c_twig + 1]] == 0)
    # without collars every lateral starts at one copy of its fork (the old layout)
    plain = chain_layout(skel.parents, skel.radii, collars=False)
    assert np.all(plain.own_start[1:] - plain.offsets[1:-1] == 1)


def test_the_collar_starts_inside_the_parent_and_is_wider_where_the_limb_leaves_it():
    skel, side, _twig, top = forked_tree()
    layout = chain_layout(skel.parents, skel.radii)
    a = chain_attributes(skel, layout)
    trunk_vertex = {int(k): v for v, k in enumerate(layout.node[:layout.offsets[1]])}
    for fork in (side,):
        (c,) = _chain_at(layout, fork)
        lead, at_fork, end = layout.offsets[c] + np.arange(3)
        first = end + 1  # the limb's first own node
        parent_r = a["radius"][trunk_vertex[fork]]
        own_r = skel.radii[layout.node[first]]
        width = a["radius"]
        placed = a["placed"]
        # the weld: the lead and the fork copy lie against the trunk's side toward the limb, the
        # fork copy a little proud of the trunk's surface, the lead LEAD_DEPTH parent radii below the
        # fork, WELD_TIP as wide and just under the trunk's surface (the collar runs down the trunk
        # to a point)
        limb = skel.positions[layout.node[end + 1]] - skel.positions[fork]
        across = limb - np.array([0.0, 0.0, limb[2]])  # the trunk is vertical
        across /= np.linalg.norm(across)
        weld = a["weld"][at_fork]
        assert weld > 0 and a["weld"][end] == 0
        assert np.allclose(placed[at_fork] - skel.positions[fork], weld * across)
        assert width[at_fork] + weld == pytest.approx(parent_r + chains.WELD_PROUD * width[at_fork])
        assert width[lead] == pytest.approx(chains.WELD_TIP * width[at_fork])
        lead_weld = a["weld"][lead]
        sink = chains.lead_sink(width[at_fork], parent_r)
        assert lead_weld == pytest.approx(parent_r - width[lead] - sink) and lead_weld > weld
        below = skel.positions[fork] + lead_weld * across - placed[lead]
        assert np.allclose(below[:2], 0.0, atol=1e-9) and below[2] == pytest.approx(chains.LEAD_DEPTH * parent_r)
        # its tip is sunk in the trunk deeper than the trunk's facets reach in (no cap shows), but
        # no deeper: the collar comes out of the bark at least 40 % of the way down to it
        sides = 10
        assert width[lead] + lead_weld < parent_r * np.cos(np.pi / sides)
        outer_lead, outer_fork = width[lead] + lead_weld, width[at_fork] + weld
        assert (outer_fork - parent_r) / (outer_fork - outer_lead) >= 0.4
        # fork and the collar's end: swollen (a collar), but no wider than the parent's tube at the
        # fork (and no wider than the parent just past the fork: an even fork's two children alike)
        going_on = a["radius"][trunk_vertex[fork] + 1]
        for v in (at_fork, end):
            assert width[v] == pytest.approx(min(chains.COLLAR_SWELL * own_r, chains.START_FRACTION * parent_r,
                                                 going_on), rel=0.05)
            assert width[v] <= min(chains.START_FRACTION * parent_r, going_on) + 1e-12
        assert width[at_fork] >= 1.3 * own_r
        assert width[first] < 0.9 * width[end]  # it eases back to its own radius along its first span
        # the collar's end: out along the limb, just past the parent's surface
        out = placed[end] - skel.positions[fork]
        limb = skel.positions[layout.node[first]] - skel.positions[fork]
        assert np.linalg.norm(np.cross(out, limb)) < 1e-9 and out @ limb > 0
        assert np.linalg.norm(out) == pytest.approx(parent_r + chains.COLLAR_LENGTH * a["radius"][first])
        # the bark's v and length run on through the slid points (no stretched bark in the collar)
        assert a["length"][end] == pytest.approx(a["length"][at_fork] + np.linalg.norm(placed[end] - placed[at_fork]))
        assert a["bark_v"][end] > a["bark_v"][at_fork]
        # a lead doubles its parent's span: no leaves on it
        assert a["twig"][lead] >= ALWAYS


def test_a_collared_fork_keeps_its_parent_vertex_and_its_copies_at_every_level_of_detail():
    skel, side, twig, top = forked_tree()
    layout = chain_layout(skel.parents, skel.radii)
    a = chain_attributes(skel, layout)
    trunk = layout.node[:layout.offsets[1]]
    keep = a["keep"]
    # the trunk is straight between its ends, so only the collared forks' vertices stay for good
    kept = set(trunk[keep[:layout.offsets[1]] >= ALWAYS].tolist())
    assert side in kept and twig not in kept
    for c in range(1, layout.chain_count):
        assert np.all(keep[layout.offsets[c]:layout.own_start[c]] >= ALWAYS)


def test_an_even_forks_children_leave_side_by_side_flush_with_the_parent_and_no_waist():
    """The known fork's top (tests/support.py): two even children. Each one's first vertex (the
    trunk's own fork vertex for the continuation, the fork copy for the lateral) is shifted out
    toward its child until its side is flush with the trunk's just below, as wide as the parent
    lets it be, so the trunk's bark runs on into both with no waist; the lateral's collar end
    runs straight on into the limb; a side limb of the same tree is not shifted."""
    skel, side, _twig, top = forked_tree()
    layout = chain_layout(skel.parents, skel.radii)
    a = chain_attributes(skel, layout)
    width, placed, shift = a["radius"], a["placed"], a["shift"]
    trunk_vertex = {int(k): v for v, k in enumerate(layout.node[:layout.offsets[1]])}
    f = trunk_vertex[top]
    below = width[f - 1]  # the trunk just below the fork
    (c,) = _chain_at(layout, top)
    lead, at_fork, end = layout.offsets[c] + np.arange(3)
    first = end + 1
    continuation = layout.node[f + 1]
    fork_point = skel.positions[top]
    for v, child in ((f, continuation), (at_fork, layout.node[first])):
        assert shift[v] > 0
        assert width[v] + shift[v] == pytest.approx(below)  # flush with the trunk's side
        assert width[v] >= chains.EVEN_FILL * skel.radii[top] - 1e-12  # together they fill its section
        out = placed[v] - fork_point
        toward = skel.positions[child] - fork_point
        toward[2] = 0.0  # across the trunk (vertical here) toward its child
        assert out[2] == pytest.approx(0.0, abs=1e-12)
        assert np.allclose(out, shift[v] * toward / np.linalg.norm(toward))
    assert width[f] == pytest.approx(width[at_fork])  # the two leave alike
    # each eases to its own radius along its first span: no knob
    assert width[f + 1] < width[f] and width[first] < width[end] < width[at_fork]
    # the collar's end: shifted with its fork copy by the share of the way it has left, so the
    # fork copy, the end and the limb's first node lie on one line
    line = placed[first] - placed[at_fork]
    assert np.linalg.norm(np.cross(placed[end] - placed[at_fork], line)) < 1e-9 * np.linalg.norm(line) + 1e-12
    assert shift[end] == pytest.approx(-shift[at_fork])
    # the lead: at the trunk's node before the fork, as wide as the trunk lets it be there (it
    # takes the trunk's side over on the way up to the fork: no waist), yet inside it
    assert np.allclose(placed[lead], skel.positions[skel.parents[top]])
    assert width[lead] == pytest.approx(chains.START_FRACTION * below)
    # the side limb's fork is not even: nothing there shifts
    (c_side,) = _chain_at(layout, side)
    assert np.all(shift[layout.offsets[c_side]:layout.own_start[c_side]] == 0)
    # and an even fork's children are not welded to the side: they share the parent's section
    assert np.all(a["weld"][layout.offsets[c]:layout.own_start[c]] == 0)
    assert shift[trunk_vertex[side]] == 0


def test_tube_classes_twigs_too_thin_for_a_collar_boughs_the_trunk_and_its_thickest_limbs():
    skel, side, twig, top = forked_tree()
    layout = chain_layout(skel.parents, skel.radii)
    tube = chain_attributes(skel, layout)["tube"]
    (c_twig,) = _chain_at(layout, twig)
    assert np.all(tube[layout.offsets[c_twig]:layout.offsets[c_twig + 1]] == chains.TWIG)
    assert np.all(tube[:layout.offsets[1]] == chains.BOUGH)  # the trunk
    # per chain: all of a chain alike, exactly the chains that start thin / thick
    for seed in range(3):
        skel = random_tree(2000, seed)  # (a trunk over 20 twigs thick: some collared limbs under a tenth of it)
        layout = chain_layout(skel.parents, skel.radii)
        tube = chain_attributes(skel, layout)["tube"]
        start = skel.radii[layout.node[layout.own_start]]
        kinds = set()
        for c in range(layout.chain_count):
            chain = tube[layout.offsets[c]:layout.offsets[c + 1]]
            assert np.all(chain == chain[0])
            want = (chains.BOUGH if c == 0 else
                    chains.TWIG if start[c] < chains.COLLAR_TWIGS * skel.radii.min() else
                    chains.BOUGH if start[c] >= chains.BOUGH_SHARE * skel.radii[0] else chains.LIMB)
            assert chain[0] == want
            kinds.add(int(want))
        assert kinds == {chains.LIMB, chains.TWIG, chains.BOUGH}


def _bent_fork(straight_radius, straight_turn_deg=0.0):
    """A trunk 0 -> 1 -> 2 forking at 2 into a thick child turning 80 degrees (3) and a thinner
    one turning ``straight_turn_deg`` (4), each with one more node."""
    a, b = np.radians(80.0), np.radians(straight_turn_deg)
    pos = np.array([[0, 0, 0], [0, 0, 1], [0, 0, 2], [np.sin(a), 0, 2 + np.cos(a)], [-np.sin(b), 0, 2 + np.cos(b)],
                    [2 * np.sin(a), 0, 2 + 2 * np.cos(a)], [-2 * np.sin(b), 0, 2 + 2 * np.cos(b)]], float)
    radii = np.array([0.2, 0.18, 0.16, 0.1, 0.1 * straight_radius, 0.09, 0.09 * straight_radius])
    return Skeleton(pos, np.array([-1, 0, 1, 2, 2, 3, 4], np.int32), radii)


def test_a_chain_goes_on_in_the_straightest_child_nearly_as_thick_as_the_thickest():
    skel = _bent_fork(0.8)
    by_radius = chain_layout(skel.parents, skel.radii)
    by_leader = chain_layout(skel.parents, skel.radii, positions=skel.positions)
    trunk = lambda layout: list(layout.node[layout.offsets[0]:layout.offsets[1]])  # noqa: E731
    assert trunk(by_radius) == [0, 1, 2, 3, 5]  # the thickest child, turning 80 degrees
    assert trunk(by_leader) == [0, 1, 2, 4, 6]  # the straight one, 0.8 as thick
    assert by_leader.chain_count == by_radius.chain_count == 2
    # too thin a straight child, or one that turns about as much: the thickest goes on
    for thin in (_bent_fork(0.6), _bent_fork(0.8, straight_turn_deg=70.0)):
        layout = chain_layout(thin.parents, thin.radii, positions=thin.positions)
        assert trunk(layout) == [0, 1, 2, 3, 5]
    # the tree object's bark and the budget's count use the same leaders
    from tree_growth.core import budget
    assert budget.tree_counts(skel).spans == len(by_leader.edges)


def _steep_limb_tree():
    """A trunk on short spans (1.2 of its radius: space colonization's), a side limb leaving it
    35 degrees off the vertical, and the trunk going on: (skeleton, the limb's fork node)."""
    pos, par = [(0.0, 0.0, 0.0)], [-1]
    for k in range(12):
        pos.append((0.0, 0.0, 0.06 * (k + 1)))
        par.append(k)

    def limb(start, direction, depth, step):
        d = np.asarray(direction, float) / np.linalg.norm(direction)
        at = start
        for _ in range(3):
            pos.append(tuple(np.asarray(pos[at]) + d * step))
            par.append(at)
            at = len(pos) - 1
        if depth:
            for turn in (0.6, -0.6):
                limb(at, d + turn * np.array([0.0, 1.0, 0.0]), depth - 1, step)

    a = np.radians(35)
    limb(6, (np.sin(a), 0.0, np.cos(a)), 2, 0.05)  # 4 tips against the trunk's 16 above: a side limb
    limb(12, (0.0, 0.0, 1.0), 4, 0.06)
    return assign_radii(Skeleton(np.array(pos), par), 0.012), 6


def test_a_steep_limbs_weld_leaves_no_island_of_bark_below_it():
    """The welded collar stands no farther out than the limb's first own node, and its end no
    nearer the trunk's axis than the fork copy: the tube runs out of the trunk without diving back
    in (a steep limb on short spans showed its weld as an island of bark below the limb)."""
    skel, fork = _steep_limb_tree()
    layout = chain_layout(skel.parents, skel.radii, positions=skel.positions)
    a = chain_attributes(skel, layout)
    (c,) = _chain_at(layout, fork)
    lead, at_fork, end = layout.offsets[c] + np.arange(3)
    assert layout.own_start[c] == end + 1 and a["weld"][at_fork] > 0
    across = skel.positions[layout.node[end + 1]] - skel.positions[fork]
    across[2] = 0.0  # the trunk is vertical: across it toward the limb
    across /= np.linalg.norm(across)
    out = (a["placed"][[lead, at_fork, end, end + 1]] - skel.positions[fork]) @ across
    assert out[0] == pytest.approx(out[1])  # the lead in line with the fork copy
    assert out[1] <= out[3] + 1e-12  # no farther out than the limb's first own node
    assert out[2] >= out[1] - 1e-12  # the collar's end no nearer the axis
    assert a["weld"][end] > 0  # its end, just past the trunk along the limb, lay back inside


def test_a_side_limbs_weld_runs_lead_depth_radii_down_a_parent_on_short_spans():
    """Space colonization's spans are shorter than its trunk's radius: the lead (a copy of the node
    just before the fork) could slide back only one span, and the collar ended in a flat-bottomed
    stub. With positions, the lead copies a node far enough back along the parent's own chain for
    the weld to run LEAD_DEPTH parent radii down it; without, the node before the fork as before."""
    skel, fork = _steep_limb_tree()
    span = np.linalg.norm(skel.positions[fork] - skel.positions[skel.parents[fork]])
    for positions, want_back in ((None, 1), (skel.positions, 3)):
        layout = chain_layout(skel.parents, skel.radii, positions=positions)
        a = chain_attributes(skel, layout)
        (c,) = _chain_at(layout, fork)
        lead, at_fork = layout.offsets[c], layout.offsets[c] + 1
        back, steps = fork, 0
        while back != layout.node[lead]:
            back, steps = skel.parents[back], steps + 1
        assert steps == want_back
        trunk_vertex = int(np.flatnonzero(layout.node[:layout.offsets[1]] == fork)[0])
        depth = chains.LEAD_DEPTH * a["radius"][trunk_vertex]
        down = skel.positions[fork, 2] - a["placed"][lead, 2]  # the trunk is vertical
        assert span < 0.5 * depth
        if positions is None:
            assert down == pytest.approx(span)  # the stub: one span
        else:
            assert down == pytest.approx(depth)
            assert a["slide"][lead] == pytest.approx(depth)
            assert a["weld"][at_fork] > 0 and a["weld"][lead] == pytest.approx(a["weld"][at_fork])


def test_a_lead_stays_on_its_parents_chain_and_off_a_bend():
    """The lead goes back only along the parent's own chain (not past a fork where the parent
    itself starts) and not past a bend of more than LEAD_BEND (its chord would leave the parent)."""
    skel, fork = _steep_limb_tree()
    pos = skel.positions.copy()
    # bend the trunk at node 5 by 60 degrees: the chord from node 4 to the fork turns 30 degrees
    a = np.radians(60)
    turn = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    below = np.arange(0, 5)
    pos[below] = (pos[below] - pos[5]) @ turn.T + pos[5]
    bent = Skeleton(pos, skel.parents, skel.radii, skel.depth)
    layout = chain_layout(bent.parents, bent.radii, positions=bent.positions)
    (c,) = _chain_at(layout, fork)
    assert layout.node[layout.offsets[c]] == 5
    # every lead of a random tree is the node before its fork or an ancestor on the fork's chain
    tree = random_tree(400, 3)
    tree = assign_radii(Skeleton(tree.positions, tree.parents), tip_radius=0.03)  # thick: spans short
    layout = chain_layout(tree.parents, tree.radii, positions=tree.positions)
    leaders = chains._dominant_children(tree.parents, tree.radii, tree.positions)
    farther = 0
    for c in np.flatnonzero(layout.own_start[1:] - layout.offsets[1:-1] == 3) + 1:
        k, lead = layout.node[layout.own_start[c] - 1], layout.node[layout.offsets[c]]
        if lead == tree.parents[k]:
            continue
        farther += 1
        while k != lead:
            assert leaders[tree.parents[k]] == k
            k = tree.parents[k]
    assert farther > 0


def test_a_limb_a_tenth_of_the_trunk_gets_a_boughs_sides():
    """Where a collared limb meets its parent the two tubes' facets cross along the seam; at 10
    sides (a facet's sagitta 4.9 % of the radius) limbs a tenth to a quarter of the trunk (the
    fractal's whorls) cut saw-teeth into their parent's bark. Such a limb is a bough (1.6 times the
    sides, sagitta 1.9 %); a thinner collared one stays a limb."""
    skel = random_tree(2000, 1)
    layout = chain_layout(skel.parents, skel.radii, positions=skel.positions)
    tube = chain_attributes(skel, layout)["tube"][layout.offsets[:-1]]
    share = skel.radii[layout.node[layout.own_start]] / skel.radii[0]
    collared = np.zeros(layout.chain_count, bool)
    collared[1:] = layout.own_start[1:] - layout.offsets[1:-1] >= 2
    middle = collared & (share >= 0.1) & (share < 0.25)
    assert middle.sum() >= 3 and np.all(tube[middle] == chains.BOUGH)
    thin = collared & (share < 0.1)
    assert thin.sum() >= 3 and np.all(tube[thin] == chains.LIMB)
