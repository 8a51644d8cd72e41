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
  - profile: default   # quick | default | paper: budgets only; applied last

seed: 0
paths:
  root: .              # outputs, data and the MLflow store live under this directory
  data: ${paths.root}/data
  outputs: ${paths.root}/outputs
sim:
  controller: goal_pd  # goal_pd (torque PD for the FMWR, velocity P for the point mass) | random | zero
  episodes: 2
  batch_size: 2
  kp: 2.0              # goal_pd: desired speed gain [1/s] toward the goal, capped at v_pref
  kv: 2.0              # goal_pd: velocity-error gain
  v_pref: 1.2
