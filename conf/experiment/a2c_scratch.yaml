# @package _global_
# A2C from a random initialisation, no imitation / teacher / initial policy (issue 21, research probe).
# STATUS: a probe recipe, NOT a result: on the loaded 2-core machine no run of it got past 0-5 % eval
# completion within the frames it had (see the rl helper's report for the curves); it collects the choices the
# probe found necessary so that the next session can scale it. Each choice, and why:
#  * A2C = torchrl A2CLoss (no ratio, no clipping) with 4 epochs x 6 minibatches per 3000-frame batch, lr 3e-4,
#    per-minibatch normalised advantages, GAE lambda 0.95 (classic one-step-per-batch A2C is far too slow:
#    today's algo=a2c, 180k frames, 0 % completion);
#  * torque decisions every 0.1 s (env.decision_steps=5) with gamma 0.99 per decision: a 10 s horizon
#    (algo=a2c today decides every 0.02 s, so gamma 0.99 is a 2 s horizon);
#  * one decision moves a torque by at most 1 N m (env.increment_scale=1);
#  * exploration std 0.15 (log -1.897): at 0.3 the torque random walk saturates sooner;
#  * R_f = velocity-error variant at c_f 0.01, v_pref 0.9: its whole stream over an episode stays below the
#    +10 goal reward (the goal variant at c_f 0.05 per 0.02 s step pays more for loitering than for arriving);
#  * R_s at c_s 0.1 (the shipped learned R_theta sits near -1 on the robot's states);
#  * route guidance (scene 1's L-shaped plaza);
#  * training crowd: social-force pedestrians that see the robot, in eth and corridor only (ZARA held out),
#    plus a density mix: a quarter of the envs each in eth (15), corridor (10), eth@5 and corridor@3
#    (env.train_scenes <scene>@<n>, idc/stages/sections.py);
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
  train_scenes: [eth, corridor, eth@5, corridor@3]
reward:
  force_variant: velocity_error
  v_pref: 0.9
  c_f: 0.01
  c_s: 0.1
rl:
  tag: scratch
  eval_task: fixed
  keep_best: true
