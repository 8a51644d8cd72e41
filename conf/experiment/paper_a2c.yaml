# @package _global_
# The paper's setting (MODEL.md §9): IDC-SRAN (R_f on) trained with A2C on the random-walk TE, paper budgets.
defaults:
  - override /algo: a2c
  - override /profile: paper
reward:
  force: true            # R_f on: IDC-SRAN
