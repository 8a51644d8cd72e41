# @package _global_
# The shipped reward's recipe (models/MANIFEST.json, models/irl/eth): idc irl train at paper budgets, before
# the current IRL defaults (no warm start, 10 reward steps, a 0.15 m learner, one process).
defaults:
  - override /scene: eth
  - override /profile: paper
irl:
  bc_rounds: 0           # no DAgger warm start of the learner
  reward_steps: 10       # reward updates per round (§8.7's 10)
  learner_radius: 0.15   # m, the point-mass learner's body radius
  bc_log_std: null       # keep irl.init_log_std
  workers: 0             # every env in one process
