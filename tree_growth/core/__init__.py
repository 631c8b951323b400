"""tree_growth.core: numpy + numba only; never imports bpy.

Pipeline: mesh --voxelize--> VoxelGrid --grow--> Skeleton --radii--> Skeleton(r);
``GrowRequest`` + ``grow_request`` run it all from one checked set of settings.
"""
from . import _numba_setup  # must come before any kernel module: it points their cache folder
from .volume import VoxelGrid, box, ellipsoid, cylinder, cone, SHAPES
from .skeleton import Skeleton
from .radii import davinci_radii, assign_radii
from .voxelize import voxelize
from .generators import GENERATORS, grow, make_params
from .forces import ForceSolver
from . import chains, skinning, structure  # noqa: F401  (their kernels too, before the cache setting is given back)
from .errors import GrowCancelled, TreeGrowthError
from .settings import GrowRequest
from .pipeline import grow_request

_numba_setup.lean(__name__)  # our kernels are never C function pointers: no cfunc wrapper
_numba_setup.restore()  # every kernel is declared: numba's own setting is the process's again

from .._api_names import NAMES as _API_NAMES

__all__ = list(_API_NAMES)  # (one list with the package's, which must answer it without importing core)
