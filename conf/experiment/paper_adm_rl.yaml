# @package _global_
# The paper's ADM-RL baseline (MODEL.md §5.2): the point mass with velocity actions, A2C, paper budgets.
defaults:
  - override /algo: adm
  - override /profile: paper
