# @package _global_
# The shipped reward (models/irl/eth): `idc irl train scene=eth profile=paper`, i.e. today's IRL defaults
# (conditional one-step MaxEnt estimator, memory layout social-26-mem-v2, level anchor) at the paper's 480
# rounds, seed 0.
defaults:
  - override /scene: eth
  - override /profile: paper
