# A2C as the paper specifies (MODEL.md §9); torchrl A2CLoss + GAE(vectorized=True).
name: a2c              # a2c | ppo (the loss)
lr: 1.0e-4             # Adam learning rate
weight_decay: 1.0e-4   # L2 weight decay (Adam)
gamma: 0.99            # discount per decision
lmbda: 1.0             # GAE lambda (1 = Monte-Carlo returns)
frames_per_batch: 3000      # one update every 3000 env steps [Q]
num_envs: 6                 # 6 synchronous copies x 500 steps [P]
minibatches: 1              # 1 = one full-batch step (classic A2C)
epochs: 1              # passes over each batch
entropy_coef: 0.0      # entropy bonus weight
clip_epsilon: 0.2           # PPO only
grad_clip: 0.5         # gradient norm clip
normalize_advantage: false # standardise advantages per batch
max_iterations: 2000   # update cap (0: the warm start only)
convergence_window: 10 # §9 stop: iterations averaged
convergence_threshold: 1.0 # §9 stop: mean loss below this
eval_episodes: 5            # TAR: deterministic evaluation episodes per iteration
eval_every: 1               # evaluate every N iterations (curves.csv has NaN TAR in between)
stop_at_convergence: true   # stop when the §9 loss criterion is met
hidden: [128, 128, 128] # actor and critic MLP hidden layers
init_log_std: -1.2039728043259361   # log 0.3
init_head_gain: null   # actor output layer: orthogonal init x gain, zero bias (null: torch default init)
checkpoint_every: 10   # iterations between checkpoints (resume)
