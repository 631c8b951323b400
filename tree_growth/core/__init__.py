"""tree_growth.core: numpy + numba only; never imports bpy.

Pipeline: mesh --voxelize--> VoxelGrid --grow--> Skeleton --radii--> Skeleton(r).
"""
from . import _numba_setup  # noqa: F401  (must come before any kernel module)
from .volume import VoxelGrid, box, ellipsoid, cylinder, cone, SHAPES
from .skeleton import Skeleton
from .radii import davinci_radii, assign_radii
from .voxelize import voxelize
from .generators import GENERATORS, grow, make_params
from .forces import ForceSolver

__all__ = [
    "VoxelGrid", "voxelize", "box", "ellipsoid", "cylinder", "cone", "SHAPES",
    "Skeleton", "davinci_radii", "assign_radii",
    "GENERATORS", "grow", "make_params",
    "ForceSolver",
]
