# @package _global_
# A2C from a random initialisation (issue 21): a probe recipe, NOT a result; no run of it has completed
# an evaluation episode yet. Its choices and what the probe found: docs/RECIPES.md#a2c_scratch
defaults:
  - override /algo: a2c
  - override /crowd: social_force
  - _self_
algo:
  lr: 3.0e-4
  epochs: 4
  minibatches: 6
  normalize_advantage: true
  lmbda: 0.95
  gamma: 0.99
  num_envs: 60
  frames_per_batch: 3000
  init_log_std: -1.8971199848858813   # log 0.15
  stop_at_convergence: false          # the §9 loss criterion means nothing with normalised advantages
  eval_every: 5
  eval_episodes: 20
crowd:
  robot_visible: true
env:
  decision_steps: 5
  increment_scale: 1
  guidance: route
  train_scenes: [eth@0, corridor@0, eth@5, corridor@3, eth, corridor]
reward:
  force_variant: velocity_error
  v_pref: 0.9
  c_f: 0.01
  c_s: 0.1
rl:
  tag: scratch
  eval_task: fixed
  keep_best: true
