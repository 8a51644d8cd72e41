# @package _global_
# LABELLED DEVIATION from the paper (MODEL.md §14, issue 5; docs/DEVIATIONS.md "RL"): the setting that reaches
# >= 90 % completion among 15 pedestrians on 2 cores. Everything it changes, and why (each measured):
#  * PPO (torchrl ClipPPOLoss, clip 0.1, 2 epochs x 6 minibatches, lr 3e-5, normalised advantages, GAE
#    lambda 0.95) instead of A2C (lr 1e-4, one full-batch step per 3000 frames), which is far too slow; from the
#    warm start, clip 0.2 / 4 epochs / lr 1e-4 undid it (eval completion 100 % -> 65-75 % in 25 iterations);
#  * torque decisions every 0.1 s (env.decision_steps=5; the increment is scaled x5 and ramped over the 5
#    control steps, so the torque rate stays <= 50 N m/s at every 0.02 s step) with gamma 0.99 per decision;
#  * R_f scored against the velocity error (1.3 m/s toward the goal minus the velocity; MODEL.md §6 variant)
#    at c_f = 0.01, so the whole shaping stream of an episode stays below the +10 goal reward;
#  * the state's goal vector points at the scene's route waypoint while the straight path is blocked
#    (env.guidance=route; scene 1's L-shaped plaza), as the pedestrians and the scripted baselines do;
#  * training crowd: social-force pedestrians that see the robot (crowd=social_force, robot_visible=true), the
#    evaluation crowd, instead of the robot-blind random walk of the TE;
#  * warm start by DAgger imitation of the social-force robot (rl.bc_teacher=social_force, 8 rounds of 40k
#    decisions): plain behaviour cloning reached 5 % (it drifts off the teacher's states), DAgger 95-97 %.
#    The teacher (rl.bc_teacher_params, idc/envs/sf_robot.py) reacts earlier than the HFV crowd (range
#    B = 0.2 m instead of 0.08 m), cruises at v0 = 0.9 m/s, commands at most a_max (0.27 m/s², below) and, within
#    wall_guard = 2.5 m of a wall, limits its speed toward it to what it can stop. Measured on 100 fixed-task
#    episodes per scene (0.1 s decisions, eval.seed=7000, not the idc eval seeds), completion scenes 1 / 2 and
#    peak |a| at 0.4 s: the previous teacher (a_max 1, v0 1.2, wall_guard 1) 88 / 88 %, 0.98 m/s²; a_max 1,
#    v0 0.9, guard 1.5: 97 / 98 %; a_max 0.7, v0 0.9, guard 2: 98 / 98 %, 0.69; a_max 0.5: 97 / 94 %, 0.49;
#    a_max 0.4, v0 0.9, guard 2.5: 100 / 95 %, 0.39; a_max 0.3, v0 0.7: 99 / 90 %, 0.30; a_max 0.4 at
#    v0 1.2 (40 episodes): 80 / 60 %. A slower cruise lets a gentle robot brake and dodge in time. Earlier
#    (40 episodes, v0 1.2): HFV parameters 68 / 88 %, B 0.5 95 / 55 %. The RL students of the 0.4 m/s² teacher
#    reached 94 / 96 % in idc eval with a peak of 0.58 m/s² (the 1 m/s² teacher's: 93 / 88 %, 1.09-1.22 m/s²);
#  * R_f's reference speed reward.v_pref = 0.9 m/s, the teacher's cruise;
#  * training in scene 1 and scene 2 at once (env.train_scenes, 30 envs each): trained in scene 1 alone, a
#    policy with 93 % there reached 68 % in scene 2;
#  * R_s at c_s = 0.1: the learned R_theta sits near -1 on the robot's states, a time cost of 2.5 per second at
#    c_s = 1, so that 4 s of detour cost as much as a collision; measured, eval completion fell from 90 % to
#    70 % in 50 iterations at c_s = 1;
#  * 15 critic-only iterations after the warm start, exploration std 0.15;
#  * model selection: TAR on 100 fixed-task episodes (50 per scene, the scenes' start and goal, seeds that idc
#    eval never uses) every 10 iterations; policy.pt = the best evaluated iterate, the warm start included
#    (rl.keep_best; last.pt is the last); with 40 episodes the selected iterate scored 95 % there and 81 % /
#    92 % in idc eval, so selection needs the larger set; stop after rl.patience (4) evaluations without a
#    better iterate instead of the §9 loss criterion (meaningless with normalised advantages).
#  * smoothness (issue 6: IDC-SRAN's peak |a| at most 10 % of ADM-RL's, ~0.32 m/s²): the teacher commands at
#    most a_max = 0.27 m/s² (not 0.4); the first 3 s of every episode, the launch from rest, weigh 5x in the
#    DAgger loss (rl.bc_launch_time / bc_launch_weight); one decision moves a torque by at most 1 N m
#    (env.increment_scale=1, the literal MODEL.md §4 increment; 5 before), so the exploration noise (std 0.15)
#    moves it 5x less; and a ride-comfort term (reward.c_acc=0.1 per a_comfort = 0.27 m/s² above 0.27 m/s²)
#    keeps PPO from launching harder than the teacher. Why, measured (run-averaged peak |a| at 0.4 s in idc eval,
#    IDC-SRAN, 100 episodes per scene): the peak was the launch from rest (93 % / 83 % of the episodes peak in
#    the first 2 s), and the student launched ~1.5x harder than its teacher (0.4 m/s² teacher: 0.58 m/s²,
#    17 % / 18.5 % of ADM-RL): its launch torque was ~0.1 N m too high, a 2 % error on the 5 N m action scale
#    that the unweighted loss, dominated by the rest of the episode, does not see. The 3 s x 5 weighting brought
#    the student's launch within ~0.04 m/s² of a 0.3 m/s² teacher (DAgger only: 0.36 / 0.33 m/s², 10.5 % /
#    10.6 %, 93 / 89 % completion; 20x: 80 % TAR-eval completion). PPO then pushed the launch up again
#    (0.3 teacher, 5 N m increments: 0.40 / 0.37, 11.8 %, 96 / 97 %; 0.27: 10.9 % / 12.9 %, 99 / 100 %); with
#    1 N m increments and c_acc 0.1 at a_comfort 0.3 it stayed (0.27: 10.0 % / 9.9 %, 93 / 94 %; 0.25: 8.8 % /
#    9.6 % but 85 % in scene 2), and at a_comfort 0.27 (this) 9.7 % / 9.7 %, 93 / 96 %. Without the launch
#    weighting (session 5, TAR-eval peaks): c_acc 0.05 alone 0.63; increment_scale 1 alone 0.60; a 0.3 teacher
#    0.46-0.50 with either: neither the comfort term nor the finer increment moved the launch then.
# Yaw is held by projecting increments on the yaw-free subspace (env.yaw_mode=project, the default).
defaults:
  - /algo/ppo@algo
  - override /crowd: social_force
  - _self_
algo:
  lr: 3.0e-5
  clip_epsilon: 0.1
  epochs: 2
  num_envs: 60
  frames_per_batch: 3000
  eval_episodes: 100
  lmbda: 0.95
  eval_every: 10
  stop_at_convergence: false
  init_log_std: -1.8971199848858813   # log 0.15
crowd:
  robot_visible: true
env:
  decision_steps: 5
  increment_scale: 1
  guidance: route
  train_scenes: [eth, corridor]
reward:
  force_variant: velocity_error
  v_pref: 0.9
  c_f: 0.01
  c_s: 0.1
  c_acc: 0.1
  a_comfort: 0.27
rl:
  tag: fast
  bc_teacher: social_force
  bc_teacher_params: {B: 0.2, a_max: 0.27, wall_guard: 2.5, v0: 0.9}
  bc_launch_time: 3.0
  bc_launch_weight: 5.0
  bc_frames: 40000
  bc_rounds: 8
  bc_epochs: 10
  critic_warmup: 15
  eval_task: fixed
  keep_best: true
  patience: 4
