# Training-environment random walk (MODEL.md §10.1).
kind: random_walk
dv: 0.05            # per-axis velocity increment bound per 0.05 s step [m/s]
v_max: 1.8
v_init: 1.2         # per-axis initial velocity bound [m/s]
v_init_min: 0.5
v_init_max: 1.7
robot_clearance: 1.5
ped_clearance: 0.6
robot_visible: false
# MODEL.md §10.1: a respawned walker appears >= robot_clearance from the robot. This makes the crowd depend on
# the robot's path, so evaluation (which pairs crowds across policies) should keep the social-force crowd.
respawn_avoid_robot: true
