# idc: the root config. Every stage composes this with the Hydra compose API (idc/config.py).
# Override anything on the command line: `idc sim scene=corridor crowd=social_force seed=3`.
defaults:
  - _self_
  - scene: eth
  - crowd: random_walk
  - robot: fmwr
  - env: default
  - reward: default
  - algo: a2c
  - irl: default
  - goed: default
  - data: default
  - eval: default
  - tracking: default
  - launcher: local     # local | ray (pip install 'idc[ray]'; docs/RAY.md)
  - sweep: default      # idc rl sweep: seeds x arms on the launcher (sweep=rf_ablation: R_f on/off)
  - profile: default   # quick | default | paper: budgets only
  - experiment: null   # a named recipe (conf/experiment/, docs/RECIPES.md): experiment=paper_a2c; applied last

seed: 0                # seed of every random draw of a command (numpy and torch generators)
rl:                    # idc rl train, run level (budgets live in conf/profile/*.yaml; idc/config.py RlConfig)
  resume: false        # continue outputs/rl/<run>/ from its checkpoint.pt
  run_name: null       # null: derived from the config (<variant>-<scene>-<crowd>[-ppo][-tag])
  tag: null
  target_completion: null  # also stop once the eval completion rate reaches this
  patience: null       # also stop after this many evaluations without a better eval completion / TAR
  init_policy: null    # warm start (curriculum) from this policy.pt
  bc_frames: 0         # decisions per imitation round (with rl.bc_teacher set)
  bc_rounds: 1         # DAgger rounds (1 = plain behaviour cloning)
  bc_epochs: 20        # passes over the imitation labels per round
  bc_teacher: null     # warm start by imitating: null (no warm start) | goal_pd | social_force
  bc_teacher_params: {}  # social_force teacher: idc/controllers/sf_robot.py SFRobotParams overrides, e.g. {B: 0.3}
  bc_launch_time: 0.0  # DAgger: the states of each episode's first bc_launch_time s (the launch from rest) ...
  bc_launch_weight: 1.0  # ... weigh this many times as much in the imitation loss (time 0 or weight 1: unweighted)
  critic_warmup: 0     # first iterations update only the critic
  keep_best: false     # policy.pt = the best evaluated iterate (last.pt = the last)
  constant_social: null  # stand-in R_theta in [-1, 0] while no IRL reward exists
  collector: single    # single | multisync
  eval_task: null      # task of the TAR evaluation episodes: null = env.task | fixed | random
  eval_seed: 4242      # base seed of the TAR evaluation episodes
paths:
  root: .              # outputs, data and the MLflow store live under this directory
  data: ${paths.root}/data # fetched data and the GOED
  outputs: ${paths.root}/outputs # stage outputs
  models: ${paths.root}/models  # shipped trained reward and policies, used when outputs/ lacks them
sim:
  controller: goal_pd  # goal_pd (torque PD for the FMWR, velocity P for the point mass) | random | zero
  episodes: 2          # idc sim: episodes
  batch_size: 2        # idc sim: episodes stepped together
  kp: 2.0              # goal_pd: desired speed gain [1/s] toward the goal, capped at v_pref
  kv: 2.0              # goal_pd: velocity-error gain
  v_pref: 1.2          # goal_pd and the social-force robot: cruise speed [m/s]
