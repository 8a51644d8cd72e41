# @package _global_
# A2C from a random initialisation, no imitation / teacher / initial policy (issue 21, research probe).
# Compose with `+experiment=a2c_scratch` (or `experiment=a2c_scratch` once conf/experiment is in the defaults).
# STATUS: a probe recipe, NOT a result. On the loaded 2-core machine (load 12-19) no A2C run got past 0 % eval
# completion (20 fixed-task episodes) in the 24k-200k frames it had; see the rl helper's report. What it found:
#  * with these update settings the tanh policy mean SATURATES within ~30k frames (27 % of mean actions
#    > 0.95; 99 % at 45k frames without R_s): the torques ramp at the full increment every decision, the robot
#    crashes in ~1.5 s, and the vanishing tanh gradient keeps it there. A pre-tanh mean penalty (0.01 x
#    mean(MLP(s)^2); idc/algos/a2c_extra.py, not wired into the update yet) kept it out of saturation (mean |a|
#    0.14 / 0.51 / 0.12 and none > 0.95 at 30k / 60k / 120k frames) but had not learned to complete by 120k
#    frames. lr 1e-4 (1 or 2 epochs) does not saturate but barely moves the mean (|a| 0.002-0.024) in
#    100-150k frames either;
#  * the random initial policy crashes in 4-6 s (mean ~ 0 or not, std 0.05-0.3, with or without pedestrians):
#    the torque-increment action integrates exploration noise into a torque random walk; a robot that holds
#    zero torque is never hit by the reactive crowd in 30 s (and is hit in 70-90 % of blind-crowd episodes);
#  * the probe also scaled the initial mean head by 0.01 (a2c_extra.scale_mean_head; not wired either).
# Each choice below, and why:
#  * A2C = torchrl A2CLoss (no ratio, no clipping) with 4 epochs x 6 minibatches per 3000-frame batch, lr 3e-4,
#    per-minibatch normalised advantages, GAE lambda 0.95 (classic one-step-per-batch A2C is far too slow:
#    today's algo=a2c, 180k frames, 0 % completion; the empty-room probe needed several passes);
#  * torque decisions every 0.1 s (env.decision_steps=5) with gamma 0.99 per decision: a 10 s horizon
#    (algo=a2c today decides every 0.02 s, so gamma 0.99 is a 2 s horizon);
#  * one decision moves a torque by at most 1 N m (env.increment_scale=1);
#  * exploration std 0.15 (log -1.897);
#  * R_f = velocity-error variant at c_f 0.01, v_pref 0.9: its whole stream over an episode stays below the
#    +10 goal reward (the goal variant at c_f 0.05 per 0.02 s step can pay 22x the goal reward over 90 s);
#  * R_s at c_s 0.1 (the shipped learned R_theta sits near -1: -0.025 per 0.1 s decision);
#  * route guidance (scene 1's L-shaped plaza);
#  * training crowd: social-force pedestrians that see the robot, in eth and corridor only (ZARA held out),
#    with a density mix: a sixth of the envs each in eth@0, corridor@0, eth@5, corridor@3, eth (15) and
#    corridor (10) (env.train_scenes <scene>@<n>, idc/stages/sections.py);
#  * model selection on fixed-task episodes (rl.eval_task=fixed, rl.keep_best).
defaults:
  - override /algo: a2c
  - override /crowd: social_force
  - _self_
algo:
  lr: 3.0e-4
  epochs: 4
  minibatches: 6
  normalize_advantage: true
  lmbda: 0.95
  gamma: 0.99
  num_envs: 60
  frames_per_batch: 3000
  init_log_std: -1.8971199848858813   # log 0.15
  stop_at_convergence: false          # the §9 loss criterion means nothing with normalised advantages
  eval_every: 5
  eval_episodes: 20
crowd:
  robot_visible: true
env:
  decision_steps: 5
  increment_scale: 1
  guidance: route
  train_scenes: [eth@0, corridor@0, eth@5, corridor@3, eth, corridor]
reward:
  force_variant: velocity_error
  v_pref: 0.9
  c_f: 0.01
  c_s: 0.1
rl:
  tag: scratch
  eval_task: fixed
  keep_best: true
