# The batched torchrl env (MODEL.md §11.2 multi-rate timing).
batch_size: 8          # envs stepped together in one simulator
control_dt: 0.02       # FMWR control step [s]
decision_steps: 1      # FMWR decision period = decision_steps x control_dt (increments scaled by the same factor)
increment_scale: null  # FMWR torque increment per decision = increment_scale x robot.dtau_max x action (null: decision_steps)
adm_decision_dt: 0.4   # point-mass decision period [s]
ped_dt: 0.05           # pedestrian update period [s]
rk4_substeps: 4        # RK4 substeps per control step (FMWR)
yaw_mode: project      # project | penalty | observe | none   (MODEL.md §7.5, A8)
guidance: goal         # goal: the state's goal vector points at the goal (MODEL.md §5) | route: at the scene's
                       # corner waypoint while the straight path is blocked (scene 1's L), then the goal
train_scenes: null     # idc rl train only: e.g. [eth, corridor] trains in both scenes at once (the envs split
                       # evenly, each scene with its own crowd of the configured kind); null = just `scene`.
                       # <scene>@<n>: n pedestrians; a suffix :blind / :reactive sets whether that entry's
                       # social-force walkers see the robot, e.g. [eth, eth@8:blind, corridor:blind]
goal_eps: 0.3          # goal reached within this distance [m]
r_ped: 0.25            # pedestrian radius r_P [m]
task: random           # random: random start and goal >= min_task_distance apart | fixed: the scene's start/goal
min_task_distance: 8.0 # task=random: start-goal distance at least this [m]
t_max: null            # null: the scene's t_max
