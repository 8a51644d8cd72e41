# @package _global_
# LABELLED DEVIATION from the paper (MODEL.md §14, issue 5): the setting that learned on 2 cores.
#  * PPO (torchrl ClipPPOLoss, clip 0.2, 4 epochs x 6 minibatches, lr 3e-4, normalised advantages, GAE
#    lambda 0.95) instead of A2C (lr 1e-4, one full-batch step per 3000 frames), which is far too slow;
#  * torque decisions every 0.1 s (env.decision_steps=5; the increment is scaled x5, so the torque rate
#    averaged over a decision stays <= 50 N m/s) with gamma 0.99 per decision (a 10 s horizon);
#  * R_f scored against the velocity error (1.3 m/s toward the goal minus the velocity; MODEL.md §6 variant),
#    weight c_f = 0.01 so that the whole shaping stream of a 90 s episode (900 decisions) stays below the
#    +10 goal reward (with c_f = 0.05 a robot pushing gently toward the goal while stalled by Coulomb
#    friction out-earned reaching it; measured, see the issue 5 report);
#  * 60 envs x 50 decisions per 3000-frame update; no stop at the §9 loss criterion (it is meaningless with
#    normalised advantages); TAR every 10 iterations on 10 episodes.
# Yaw is held by projecting increments on the yaw-free subspace (env.yaw_mode=project, the default).
# What learned (measured): add a time cost (the learned R_s, or rl.constant_social=-0.08 while no IRL reward
# exists) and a behaviour-cloning warm start (rl.bc_frames=60000 rl.bc_epochs=10); a curriculum continues
# from a trained policy.pt with rl.init_policy=... (e.g. no pedestrians, then env.task=fixed, then crowds).
defaults:
  - /algo/ppo@algo
  - _self_
algo:
  num_envs: 60
  frames_per_batch: 3000
  eval_episodes: 10
  lmbda: 0.95
  eval_every: 10
  stop_at_convergence: false
env:
  decision_steps: 5
reward:
  force_variant: velocity_error
  c_f: 0.01
rl:
  tag: fast
