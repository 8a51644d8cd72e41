# @package _global_
# A2C from a random initialisation (issue 21): a probe recipe, NOT a result. It learns R_f in the empty room
# but has not learnt to pass a crowd. Its choices and what the probes found: docs/RECIPES.md#a2c_scratch
defaults:
  - override /algo: a2c
  - override /crowd: social_force
  - _self_
algo:
  lr: 1.0e-4
  epochs: 1
  minibatches: 6
  normalize_advantage: true
  lmbda: 0.95
  gamma: 0.99
  num_envs: 60
  frames_per_batch: 3000
  init_log_std: -2.995732273553991    # log 0.05
  init_head_gain: 0.01                # the initial mean increment is ~0 in every state
  stop_at_convergence: false          # the §9 loss criterion means nothing with normalised advantages
  eval_every: 10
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
  c_f: 0.05                           # the paper's weight (Eq. 18)
  F_eps: 12.0                         # R_f's dead zone above the wheels' Coulomb friction 4 tau_c / r = 10.7 N
  c_s: 0.1
rl:
  tag: scratch
  eval_task: fixed
  keep_best: true
