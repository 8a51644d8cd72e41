# idc unit d43aa8c3c565f8a62384740f368ea3fc99d86dd7aa6b5448241b891d2f2f7e94
seed: 0
profile_name: paper
paths:
  root: .
  data: ./data
  outputs: ./outputs
  models: ./models
sim:
  controller: goal_pd
  episodes: 2
  batch_size: 2
  kp: 2.0
  kv: 2.0
  v_pref: 1.2
scene:
  name: eth
  kind: polygon
  polygon:
  - - 0.0
    - 7.7
  - - 15.5
    - 7.7
  - - 15.5
    - 0.0
  - - 21.6
    - 0.0
  - - 21.6
    - 17.4
  - - 0.0
    - 17.4
  waypoints:
  - - 16.5
    - 8.7
  start:
  - 18.5
  - 1.0
  goal:
  - 2.0
  - 15.5
  n_pedestrians: 15
  t_max: 90.0
  data_scene: null
crowd:
  kind: social_force
  dv: 0.05
  v_max: 1.8
  v_init: 1.2
  v_init_min: 0.5
  v_init_max: 1.7
  robot_clearance: 1.5
  ped_clearance: 0.6
  robot_visible: true
  respawn_avoid_robot: false
  sfm_v0: 1.3
  sfm_v0_random: false
  sfm_lambda: 0.5
  replay_split: all
  replay_order: uniform
  replay_time_slack: 4.0
robot:
  kind: fmwr
  m_b: 30.0
  m_w: 1.0
  r: 0.075
  a: 0.2
  b: 0.2
  I_w: 0.004
  I_b: 1.3
  b_v: 0.01
  tau_c: 0.2
  eps: 0.1
  dtau_max: 1.0
  tau_max: 2.0
  radius: 0.36
  v_max: 1.5
env:
  batch_size: 8
  control_dt: 0.02
  decision_steps: 5
  increment_scale: 1.0
  adm_decision_dt: 0.4
  ped_dt: 0.05
  rk4_substeps: 4
  yaw_mode: project
  guidance: route
  train_scenes:
  - eth
  - corridor
  goal_eps: 0.3
  r_ped: 0.25
  task: random
  min_task_distance: 8.0
  t_max: null
reward:
  force: true
  force_variant: velocity_error
  social: true
  social_path: null
  c_s: 0.1
  c_f: 0.01
  c_o: 0.01
  c_psi: 0.01
  c_sq: 0.005
  c_coll: 10.0
  c_com: 10.0
  c_disc: 0.0
  c_acc: 0.1
  a_comfort: 0.27
  F_eps: 1.0
  v_pref: 0.9
  d_act: 3.0
algo:
  name: ppo
  lr: 3.0e-05
  weight_decay: 0.0001
  gamma: 0.99
  lmbda: 0.95
  frames_per_batch: 3000
  num_envs: 60
  minibatches: 6
  epochs: 2
  entropy_coef: 0.0
  clip_epsilon: 0.1
  grad_clip: 0.5
  normalize_advantage: true
  max_iterations: 80
  convergence_window: 10
  convergence_threshold: 1.0
  eval_episodes: 100
  eval_every: 10
  stop_at_convergence: false
  hidden:
  - 128
  - 128
  - 128
  init_log_std: -1.8971199848858813
  checkpoint_every: 10
irl:
  rounds: 480
  lr: 0.0003
  lr_schedule: cosine
  weight_decay: 0.001
  hidden:
  - 128
  - 128
  - 128
  reward_steps: 3
  batch: 256
  rl_iterations: 2
  rl_steps: 50
  goed_envs: 21
  te_envs: 18
  sample_goed: 16
  sample_te: 8
  te_t_max: 40.0
  collision_penalty: 10.0
  learner_radius: 0.0
  goed_contact: true
  sample_max_steps: 150
  rl_lr: 0.0003
  rl_weight_decay: 0.0001
  rl_gamma: 0.9
  rl_lmbda: 0.95
  entropy_coef: 0.001
  rl_minibatches: 6
  rl_grad_clip: 0.5
  policy_hidden:
  - 128
  - 128
  - 128
  init_log_std: -1.2039728043259361
  rl_algo: ppo
  rl_epochs: 4
  rl_clip_epsilon: 0.2
  monitor_estimator: unbiased
  checkpoint_every: 10
  resume: false
  auc_max_rows: 0
  reward_init_bias: 1.0
  torch_threads: 1
  workers: 1
  bc_rounds: 4
  bc_frames: 6000
  bc_epochs: 30
  bc_lr: 0.001
  bc_log_std: -2.302585092994046
  bc_hold_rounds: 0
  reward_path: null
  score_dt: null
  estimator: conditional
  env_every: 20
  cond_samples: 32
  sampler_min_std: 0.3
  sampler_max_std: 1.0
  sampler_init_std: 1.0
  sampler_lr: 0.001
  sampler_broad: 0.0
  replay: 1
  replay_states: 0
  memory: true
  anchor: 1.0
eval:
  repeats: 100
  scenes:
  - eth
  - corridor
  seed: 1000
  policies:
  - idc_sran
  - idc
  - adm_rl
  - goal_pd
  - social_force
  - orca
  - orca_pm
  policy_paths:
    idc_sran: ./outputs/rl/idc_sran-eth-social_force-ppo-fast/policy.pt
    idc: ./outputs/rl/idc-eth-social_force-ppo-fast/policy.pt
    adm_rl: ./outputs/rl/adm_rl-eth-social_force-ppo-fast/policy.pt
    idc_sran_paper: ./outputs/rl/idc_sran-eth-random_walk/policy.pt
    idc_paper: ./outputs/rl/idc-eth-random_walk/policy.pt
    adm_rl_paper: ./outputs/rl/adm_rl-eth-random_walk/policy.pt
  conditions:
  - reactive
  replay_scenes:
  - zara01
  - zara02
  replay_file: null
  replay_dt: null
  replay_min_length: 6.0
  replay_speed: 0.6
  fair_margin: 0.2
  fair_horizon: 1.0
  fair_attempts: 50
  density: []
  density_scene: eth
  oracle: true
  oracle_params: {}
  orca: {}
  task: fixed
  workers: 0
  batch_size: 25
  timing_period: 0.2
  timing_episodes: 10
  dt_log: 0.4
  n_boot: 2000
  figures: true
  figure_episode: 0
  closeups: 4
  gif: true
  gif_dt: 0.2
  gif_fps: 10
  sf_robot: {}
goed:
  scenes:
  - zara01
  - zara02
  min_frames: 8
  min_displacement: 2.0
  box_pad: 0.2
  val_fraction: 0.2
  seed: 0
data:
  source: /work/shared/data/eth_ucy
  dt:
    zara01: 0.4
    zara02: 0.4
    eth: 0.6666666666666666
tracking:
  enabled: true
  experiment: idc
  uri: null
rl:
  resume: false
  run_name: null
  tag: fast
  target_completion: null
  patience: 4
  constant_social: null
  bc_frames: 40000
  bc_epochs: 10
  bc_rounds: 8
  bc_teacher: social_force
  bc_teacher_params:
    B: 0.2
    a_max: 0.27
    wall_guard: 2.5
    v0: 0.9
  bc_launch_time: 3.0
  bc_launch_weight: 5.0
  critic_warmup: 15
  keep_best: true
  init_policy: null
  collector: single
  eval_task: fixed
  eval_seed: 4242
launcher:
  name: local
  ray:
    address: null
    num_cpus: null
    cpus_per_task: 1.0
    log_to_driver: false
sweep:
  seeds:
  - 0
  - 1
  - 2
  - 3
  name: null
