# @package _global_
# The shipped IDC policy's recipe (models/MANIFEST.json): idc_sran_ppo_fast without R_f.
defaults:
  - override /algo: ppo_fast
  - override /profile: paper
algo:
  max_iterations: 80     # the shipped run's cap
reward:
  force: false           # R_f off: IDC
