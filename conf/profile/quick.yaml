# @package _global_
# Tiny budgets for tests and the demo.
profile_name: quick    # the profile's name (run records, MLflow params)
sim:
  episodes: 1
algo:                  # RL (idc rl train): each variant trains in a few seconds
  frames_per_batch: 600
  num_envs: 6
  max_iterations: 3
  eval_episodes: 2
  checkpoint_every: 2
  eval_every: 1        # TAR every iteration: three points on the curve, not one
rl:                    # warm starts (algo=ppo_fast): a token DAgger pass
  bc_frames: 600
  bc_rounds: 2
  bc_epochs: 2
  patience: null
irl:                   # IRL (idc irl train): the whole stage in a few seconds
  rounds: 3
  rl_iterations: 1
  rl_steps: 10
  goed_envs: 2
  te_envs: 2
  rl_minibatches: 2
  sample_goed: 2
  sample_te: 2
  te_t_max: 12.0
  reward_steps: 2
  batch: 64
  bc_rounds: 1         # a token DAgger warm start
  bc_frames: 200
  bc_epochs: 2
  checkpoint_every: 2
  auc_max_rows: 200
  workers: 0           # a worker process takes longer to start than this whole loop
  env_every: 1         # the env phase (learner, sampling, monitor) every round: the curves have no gaps
  cond_samples: 4
eval:                  # evaluation (idc eval): a few episodes, one process, coarse GIFs
  repeats: 3
  batch_size: 3
  workers: 1
  closeups: 2
  n_boot: 200
  gif_dt: 1.0
  gif_fps: 4
