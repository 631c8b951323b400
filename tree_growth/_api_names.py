"""The public API's names, kept in one place that imports nothing: ``tree_growth`` answers them
lazily (enabling the add-on starts the kernel warm-up before numba loads, so the package itself
must not import core), and ``tree_growth.core`` exports them."""

NAMES = (
    "VoxelGrid", "voxelize", "box", "ellipsoid", "cylinder", "cone", "SHAPES",
    "Skeleton", "davinci_radii", "assign_radii",
    "GENERATORS", "grow", "make_params",
    "ForceSolver",
    "GrowRequest", "grow_request", "TreeGrowthError", "GrowCancelled",
)
