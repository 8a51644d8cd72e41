# @package _global_
# The shipped ADM-RL policy's recipe (models/MANIFEST.json): algo=adm_fast (point mass), 80 iterations.
defaults:
  - override /algo: adm_fast
  - override /profile: paper
algo:
  max_iterations: 80     # the shipped run's cap
