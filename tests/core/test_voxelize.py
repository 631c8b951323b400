"""voxelize(): exact on closed meshes, solid and streak-free on open ones, clear on bad input.

The independent check is the generalized winding number (sum of the solid angles of the
triangles seen from a point, Van Oosterom & Strackee) evaluated in numpy at cell centres.
"""
import numpy as np
import pytest

from support import load_obj, shared_mesh, shared_mesh_params
from tree_growth.core import VoxelGrid, voxelize
import importlib

vx = importlib.import_module("tree_growth.core.voxelize")  # the module, not the function


# -- meshes built in numpy (outward-facing, counter-clockwise seen from outside) -------------
def box_mesh(lo=(-1, -1, -1), hi=(1, 1, 1)):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    verts = lo + corners * (hi - lo)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = [(a, b, c) for a, b, c, d in quads] + [(a, c, d) for a, b, c, d in quads]
    return verts, np.array(tris)


def uv_sphere(n_lon=32, n_lat=16, radius=1.0, center=(0.0, 0.0, 0.0)):
    """Closed UV sphere; ring j (1..n_lat-1) sits at polar angle pi*j/n_lat."""
    theta = np.pi * np.arange(1, n_lat) / n_lat
    phi = 2 * np.pi * np.arange(n_lon) / n_lon
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    ring = np.column_stack([np.sin(th).ravel() * np.cos(ph).ravel(), np.sin(th).ravel() * np.sin(ph).ravel(), np.cos(th).ravel()])
    verts = np.vstack([[0, 0, 1], ring, [0, 0, -1]]) * radius + np.asarray(center, float)
    top, bottom = 0, len(verts) - 1
    idx = lambda j, i: 1 + j * n_lon + (i % n_lon)  # noqa: E731
    tris = []
    for i in range(n_lon):
        tris.append((top, idx(0, i), idx(0, i + 1)))
        tris.append((bottom, idx(n_lat - 2, i + 1), idx(n_lat - 2, i)))
        for j in range(n_lat - 2):
            a, b, c, d = idx(j, i), idx(j + 1, i), idx(j + 1, i + 1), idx(j, i + 1)
            tris += [(a, b, c), (a, c, d)]
    return verts, np.array(tris)


def torus(n_major=48, n_minor=24, major=1.0, minor=0.35):
    u = 2 * np.pi * np.arange(n_major) / n_major
    v = 2 * np.pi * np.arange(n_minor) / n_minor
    uu, vv = np.meshgrid(u, v, indexing="ij")
    rr = major + minor * np.cos(vv)
    verts = np.column_stack([(rr * np.cos(uu)).ravel(), (rr * np.sin(uu)).ravel(), (minor * np.sin(vv)).ravel()])
    idx = lambda i, j: (i % n_major) * n_minor + (j % n_minor)  # noqa: E731
    tris = []
    for i in range(n_major):
        for j in range(n_minor):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            tris += [(a, b, c), (a, c, d)]
    return verts, np.array(tris)


# -- the independent check --------------------------------------------------------------------
def winding_numbers(points, verts, tris):
    tri = verts[tris]
    chunk = max(1, 400_000 // len(tris))  # keeps the temporaries near 10 MB
    out = np.empty(len(points))
    for i in range(0, len(points), chunk):
        p = points[i:i + chunk, None, None, :]
        a, b, c = (tri[None, :, k, :] - p[:, :, 0, :] for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        num = np.einsum("ptk,ptk->pt", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ptk,ptk->pt", a, b) * lc
               + np.einsum("ptk,ptk->pt", a, c) * lb + np.einsum("ptk,ptk->pt", b, c) * la)
        out[i:i + chunk] = 2 * np.arctan2(num, den).sum(axis=1) / (4 * np.pi)
    return out


def shell_cells(occ):
    """Cells with a face neighbour of the other state: where a wrong answer would show."""
    shell = np.zeros_like(occ)
    for ax in range(3):
        d = np.diff(occ, axis=ax)
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[ax], hi[ax] = slice(0, -1), slice(1, None)
        shell[tuple(lo)] |= d
        shell[tuple(hi)] |= d
    return np.argwhere(shell)


def agreement_with_winding(grid, verts, tris, rng, n_random=1200, n_shell=1200):
    """(at the surface, anywhere): fractions of sampled cells where the check agrees.

    Uniformly drawn cells measure the share of all cells that agree; cells at the
    surface are where a wrong answer would show, so they are tested on their own.
    """
    occ = grid.occupancy
    shell = shell_cells(occ)
    picks = [shell[rng.choice(len(shell), size=min(n_shell, len(shell)), replace=False)],
             np.column_stack([rng.integers(0, n, n_random) for n in occ.shape])]
    result = []
    for ijk in picks:
        if len(ijk) == 0:
            result.append(1.0)
            continue
        inside = winding_numbers(grid.origin + (ijk + 0.5) * grid.voxel_size, verts, tris) >= 0.5
        result.append(float(np.mean(inside == occ[tuple(ijk.T)])))
    return tuple(result)


def border_cells(occ):
    """Inside cells on the grid's outer faces: a streak always runs into one."""
    return int(occ[[0, -1]].sum() + occ[:, [0, -1]].sum() + occ[:, :, [0, -1]].sum())


def centres(grid):
    axes = [grid.origin[k] + (np.arange(grid.shape[k]) + 0.5) * grid.voxel_size for k in range(3)]
    return np.meshgrid(*axes, indexing="ij")


# -- grid frame ---------------------------------------------------------------------------------
@pytest.mark.parametrize("resolution", [64, 100, 257])
def test_grid_frame_cubic_cells_resolution_along_longest_side_with_margin(resolution):
    verts, tris = box_mesh((0, 0, 0), (4.0, 2.0, 1.0))
    grid = voxelize(verts, tris, resolution)
    assert isinstance(grid, VoxelGrid)
    assert grid.voxel_size == pytest.approx(4.0 / resolution)
    assert grid.shape[0] == resolution + 2  # longest side plus one margin cell each way
    assert grid.shape[1] < grid.shape[0] and grid.shape[2] < grid.shape[1]
    lo, hi = grid.bounds
    assert np.all(lo < 0) and np.all(hi > (4.0, 2.0, 1.0))
    assert border_cells(grid.occupancy) == 0
    # the cells of a box are exactly those whose centre lies in it
    x, y, z = centres(grid)
    expected = (x > 0) & (x < 4) & (y > 0) & (y < 2) & (z > 0) & (z < 1)
    assert np.array_equal(grid.occupancy, expected)


# -- closed meshes: both modes agree with the winding number ------------------------------------
CLOSED = {
    "cube": lambda: box_mesh(),
    "uv_sphere": lambda: uv_sphere(40, 20),
    "torus": lambda: torus(),
}


@pytest.mark.parametrize("mode", ["parity", "robust"])
@pytest.mark.parametrize("name", sorted(CLOSED))
def test_closed_mesh_matches_winding_number(name, mode, rng):
    verts, tris = CLOSED[name]()
    grid = voxelize(verts, tris, 96, mode=mode)
    at_surface, anywhere = agreement_with_winding(grid, verts, tris, rng)
    assert at_surface >= 0.999 and anywhere >= 0.999
    assert border_cells(grid.occupancy) == 0


def test_torus_keeps_its_hole():
    verts, tris = torus()
    grid = voxelize(verts, tris, 64)
    assert not grid.contains([[0.0, 0.0, 0.0]])[0]
    assert grid.contains([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]).all()


def test_sphere_volume_close_to_polyhedron_volume():
    verts, tris = uv_sphere(64, 32)
    a, b, c = (verts[tris[:, k]] for k in range(3))
    exact = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    for mode in ("parity", "robust"):
        grid = voxelize(verts, tris, 128, mode=mode)
        assert grid.volume == pytest.approx(exact, rel=0.01)


# Spot is closed. Suzanne's head is closed but her eyes are open at the back, where the
# winding number reads 0.7 to 0.8 at a few surface cells and the vote says outside.
@pytest.mark.parametrize("name", shared_mesh_params("spot.obj", "suzanne.obj"))
def test_real_mesh_matches_winding_number(name, rng):
    surface_share = {"spot.obj": 0.999, "suzanne.obj": 0.99}[name]
    path = shared_mesh(name)
    verts, tris = load_obj(path)
    grid = voxelize(verts, tris, 96)
    at_surface, anywhere = agreement_with_winding(grid, verts, tris, rng, n_random=700, n_shell=700)
    assert anywhere >= 0.999 and at_surface >= surface_share


# -- exact ties: rays through edges and vertices ----------------------------------------------
def snapped_to_cell_centres(verts, tris, resolution):
    """The mesh with every vertex moved onto a cell centre of its own grid, keeping the bbox.

    Then every vertex sits on a column ray of every axis and edges run through many more:
    any tie counted twice or not at all shows up as a streak or a hole in parity mode.
    """
    lo, hi = verts.min(0), verts.max(0)
    grid = voxelize(verts, tris, resolution, mode="parity")
    g = (verts - grid.origin) / grid.voxel_size
    snapped = grid.origin + (np.round(g - 0.5) + 0.5) * grid.voxel_size
    snapped[np.isclose(verts, lo)] = np.broadcast_to(lo, verts.shape)[np.isclose(verts, lo)]
    snapped[np.isclose(verts, hi)] = np.broadcast_to(hi, verts.shape)[np.isclose(verts, hi)]
    return snapped


def test_rays_through_edges_and_vertices_count_once(rng):
    verts, tris = uv_sphere(24, 12)
    snapped = snapped_to_cell_centres(verts, tris, 64)
    parity = voxelize(snapped, tris, 64, mode="parity")
    g = (snapped - parity.origin) / parity.voxel_size
    on_centres = np.abs(g - np.floor(g) - 0.5) == 0.0
    assert on_centres.mean() > 0.8  # the ties are exact, not just close
    occ = parity.occupancy
    ijk = np.vstack([np.column_stack([rng.integers(0, n, 2000) for n in occ.shape]), shell_cells(occ)[:3000]])
    # a centre on the surface has no true answer: decide only where the winding number is
    # the same integer a thousandth of a voxel away along all six axis directions
    c = parity.origin + (ijk + 0.5) * parity.voxel_size
    w = np.array([winding_numbers(c + d * 1e-3 * parity.voxel_size, snapped, tris)
                  for d in np.vstack([np.eye(3), -np.eye(3)])])
    decided = (np.abs(w - np.round(w)) < 1e-6).all(0) & (np.round(w) == np.round(w[0])).all(0)
    assert decided.mean() > 0.9
    for mode in ("parity", "robust"):
        occ = voxelize(snapped, tris, 64, mode=mode).occupancy
        assert border_cells(occ) == 0
        assert np.array_equal(occ[tuple(ijk[decided].T)], w[0, decided] > 0.5)


def test_axis_aligned_diagonals_through_cell_centres():
    # the cube's face diagonals pass exactly through column centres in every axis
    verts, tris = box_mesh((0, 0, 0), (1, 1, 1))
    for mode in ("parity", "robust"):
        grid = voxelize(verts, tris, 64, mode=mode)
        assert grid.cell_count == 64**3


# -- zero-area and duplicate triangles -----------------------------------------------------------
def _messy_copy(verts, tris, rng, other_winding):
    """The mesh plus zero-area triangles and duplicates, in shuffled order."""
    n = len(verts)
    mid = (verts[tris[:5, 0]] + verts[tris[:5, 1]]) / 2  # collinear with two mesh vertices
    extra = [
        tris[:5, [0, 0, 1]],                                             # repeated vertex
        np.column_stack([tris[:5, 0], tris[:5, 1], n + np.arange(5)]),  # collinear
        tris[rng.choice(len(tris), 40, replace=False)],                 # exact duplicates
        tris[rng.choice(len(tris), 40, replace=False)][:, [1, 2, 0]],   # same, rotated
    ]
    if other_winding:
        extra.append(tris[rng.choice(len(tris), 40, replace=False)][:, [0, 2, 1]])
    messy = np.vstack([tris] + extra)
    rng.shuffle(messy)
    return np.vstack([verts, mid]), messy


@pytest.mark.parametrize("mode", ["parity", "robust"])
def test_degenerate_and_duplicate_triangles_change_nothing(mode, rng):
    verts, tris = uv_sphere(30, 15)
    base = voxelize(verts, tris, 80, mode=mode).occupancy
    # the first occurrence of a duplicate is the one kept, so in any order the result stays
    assert np.array_equal(voxelize(*_messy_copy(verts, tris, rng, False), 80, mode=mode).occupancy, base)
    # copies in the other winding come after the original: dropped, nothing changes
    reversed_copies = tris[rng.choice(len(tris), 40, replace=False)][:, ::-1]
    appended = np.vstack([tris, reversed_copies])
    assert np.array_equal(voxelize(verts, appended, 80, mode=mode).occupancy, base)


def test_parity_ignores_winding_of_kept_duplicates(rng):
    verts, tris = uv_sphere(30, 15)
    base = voxelize(verts, tris, 80, mode="parity").occupancy
    assert np.array_equal(voxelize(*_messy_copy(verts, tris, rng, True), 80, mode="parity").occupancy, base)


def test_unwelded_triangle_soup_equals_indexed_mesh():
    # every triangle with its own three vertices: shared edges only by coordinates
    verts, tris = uv_sphere(30, 15)
    soup = verts[tris].reshape(-1, 3)
    soup_tris = np.arange(len(soup)).reshape(-1, 3)
    for mode in ("parity", "robust"):
        assert np.array_equal(voxelize(soup, soup_tris, 80, mode=mode).occupancy,
                              voxelize(verts, tris, 80, mode=mode).occupancy)


def test_orientation_does_not_matter():
    verts, tris = torus()
    flipped = tris[:, ::-1]
    for mode in ("parity", "robust"):
        assert np.array_equal(voxelize(verts, flipped, 64, mode=mode).occupancy,
                              voxelize(verts, tris, 64, mode=mode).occupancy)


# -- open and self-intersecting meshes: robust mode -----------------------------------------------
def test_cube_without_top_face_is_solid_in_robust_mode():
    verts, tris = box_mesh()
    top = np.all(verts[tris][:, :, 2] == 1.0, axis=1)
    closed = voxelize(verts, tris, 64).occupancy
    open_robust = voxelize(verts, tris[~top], 64).occupancy
    assert np.count_nonzero(open_robust != closed) <= 1e-3 * closed.sum()
    assert border_cells(open_robust) == 0
    # the thesis' parity streaks through the hole to the top of the grid
    assert border_cells(voxelize(verts, tris[~top], 64, mode="parity").occupancy) > 0


def test_sphere_with_cap_cut_off_is_the_capped_solid():
    n_lon, n_lat, cut_ring = 36, 18, 3
    verts, tris = uv_sphere(n_lon, n_lat)
    ring_z = np.cos(np.pi * (cut_ring + 1) / n_lat)
    above = np.any(verts[tris][:, :, 2] > ring_z + 1e-9, axis=1)
    open_tris = tris[~above]
    # closed counterpart: the same mesh with a flat fan over the cut ring
    ring = 1 + cut_ring * n_lon + np.arange(n_lon)
    centre = len(verts)
    fan = np.column_stack([np.full(n_lon, centre), ring, np.roll(ring, -1)])
    closed_verts = np.vstack([verts, [0, 0, ring_z]])
    closed_tris = np.vstack([open_tris, fan])
    # the grid frames differ (the cap is gone), so compare both at the closed mesh's frame
    expected = voxelize(closed_verts, closed_tris, 80).occupancy
    got = voxelize(closed_verts, open_tris, 80).occupancy
    assert border_cells(got) == 0
    assert np.count_nonzero(got != expected) <= 2e-3 * expected.sum()
    assert border_cells(voxelize(closed_verts, open_tris, 80, mode="parity").occupancy) > 0


def _tilted(verts, angle=0.3):
    c, s = np.cos(angle), np.sin(angle)
    return verts @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]]).T @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T


@pytest.mark.parametrize("tris", [[[0, 1, 2], [0, 2, 3]], [[0, 1, 2]]], ids=["plane", "triangle"])
def test_a_sheet_at_a_slant_encloses_nothing(tris):
    # every ray crosses a slanted sheet once; counted, they made the wedge between the sheet and
    # the grid's far corner a "solid" (a tree grew into a selected Plane). Open rays do not vote.
    sheet = _tilted(np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)) + [0, 0, 2]
    with pytest.raises(ValueError, match="empty"):
        voxelize(sheet, np.array(tris), 64)


def test_box_open_on_two_sides_is_still_solid():
    # the one axis whose rays pass through neither hole decides for the cells between them
    verts, tris = box_mesh()
    gone = np.all(verts[tris][:, :, 2] == 1.0, axis=1) | np.all(verts[tris][:, :, 0] == 1.0, axis=1)
    closed = voxelize(verts, tris, 64).occupancy
    got = voxelize(verts, tris[~gone], 64).occupancy
    assert border_cells(got) == 0
    assert np.count_nonzero(got != closed) <= 2e-3 * closed.sum()


def test_a_closed_mesh_at_a_slant_is_solid():
    # a closed mesh has no open ray: the vote is two of three
    verts, tris = uv_sphere(24, 12)
    grid = voxelize(_tilted(verts), tris, 64)
    x, y, z = centres(grid)
    assert 0.97 < grid.cell_count / np.count_nonzero(x * x + y * y + z * z < 1.0) < 1.01


def test_intersecting_boxes_make_their_union():
    va, ta = box_mesh((0, 0, 0), (2, 1, 1))
    vb, tb = box_mesh((1, 0.5, 0.25), (3, 2, 0.75))
    verts = np.vstack([va, vb])
    tris = np.vstack([ta, tb + len(va)])
    grid = voxelize(verts, tris, 96)
    x, y, z = centres(grid)
    in_a = (x > 0) & (x < 2) & (y > 0) & (y < 1) & (z > 0) & (z < 1)
    in_b = (x > 1) & (x < 3) & (y > 0.5) & (y < 2) & (z > 0.25) & (z < 0.75)
    assert np.array_equal(grid.occupancy, in_a | in_b)
    # parity cancels the overlap: that is why robust mode is the default
    parity = voxelize(verts, tris, 96, mode="parity").occupancy
    assert not parity[in_a & in_b].any()


REAL = ["stanford-bunny.obj", "teapot.obj", "suzanne.obj", "spot.obj"]


@pytest.mark.parametrize("name", shared_mesh_params(*REAL))
def test_real_meshes_are_solid_without_streaks(name, rng):
    path = shared_mesh(name)
    verts, tris = load_obj(path)
    grid = voxelize(verts, tris, 128)
    occ = grid.occupancy
    # a streak runs through the margin to the grid's faces; the margin stays empty
    assert border_cells(occ) == 0
    fraction = occ.sum() / occ.size
    assert 0.05 < fraction < 0.7
    # the generalized winding number (robust to holes) agrees nearly everywhere
    n_random = max(100, 2_000_000 // len(tris))
    assert agreement_with_winding(grid, verts, tris, rng, n_random=n_random, n_shell=0)[1] >= 0.99


# -- bad input ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "verts, tris, message",
    [
        (np.zeros((0, 3)), np.zeros((0, 3), int), "empty"),
        (box_mesh()[0], np.zeros((0, 3), int), "empty"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float), np.array([[0, 1, 2], [1, 3, 2]]), "flat"),
        (np.where(np.arange(24).reshape(8, 3) == 5, np.nan, box_mesh()[0]), box_mesh()[1], "NaN"),
        (np.where(np.arange(24).reshape(8, 3) == 7, np.inf, box_mesh()[0]), box_mesh()[1], "infinite"),
        (box_mesh()[0], box_mesh()[1] + 1, "indices"),
        (box_mesh()[0], box_mesh()[1] - 1, "indices"),
        (box_mesh()[0], box_mesh()[1].astype(float), "integers"),
        (box_mesh()[0][:, :2], box_mesh()[1], "shape"),
        # sizes where the grid is not numbers: 1e300 was told "origin must be finite", a side near
        # 1.8e308 overflowed to "encloses no cell centre", a denormal one divided by zero
        (box_mesh()[0] * 1e300, box_mesh()[1], "2e\\+300 m across"),
        (box_mesh()[0] * 1.7e308, box_mesh()[1], "inf m across"),
        (box_mesh()[0] * 5e-324, box_mesh()[1], "m across"),
        (box_mesh()[0] * 1e-12, box_mesh()[1], "m across"),
        (box_mesh()[0] + 1j, box_mesh()[1], "complex"),  # (numpy dropped the imaginary part)
    ],
)
def test_bad_mesh_raises_clear_error(verts, tris, message):
    with pytest.raises(ValueError, match=message):
        voxelize(verts, tris, 64)


@pytest.mark.parametrize("resolution", [63, 1025, 0, 128.5, True])
def test_bad_resolution_raises(resolution):
    with pytest.raises(ValueError, match="resolution"):
        voxelize(*box_mesh(), resolution)


def test_bad_mode_raises():
    with pytest.raises(ValueError, match="mode"):
        voxelize(*box_mesh(), 64, mode="winding")


def test_grid_too_large_is_refused_before_allocating(monkeypatch):
    monkeypatch.setattr(vx, "MEMORY_LIMIT_BYTES", 64 * 1024**2)
    with pytest.raises(ValueError, match=r"514x514x514 grid needs about 0\.1\d GiB"):
        voxelize(*box_mesh(), 512)
    need = vx.working_bytes((514, 514, 514), 8, 12)
    assert 514**3 <= need < 1.2 * 514**3


def test_detail_above_512_is_refused_with_the_range():
    with pytest.raises(ValueError, match="between 64 and 512"):
        voxelize(*box_mesh(), 1024)


def test_mesh_enclosing_no_cell_centre_says_so():
    # two closed boxes far smaller than a voxel, at opposite corners: no centre inside
    va, ta = box_mesh((0, 0, 0), (1e-3, 1e-3, 1e-3))
    vb, tb = box_mesh((1, 1, 1), (1.001, 1.001, 1.001))
    with pytest.raises(ValueError, match="empty"):
        voxelize(np.vstack([va, vb]), np.vstack([ta, tb + 8]), 64)
    # an open bent sheet (two faces of a box) has a volume box but encloses nothing
    verts, tris = box_mesh()
    keep = np.all(verts[tris][:, :, 2] == 1.0, axis=1) | np.all(verts[tris][:, :, 0] == 1.0, axis=1)
    with pytest.raises(ValueError, match="empty"):
        voxelize(verts, tris[keep], 64)


def test_accepts_int32_float32_and_lists():
    verts, tris = box_mesh()
    ref = voxelize(verts, tris, 64).occupancy
    assert np.array_equal(voxelize(verts.astype(np.float32), tris.astype(np.int32), 64).occupancy, ref)
    assert np.array_equal(voxelize(verts.tolist(), tris.astype(np.uint16).tolist(), 64).occupancy, ref)


# -- progress and cancel: a file of 20,000 coincident cubes voxelized for ~50 s without a word ---
@pytest.mark.parametrize("mode", ["robust", "parity"])
@pytest.mark.parametrize("threads", [1, 2])
def test_progress_is_reported_as_slabs_finish_and_the_grid_is_the_same(mode, threads, monkeypatch):
    monkeypatch.setattr(vx, "_thread_count", lambda: threads)
    monkeypatch.setattr(vx, "_REPORT_EVERY", 0.0)  # every wake-up reports: the test sees many
    verts, tris = uv_sphere(48, 24)
    seen = []
    grid = voxelize(verts, tris, 128, mode=mode, progress=seen.append)
    assert np.array_equal(grid.occupancy, voxelize(verts, tris, 128, mode=mode).occupancy)
    assert seen and seen[-1] == pytest.approx(1.0) and np.all(np.diff(seen) >= 0) and min(seen) >= 0.0
    assert len(set(seen)) >= (4 if threads == 1 else 2), seen  # more than one report a pass


def test_detail_128_splits_a_pass_into_enough_slabs_for_progress_and_balance():
    """The cache-sized buffer alone gave a 130-wide grid 5 slabs a pass (one slab of 20,000 coincident
    cubes took 4-10 s); the threads now get _TASKS_PER_THREAD slabs each, with the same cells."""
    dims = (130, 130, 130)
    slabs = -(-dims[0] // vx._slab_width(dims, 0))
    assert slabs >= vx._TASKS_PER_THREAD * vx._thread_count()


@pytest.mark.parametrize("threads", [1, 2])
def test_a_cancel_in_progress_stops_the_voxelize_before_its_next_pass(threads, monkeypatch):
    from tree_growth.core.errors import GrowCancelled
    monkeypatch.setattr(vx, "_thread_count", lambda: threads)
    calls = []
    kernel = vx._dense_slabs

    def counted(*args):
        calls.append(args[5])  # the pass' slab axis
        return kernel(*args)

    monkeypatch.setattr(vx, "_dense_slabs", counted)

    def cancel(fraction):
        raise GrowCancelled("the grow was cancelled")

    verts, tris = uv_sphere(48, 24)
    with pytest.raises(GrowCancelled):
        voxelize(verts, tris, 128, progress=cancel)
    # the first pass (z rays, slabs along x) stopped: the y and x passes never ran
    assert calls and set(calls) == {0}, calls
    assert len(calls) <= vx._TASKS_PER_THREAD * threads


def test_a_mesh_crowns_voxelize_reports_to_the_grow_and_can_be_cancelled():
    from tree_growth.core import pipeline
    from tree_growth.core.errors import GrowCancelled
    from tree_growth.core.settings import GrowRequest
    verts, tris = uv_sphere(48, 24, radius=1.5, center=(0, 0, 3))
    request = GrowRequest.build(voxels={"resolution": 96})
    seen = []
    pipeline.crown_volume(request, (verts, tris), progress=seen.append)
    assert seen and seen[-1] == pytest.approx(1.0)

    def cancel(fraction):
        raise GrowCancelled("the grow was cancelled")

    with pytest.raises(GrowCancelled):
        pipeline.grow_request(request, mesh=(verts, tris), progress=lambda f: cancel(f) if f > 0 else None)


def test_a_progress_that_is_not_a_function_is_refused_up_front():
    with pytest.raises(ValueError, match="progress must be a function"):
        voxelize(*box_mesh(), 64, progress=5)
