# A2C as the paper specifies (MODEL.md §9); torchrl A2CLoss + GAE(vectorized=True).
name: a2c
lr: 1.0e-4
weight_decay: 1.0e-4
gamma: 0.99
lmbda: 1.0
frames_per_batch: 3000      # one update every 3000 env steps [Q]
num_envs: 6                 # 6 synchronous copies x 500 steps [P]
minibatches: 1              # 1 = one full-batch step (classic A2C)
epochs: 1
entropy_coef: 0.0
clip_epsilon: 0.2           # PPO only
grad_clip: 0.5
normalize_advantage: false
max_iterations: 2000
convergence_window: 10
convergence_threshold: 1.0
eval_episodes: 5            # TAR: deterministic evaluation episodes per iteration
eval_every: 1               # evaluate every N iterations (curves.csv has NaN TAR in between)
stop_at_convergence: true   # stop when the §9 loss criterion is met
hidden: [128, 128, 128]
init_log_std: -1.2039728043259361   # log 0.3
checkpoint_every: 10
