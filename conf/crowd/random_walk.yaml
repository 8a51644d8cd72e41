# Training-environment random walk (MODEL.md §10.1).
kind: random_walk      # random_walk | social_force | zara_replay
dv: 0.05            # per-axis velocity increment bound per 0.05 s step [m/s]
v_max: 1.8             # speed cap [m/s]
v_init: 1.2         # per-axis initial velocity bound [m/s]
v_init_min: 0.5        # initial speed resampled until in [v_init_min, v_init_max] [m/s]
v_init_max: 1.7        # [m/s]
robot_clearance: 1.5   # spawn distance from the robot's start and goal (and current position) [m]
ped_clearance: 0.6     # spawns at least this far from other pedestrians [m]
robot_visible: false   # pedestrians treat the robot as an agent (social force only)
# MODEL.md §10.1: a respawned walker appears >= robot_clearance from the robot. This makes the crowd depend on
# the robot's path, so evaluation (which pairs crowds across policies) should keep the social-force crowd.
respawn_avoid_robot: true
