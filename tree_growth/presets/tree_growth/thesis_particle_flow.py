# The thesis' particle flow, table 2: 500 particles, 500 iterations, combine at 0.1 m, attraction 0.25, 10 ms steps, gravity 10 m/s2, a node every 0.1 m; none of the later additions
import bpy
settings = bpy.context.scene.tree_growth.edit_target(bpy.context)
settings.generator = 'particle_flow'
settings.voxels.resolution = 256
settings.voxels.mode = 'parity'
settings.radii.tip_radius = 0.0
settings.radii.exponent = 2.0
settings.look.sides = 8
settings.look.rings = 8
settings.look.thickness = 1.0
settings.particle_flow.particle_count = 500
settings.particle_flow.max_iterations = 500
settings.particle_flow.combine_distance = 0.1
settings.particle_flow.attraction = 0.25
settings.particle_flow.attraction_range = 0.0
settings.particle_flow.time_step = 0.01
settings.particle_flow.gravity = 10.0
settings.particle_flow.min_branch_length = 0.1
settings.particle_flow.density = 'uniform'
settings.particle_flow.branch_attraction = 0.0
settings.particle_flow.damping = 0.0
settings.particle_flow.trunk_pull = 0.0
settings.particle_flow.trunk_top = 0.0
settings.particle_flow.rising = True
settings.particle_flow.scale_to_crown = False
settings.particle_flow.trunk_length = 1.0
