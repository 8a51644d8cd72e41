# @package _global_
# ADM-RL under the same labelled deviation as algo=ppo_fast (conf/algo/ppo_fast.yaml): the point mass with
# velocity actions every 0.4 s (MODEL.md §5.2), PPO, the social-force training crowd that sees the robot, route
# guidance, and the DAgger warm start from the social-force robot's velocity commands. The torque-only keys of
# ppo_fast (decision_steps, R_f) do not apply to the point mass. Its smoothness keys are switched off here: the
# launch weighting of the warm start, the finer torque increment and the comfort term serve the torque robot's
# launch (conf/algo/ppo_fast.yaml), and the baseline keeps the recipe it was measured and shipped with.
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
