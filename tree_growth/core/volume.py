"""VoxelGrid: the crown volume every generator grows into, and mesh-free crown shapes."""
from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from .errors import TreeGrowthError

#: the same bound as a skeleton's coordinates (skeleton.MAX_COORDINATE)
MAX_COORDINATE = 1e9


@numba.njit(cache=True, nogil=True)
def _contains_kernel(occupancy, origin, voxel_size, points, out):
    nx, ny, nz = occupancy.shape
    inv = 1.0 / voxel_size
    for i in range(points.shape[0]):
        fx = (points[i, 0] - origin[0]) * inv
        fy = (points[i, 1] - origin[1]) * inv
        fz = (points[i, 2] - origin[2]) * inv
        # NaN fails every comparison, so it lands outside.
        if fx >= 0.0 and fy >= 0.0 and fz >= 0.0 and fx < nx and fy < ny and fz < nz:
            out[i] = occupancy[int(fx), int(fy), int(fz)]
        else:
            out[i] = False


@numba.njit(cache=True, nogil=True)
def _moments_kernel(occupancy, sums, lo, hi):
    """One pass: returns the inside count; fills per-axis index sums (float64) and the
    inside cells' index bounds (int64, preset to (shape, -1)). The caller allocates: array
    construction inside a kernel adds to its first-use compile."""
    nx, ny, nz = occupancy.shape
    count = 0
    for i in range(nx):
        for j in range(ny):
            row = 0
            first = -1
            last = -1
            zsum = 0
            for k in range(nz):
                if occupancy[i, j, k]:
                    row += 1
                    zsum += k
                    if first < 0:
                        first = k
                    last = k
            if row:
                count += row
                sums[0] += i * row
                sums[1] += j * row
                sums[2] += zsum
                lo[0] = min(lo[0], i)
                hi[0] = max(hi[0], i)
                lo[1] = min(lo[1], j)
                hi[1] = max(hi[1], j)
                lo[2] = min(lo[2], first)
                hi[2] = max(hi[2], last)
    return count


def _as_occupancy(values) -> np.ndarray:
    """A C-contiguous bool array; numbers only when each is exactly 0 or 1 (a NaN or a density
    of 0.3 was read as inside: a float field of NaN grew a tree filling the whole grid)."""
    array = np.asarray(values)
    if array.dtype != np.bool_:
        if array.dtype.kind not in "biuf":
            raise TypeError(array.dtype)
        if array.size and not np.isin(array, (0, 1)).all():
            raise TreeGrowthError("occupancy must hold True / False (or 0 / 1), not other numbers or NaN")
    return np.ascontiguousarray(array, dtype=np.bool_)


@dataclass(eq=False)
class VoxelGrid:
    """Boolean occupancy on a cubic lattice.

    ``occupancy[x, y, z]`` is True inside; cell (0, 0, 0)'s lower corner sits at
    ``origin`` (world units, Blender Z up) and every cell is ``voxel_size`` wide.
    """

    occupancy: np.ndarray
    origin: np.ndarray
    voxel_size: float
    _flat_inside: np.ndarray | None = field(default=None, repr=False)
    _moments_cache: tuple | None = field(default=None, repr=False)
    #: where the tree stands (z), when the crown says so: a mesh-free crown's Base. None: the
    #: generators' rule (z = 0, or a trunk's length under a crown reaching below it)
    ground: float | None = None

    def __post_init__(self):
        try:
            self.occupancy = _as_occupancy(self.occupancy)
            self.origin = np.asarray(self.origin, dtype=np.float64).reshape(3)
            self.voxel_size = float(self.voxel_size)
        except TreeGrowthError:
            raise
        except (TypeError, ValueError):
            raise TreeGrowthError("a voxel grid needs a boolean 3-D occupancy, a 3-vector origin and a "
                                  "voxel size") from None
        if self.occupancy.ndim != 3:
            raise TreeGrowthError("occupancy must be a 3-D array")
        if not np.all(np.isfinite(self.origin)) or not (self.voxel_size > 0.0 and self.voxel_size < MAX_COORDINATE):
            raise TreeGrowthError("origin must be finite and voxel_size positive")
        if self.ground is not None:
            if isinstance(self.ground, bool) or not isinstance(self.ground, (int, float, np.floating, np.integer)) \
                    or not abs(float(self.ground)) < MAX_COORDINATE:
                raise TreeGrowthError(f"the ground must be a finite height in metres or None, not {self.ground!r}")
            self.ground = float(self.ground)

    # -- geometry -------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int]:
        return self.occupancy.shape

    @property
    def resolution(self) -> int:
        return max(self.occupancy.shape)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """World-space (lower, upper) corners of the whole grid."""
        return self.origin.copy(), self.origin + np.array(self.shape) * self.voxel_size

    @property
    def cell_count(self) -> int:
        # the moments pass counts too (and is cached): a second full pass cost 0.15 s at detail 512
        return int(self._moments_counted()[0])

    @property
    def volume(self) -> float:
        return self.cell_count * self.voxel_size**3

    def is_empty(self) -> bool:
        return not self.occupancy.any()

    def _moments_counted(self):
        # occupancy is treated as immutable once the grid is made, so one pass serves all
        if self._moments_cache is None:
            sums, lo, hi = np.zeros(3), np.array(self.shape, np.int64), np.full(3, -1, np.int64)
            self._moments_cache = (_moments_kernel(self.occupancy, sums, lo, hi), sums, lo, hi)
        return self._moments_cache

    def _moments(self):
        count, sums, lo, hi = self._moments_counted()
        if count == 0:
            raise TreeGrowthError("the volume is empty")
        return count, sums, lo, hi

    def occupied_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """World-space (lower, upper) corners of the inside cells."""
        _, _, lo, hi = self._moments()
        return self.origin + lo * self.voxel_size, self.origin + (hi + 1) * self.voxel_size

    def center_of_mass(self) -> np.ndarray:
        """World-space centroid of the inside cells."""
        count, sums, _, _ = self._moments()
        return self.origin + (sums / count + 0.5) * self.voxel_size

    def cell_centers(self) -> np.ndarray:
        """(k, 3) world positions of the inside cells' centres."""
        ijk = np.argwhere(self.occupancy)
        return self.origin + (ijk + 0.5) * self.voxel_size

    def inside_sample(self, most: int = None) -> tuple[np.ndarray, int]:
        """(centres, cells each stands for): the inside cells' centres as ``cell_centers`` gives
        them when there are at most ``most`` (default INSIDE_SAMPLE_MOST), else every s-th of them
        in the same order (s the second value), built a slab at a time. ``cell_centers`` takes ~72
        bytes an inside cell at its peak: 2.9 GB for a 4 m crown at detail 512 (61M cells), for an
        aim or a preview that needs a few thousand."""
        step = self._sample_step(most)
        if step == 1:
            return self.cell_centers(), 1
        return self.origin + (self._inside_every(step) + 0.5) * self.voxel_size, step

    def inside_index_sample(self, most: int = None) -> tuple[np.ndarray, int]:
        """``inside_sample``'s cells as (k, 3) int64 indices (``np.argwhere(occupancy)`` up to ``most``)."""
        step = self._sample_step(most)
        return (np.argwhere(self.occupancy) if step == 1 else self._inside_every(step)), step

    def centres_every(self, step: int) -> np.ndarray:
        """The centres of the inside cells 0, step, 2 step, ... in C order (``cell_centers()[::step]``
        without listing every cell)."""
        return self.origin + (self._inside_every(max(_whole("step", step), 1)) + 0.5) * self.voxel_size

    def _sample_step(self, most) -> int:
        most = INSIDE_SAMPLE_MOST if most is None else max(_whole("most", most), 1)
        return -(-self._moments()[0] // most)

    def _inside_every(self, step) -> np.ndarray:
        """(k, 3) int64 indices of the inside cells whose C-order ordinals are 0, step, 2 step, ...,
        a slab of x layers at a time (~8 MB of index temporaries whatever the grid)."""
        nx, ny, nz = self.shape
        slab = max(1, _SAMPLE_SLAB_CELLS // max(ny * nz, 1))
        parts, seen = [np.empty((0, 3), np.int64)], 0
        for i0 in range(0, nx, slab):
            block = self.occupancy[i0:i0 + slab]
            flat = np.flatnonzero(block)
            picked = flat[(-seen) % step::step]  # the global ordinals 0, s, 2s, ... of C order
            seen += len(flat)
            ijk = np.column_stack(np.unravel_index(picked, block.shape)).astype(np.int64)
            ijk[:, 0] += i0
            parts.append(ijk)
        return np.concatenate(parts)

    # -- queries --------------------------------------------------------------------
    def contains(self, points) -> np.ndarray:
        """True for every point inside; O(1) a point."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        out = np.empty(len(pts), dtype=np.bool_)
        _contains_kernel(self.occupancy, self.origin, self.voxel_size, pts, out)
        return out

    def sample(self, n: int, rng=None, density=None) -> np.ndarray:
        """``n`` points uniformly inside (or weighted by ``density(points) -> weights``)."""
        rng = np.random.default_rng(rng)
        count = self.cell_count
        if count == 0:
            raise TreeGrowthError("cannot sample an empty volume")
        n = int(n)
        if n < 0:
            raise TreeGrowthError(f"cannot sample {n} points")
        if density is None:
            pick = self._inside_cells_at(rng.integers(0, count, size=n))
        else:
            if self._flat_inside is None:
                self._flat_inside = np.flatnonzero(self.occupancy.ravel())
            cells = self._flat_inside
            centers = self.origin + (np.column_stack(np.unravel_index(cells, self.shape)) + 0.5) * self.voxel_size
            w = np.clip(np.asarray(density(centers), dtype=np.float64), 0.0, None)
            if not np.isfinite(w).all() or w.sum() <= 0.0:
                raise TreeGrowthError("density must give finite, non-negative weights, not all zero")
            pick = cells[rng.choice(len(cells), size=n, p=w / w.sum())]
        ijk = np.column_stack(np.unravel_index(pick, self.shape)).astype(np.float64)
        return self.origin + (ijk + rng.random((n, 3))) * self.voxel_size

    def _inside_cells_at(self, ranks) -> np.ndarray:
        """Flat indices of the inside cells with these ranks in C order (what
        ``np.flatnonzero(occupancy)[ranks]`` gives), one x layer at a time: the whole list took
        4.6 s and 0.5 GB for a 4 m crown at detail 512, to pick 2000 points."""
        nx = self.shape[0]
        layer = self.occupancy.reshape(nx, -1)
        before = np.concatenate([[0], np.cumsum(np.count_nonzero(layer, axis=1))])
        which = np.searchsorted(before, ranks, side="right") - 1
        out = np.empty(len(ranks), np.int64)
        for x in np.unique(which):  # at most one pass per layer that holds a pick
            mine = which == x
            out[mine] = np.flatnonzero(layer[x])[ranks[mine] - before[x]] + x * layer.shape[1]
        return out

    def downsample(self, resolution: int) -> "VoxelGrid":
        """A coarser grid: a coarse cell is inside when any fine cell in it is."""
        if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution < 1:
            raise TreeGrowthError(f"a coarser resolution is a whole number of at least 1, not {resolution!r}")
        f = int(np.ceil(self.resolution / resolution))
        return VoxelGrid(block_any(self.occupancy, f), self.origin, self.voxel_size * f, ground=self.ground)


def _whole(name, value) -> int:
    """``value`` as an int when it is a whole number (not a bool, NaN or infinity), else TreeGrowthError."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (float, np.floating)) and np.isfinite(value) and float(value).is_integer():
        return int(value)
    raise TreeGrowthError(f"{name} must be a whole number, not {value!r}")


def block_any(occupancy, f: int) -> np.ndarray:
    """The grid's cells grouped f x f x f from the origin corner (the far sides padded empty): a
    block is True when any of its cells is."""
    occ = np.pad(occupancy, [(0, (-s) % f) for s in occupancy.shape])
    for axis in range(3):  # one axis at a time: f strided ORs (a 6-d .any() is ~30x slower)
        take = [slice(None)] * 3
        coarse = None
        for k in range(f):
            take[axis] = slice(k, None, f)
            coarse = occ[tuple(take)].copy() if coarse is None else coarse | occ[tuple(take)]
        occ = coarse
    return occ


def cube_offsets(reach: int = 1) -> np.ndarray:
    """The (2 reach + 1)^3 cell offsets (int64 rows dx, dy, dz, each -reach..reach, the cell's own
    0, 0, 0 among them, in C order): reach 1 is a cell's 26 neighbours and itself. One helper for
    every "the cells round these cells" lookup, so none builds its own cube."""
    span = np.arange(-int(reach), int(reach) + 1, dtype=np.int64)
    return np.stack(np.meshgrid(span, span, span, indexing="ij"), -1).reshape(-1, 3)


# -- crown shapes without a mesh ---------------------------------------------------------
def _vector3(name, value) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64).reshape(3)
    except (TypeError, ValueError):
        raise TreeGrowthError(f"the shape's {name} must be three numbers (x, y, z), not {value!r}") from None


#: the finest mesh-free shape: the Detail setting's cap (voxelize.MAX_RESOLUTION, which imports this
#: module; a test checks they agree). 1024 was refused by the memory budget on every crown, and a
#: direct call at 1024 built a 1 GB grid before any budget saw it
MAX_SHAPE_RESOLUTION = 512
_SAMPLE_SLAB_CELLS = 1 << 20  # cells per slab of inside_sample (its index temporaries: ~8 MB)
#: inside_sample's default: every inside cell of any crown at detail 128 (126^3 = 2.0M), so the trees
#: there are the ones every cell gives; at ~100 bytes a listed cell its peak stays near 200 MB
INSIDE_SAMPLE_MOST = 1 << 21
_SHAPE_SLAB_CELLS = 1 << 22  # cells per slab of a mesh-free shape (its temporaries: ~100 MB)


def _shape_grid(center, size, resolution, inside_fn, progress=None) -> VoxelGrid:
    """Voxelize an analytic shape given by ``inside_fn(u)`` on unit coords u in [-1, 1]^3;
    ``progress(fraction)`` after each slab (it may raise GrowCancelled: an ellipsoid at detail
    512 takes 1-5 s)."""
    center, size = _vector3("center", center), _vector3("size", size)
    if not (np.all(np.isfinite(center)) and np.all(np.isfinite(size)) and np.all(size > 0)):
        raise TreeGrowthError("shape center must be finite and size positive")
    if np.abs(center).max() > MAX_COORDINATE or size.max() > MAX_COORDINATE:
        raise TreeGrowthError(f"shape center and size must lie within {MAX_COORDINATE:g}")
    whole = isinstance(resolution, (int, np.integer)) or (isinstance(resolution, float) and resolution.is_integer())
    if isinstance(resolution, bool) or not whole or not 8 <= resolution <= MAX_SHAPE_RESOLUTION:
        raise TreeGrowthError(f"resolution must be a whole number between 8 and {MAX_SHAPE_RESOLUTION}, "
                              f"not {resolution!r}")
    resolution = int(resolution)
    inner = resolution - 2  # one empty cell of margin on each side
    voxel = float(size.max()) / inner
    if size.min() < voxel:  # it would fill a whole voxel: a 1 cm x 1 km crown grew in 7.8 m cells
        raise TreeGrowthError(f"the crown shape is {size.min():.3g} m thin and {size.max():.3g} m across: thinner "
                              f"than one voxel ({voxel:.3g} m) at detail {resolution}; make it thicker or raise "
                              f"the detail (at most {MAX_SHAPE_RESOLUTION})")
    dims = np.maximum(np.ceil(size / voxel).astype(int), 1) + 2
    origin = center - dims * voxel / 2.0
    axes = [origin[k] + (np.arange(dims[k]) + 0.5) * voxel for k in range(3)]
    u = [((axes[k] - center[k]) / (size[k] / 2.0)) for k in range(3)]
    ux, uy, uz = np.meshgrid(*u, indexing="ij", sparse=True)
    # a few z layers at a time: the shape's float64 temporaries over the whole grid took 8 bytes a
    # cell (8.6 GB peak at resolution 1024), the grid itself takes one
    occ = np.empty(tuple(int(d) for d in dims), np.bool_)
    step = max(1, _SHAPE_SLAB_CELLS // int(dims[0] * dims[1]))
    for k0 in range(0, int(dims[2]), step):
        k1 = min(k0 + step, int(dims[2]))
        occ[:, :, k0:k1] = np.broadcast_to(inside_fn(ux, uy, uz[:, :, k0:k1]), (dims[0], dims[1], k1 - k0))
        if progress is not None:
            progress(k1 / int(dims[2]))
    return VoxelGrid(occ, origin, voxel)


def box(center=(0, 0, 3), size=(3, 3, 3), resolution=128, progress=None) -> VoxelGrid:
    return _shape_grid(center, size, resolution, lambda x, y, z: (abs(x) <= 1) & (abs(y) <= 1) & (abs(z) <= 1),
                       progress)


def ellipsoid(center=(0, 0, 3), size=(3, 3, 3), resolution=128, progress=None) -> VoxelGrid:
    return _shape_grid(center, size, resolution, lambda x, y, z: x * x + y * y + z * z <= 1.0, progress)


def cylinder(center=(0, 0, 3), size=(3, 3, 3), resolution=128, progress=None) -> VoxelGrid:
    """Upright (Z) cylinder."""
    return _shape_grid(center, size, resolution, lambda x, y, z: (x * x + y * y <= 1.0) & (abs(z) <= 1), progress)


def cone(center=(0, 0, 3), size=(3, 3, 3), resolution=128, progress=None) -> VoxelGrid:
    """Upright cone, wide at the bottom and pointed at the top, like a spruce."""
    return _shape_grid(
        center, size, resolution,
        lambda x, y, z: (abs(z) <= 1) & (np.sqrt(x * x + y * y) <= (1.0 - z) / 2.0), progress,
    )


SHAPES = {"box": box, "ellipsoid": ellipsoid, "cylinder": cylinder, "cone": cone}
