"""Mesh -> VoxelGrid (being written)."""


def voxelize(vertices, triangles, resolution=256, mode="robust"):
    raise NotImplementedError("voxelize is being written")
