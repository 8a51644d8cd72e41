# @package _global_
# LABELLED DEVIATION from the paper (MODEL.md §14): the recipe of the shipped policies, PPO from a DAgger warm start.
# What each key changes from the paper and why: docs/RECIPES.md; named runs of it: conf/experiment/.
defaults:
  - /algo/ppo@algo
  - override /crowd: social_force
  - _self_
algo:
  lr: 3.0e-5
  clip_epsilon: 0.1
  epochs: 2
  num_envs: 60
  frames_per_batch: 3000
  eval_episodes: 100
  lmbda: 0.95
  eval_every: 10
  stop_at_convergence: false
  init_log_std: -1.8971199848858813   # log 0.15
crowd:
  robot_visible: true
env:
  decision_steps: 5
  increment_scale: 1
  guidance: route
  train_scenes: [eth, corridor]
reward:
  force_variant: velocity_error
  v_pref: 0.9
  c_f: 0.01
  c_s: 0.1
  c_acc: 0.1
  a_comfort: 0.27
rl:
  tag: fast
  bc_teacher: social_force
  bc_teacher_params: {B: 0.2, a_max: 0.27, wall_guard: 2.5, v0: 0.9}
  bc_launch_time: 3.0
  bc_launch_weight: 5.0
  bc_frames: 40000
  bc_rounds: 8
  bc_epochs: 10
  critic_warmup: 15
  eval_task: fixed
  keep_best: true
  patience: 4
