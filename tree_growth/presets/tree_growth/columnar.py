# Upright limbs reaching for the sky, like a Lombardy poplar (use a tall, narrow crown)
import bpy
settings = bpy.context.scene.tree_growth.edit_target(bpy.context)
settings.generator = 'space_colonization'
settings.voxels.resolution = 128
settings.voxels.mode = 'robust'
settings.radii.tip_radius = 0.0
settings.radii.exponent = 2.2
settings.look.sides = 8
settings.look.rings = 2
settings.look.thickness = 1.0
settings.space_colonization.attraction_points = 3000
settings.space_colonization.influence_radius = 0.1
settings.space_colonization.kill_distance = 0.025
settings.space_colonization.min_branch_length = 0.01
settings.space_colonization.max_branch_length = 0.04
settings.space_colonization.trunk_length = 0.0
settings.space_colonization.tropism = (0.0, 0.0, 0.8)
settings.space_colonization.min_spacing = 0.3
settings.space_colonization.stall_iterations = 10
settings.space_colonization.max_nodes = 200000
