# @package _global_
# Tiny budgets for tests and the demo.
profile_name: quick
sim:
  episodes: 1
