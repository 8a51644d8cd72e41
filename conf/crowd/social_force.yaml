# Social force model (MODEL.md §10.2, Helbing-Farkas-Vicsek 2000 parameters); spawn rules as the random walk.
defaults:
  - random_walk
  - _self_
kind: social_force
respawn_avoid_robot: false   # SFM walkers never teleport
robot_visible: true    # the robot is one more SFM agent to the pedestrians (docs/DEVIATIONS.md; A34 proposes false)
sfm_v0: 1.3            # desired speed [m/s]
sfm_v0_random: false   # true: N(1.34, 0.26^2) clipped to [0.8, 1.8]
sfm_lambda: 0.5        # anisotropy
