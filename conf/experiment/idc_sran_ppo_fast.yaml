# @package _global_
# The shipped IDC-SRAN policy's recipe (models/MANIFEST.json): algo=ppo_fast, 80 iterations, paper budgets.
defaults:
  - override /algo: ppo_fast
  - override /profile: paper
algo:
  max_iterations: 80     # the shipped run's cap (keep_best picks the best evaluated iterate)
