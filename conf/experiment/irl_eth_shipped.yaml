# @package _global_
# The shipped reward's settings (models/irl/eth, trained at 938c021): the maxent IRL loop at paper budgets.
# models/MANIFEST.json's command names only the keys that differed from the defaults of that time; the
# defaults changed since (conditional estimator, cosine lr, ...), so the keys below restore them too.
defaults:
  - override /scene: eth
  - override /profile: paper
irl:
  estimator: maxent      # the sample-based MaxEnt loop (§8.4), not today's conditional estimator
  env_every: 1           # the learner's env phase every round (what maxent does anyway)
  lr: 5.0e-5             # reward net Adam, the paper's [Q]
  lr_schedule: constant
  weight_decay: 1.0e-4   # the paper's [Q]
  batch: 512
  reward_steps: 10       # reward updates per round (§8.7's 10)
  bc_rounds: 0           # no DAgger warm start of the learner
  bc_log_std: null       # keep irl.init_log_std
  learner_radius: 0.15   # m, the point-mass learner's body radius
  workers: 0             # every env in one process
