# The thesis' space colonization: about 1000 attraction points, voxels 256, the one-axis parity test, plain 8 x 8 tubes, plain da Vinci radii
import bpy
settings = bpy.context.scene.tree_growth.edit_target(bpy.context)
settings.generator = 'space_colonization'
settings.voxels.resolution = 256
settings.voxels.mode = 'parity'
settings.radii.tip_radius = 0.0
settings.radii.exponent = 2.0
settings.radii.taper = 0.0
settings.look.sides = 8
settings.look.rings = 8
settings.look.thickness = 1.0
settings.space_colonization.attraction_points = 1000
settings.space_colonization.influence_radius = 0.12
settings.space_colonization.kill_distance = 0.03
settings.space_colonization.min_branch_length = 0.01
settings.space_colonization.max_branch_length = 0.04
settings.space_colonization.trunk_length = 1.0
settings.space_colonization.tropism = (0.0, 0.0, 0.0)
settings.space_colonization.min_spacing = 0.3
settings.space_colonization.stall_iterations = 10
settings.space_colonization.max_nodes = 200000
settings.space_colonization.leader_height = 0.0
settings.space_colonization.levels_from_crown = False
settings.space_colonization.min_fork_angle = 0.0
