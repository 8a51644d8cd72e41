# @package _global_
# ADM-RL under the ppo_fast recipe: the point mass with velocity actions every 0.4 s (MODEL.md §5.2).
# The torque robot's launch-smoothness keys are off (docs/RECIPES.md).
defaults:
  - ppo_fast
  - override /robot@_global_.robot: point_mass
  - _self_
env:
  increment_scale: null
reward:
  c_acc: 0.0
rl:
  bc_launch_time: 0.0
