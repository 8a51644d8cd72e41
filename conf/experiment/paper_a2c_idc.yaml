# @package _global_
# The paper's "IDC" ablation: paper_a2c without the force term R_f (A2C, random-walk TE, paper budgets).
defaults:
  - override /algo: a2c
  - override /profile: paper
reward:
  force: false           # R_f off: IDC
