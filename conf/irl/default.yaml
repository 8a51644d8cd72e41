# MEDIRL / CIIRL (MODEL.md §8): reward net, forward-RL learner, sampling, monitor.
rounds: 480               # outer IRL rounds (A23)
lr: 3.0e-4                # reward net Adam [P] (paper: 5e-5 [Q], with the maxent surrogate); docs/DEVIATIONS.md
lr_schedule: cosine       # reward-net lr over the rounds [P]: cosine (lr/2 (1 + cos(pi k/rounds))) | constant (§8.7);
                          # docs/DEVIATIONS.md
weight_decay: 1.0e-3      # L2 inside Adam (A29) [P] (paper 1e-4 [Q]); docs/DEVIATIONS.md
hidden: [128, 128, 128]   # g_theta hidden layers (A28)
reward_steps: 3           # reward updates per round [P] (§8.7: 10): 480 x 3 = 1,440 steps of the conditional estimator; with
                          # more, its val AUC peaks and then falls (docs/DEVIATIONS.md)
batch: 256                # expert states (conditional: transitions) and policy states per reward update
reward_init_bias: 1.0     # initial output bias of g_theta [P]: R starts at 0.5(tanh(1)-1) = -0.12, so that an
                          # expert-length walk to the goal costs less than the -10 of a collision
torch_threads: 1          # intra-op threads while training (the nets are small; 0 = torch's default)
workers: 1                # [P] 1: the TE's envs and one GOED sampling env step in a second process (idc.algos.irl.workers),
                          # so two cores simulate at once; 0: every env in this process (not the same run: the worker
                          # draws its actions from its own seeded stream)
# step 1, forward RL: warm-started PPO (or A2C) of the ADM point mass on the current reward
rl_iterations: 5          # learner updates (collect + optimise) per round
rl_steps: 50              # decisions per env per update
goed_envs: 21             # GOED-replay envs per goed.scenes entry: 2 x 21 x 50 = 2100 decisions (70 %)
te_envs: 18               # TE envs (scene/crowd groups): 18 x 50 = 900 decisions (30 %)
collision_penalty: 10.0   # -10 on collision; the goal is absorbing with zero reward
learner_radius: 0.0       # m [P]: contact at env.r_ped = 0.25 m centre distance (real pedestrians walk in pairs closer
                          # than the robot's 0.36 m + r_ped; docs/DEVIATIONS.md)
goed_contact: true        # [P] false: the learner passes through the replayed pedestrians of GOED-replay (they do not react
                          # to it); walls still count. docs/DEVIATIONS.md
rl_lr: 3.0e-4             # [P] deviation from 1e-4, too slow for the round budget (docs/DEVIATIONS.md)
rl_weight_decay: 1.0e-4 # learner Adam weight decay
rl_gamma: 0.9             # [P] per 0.4 s decision (4 s horizon): the discounted cost of living, at most
                          # 1/(1 - gamma) = 10 with R in [-1, 0], never exceeds the -10 of a collision, so crashing
                          # is never the better way out
rl_lmbda: 0.95         # learner GAE lambda
entropy_coef: 1.0e-3      # small entropy bonus (soft-optimal policy) [P]
rl_minibatches: 6         # minibatch steps per update (MODEL.md §14: one full-batch step is too slow)
rl_grad_clip: 0.5      # learner gradient norm clip
policy_hidden: [128, 128, 128] # learner MLP hidden layers
init_log_std: -1.2039728043259361   # log 0.3
rl_algo: ppo              # learner loss [P]: ppo (torchrl ClipPPOLoss) | a2c (torchrl A2CLoss, §8.7); ppo: 4x the gradient
                          # steps per round at about the same cost
rl_epochs: 4              # passes over each collected batch (ppo only; GAE recomputed before each)
rl_clip_epsilon: 0.2      # ppo clip range
# step 2, sampling for B_pi and the reward-loss monitor
sample_goed: 16           # stochastic episodes per GOED scene from GOED start states (2 x 16 = 32)
sample_te: 8              # TE episodes
te_t_max: 40.0            # s, TE time-out for the learner
sample_max_steps: 150     # sampled episodes are cut after this many decisions (60 s; a few GOED tracks are longer)
monitor_estimator: unbiased # L_sq estimator: plugin (Eq. (10) on the pooled histogram) | unbiased (cross-cluster
                          # terms only, no sampling floor: idc.algos.irl.reward_loss.squared_error_unbiased)
# bookkeeping
checkpoint_every: 10      # rounds between atomic checkpoints (resume)
resume: false             # continue from outputs/irl/<scene>/checkpoint.pt
auc_max_rows: 0           # held-out AUC on at most this many validation steps (0 = all)
reward_path: null         # idc irl score: reward checkpoint, or shipped (models/irl/<scene>/reward.pt); null: outputs/irl/<scene>/reward.pt
score_dt: null            # idc irl score: seconds per frame step (null: data.dt of the scene named in the file path)
# warm start of the learner by imitation [P]: DAgger of a tracking controller on the replaced GOED experts' recorded
# tracks (GOED-replay, train split), after round 0's measurement (the untrained baseline) and before round 1;
# idc.algos.irl.bc, docs/DEVIATIONS.md
bc_rounds: 4              # DAgger rounds (0 = off): round 0 rolls out the teacher, later the student
bc_frames: 6000           # decisions per DAgger round (2 scenes x irl.goed_envs envs)
bc_epochs: 30             # passes over all labels so far after each DAgger round
bc_lr: 1.0e-3             # Adam lr of the warm start
bc_log_std: -2.302585092994046  # actor log sigma after the warm start, log 0.1 (null: keep init_log_std): the learner's
                          # velocity noise is 0.15 m/s per axis instead of 0.45
bc_hold_rounds: 0         # rounds 1 ... bc_hold_rounds update the critic only
# step 3, the reward update's estimator and its learner sample B_pi (docs/DEVIATIONS.md)
estimator: conditional    # [P] conditional: one-step MaxEnt with GCL's importance-sampled partition function and a learned
                          # sampling policy (idc.algos.irl.conditional) | maxent: the linear surrogate of MODEL.md §8.4 |
                          # logistic: its discriminator form (idc.algos.irl.maxent). docs/DEVIATIONS.md
env_every: 20             # conditional: rounds between env phases (the learner's forward RL on R_theta, sampling, the GOED-loss
                          # monitor); round 0 and the last round always have one. maxent/logistic: every round
cond_samples: 32          # conditional: sampling-policy draws per expert transition (K)
sampler_init_std: 1.0     # conditional: the sampling policy q_phi starts at mean 0 with this std [m/s] per axis
sampler_min_std: 0.3      # ... and keeps its std in [min, max] [m/s]
sampler_max_std: 1.0   # conditional: upper bound of the sampling policy std [m/s]
sampler_lr: 1.0e-3        # ... Adam lr of its importance-weighted maximum-likelihood step
sampler_broad: 0.0        # ... fraction of the draws from the initial sampling policy (a defensive mixture)
replay: 1                 # rounds of learner states pooled into B_pi: 1 = this round's (§8.7) | n | 0 = every round so far (GCL)
replay_states: 0          # learner states kept per round in that pool (0 = all)
# issue 22: the reward's inputs and level (docs/DEVIATIONS.md)
memory: true              # [P] the reward reads sigma_{t+1} and the own velocity one expert step (0.4 s) earlier (layout
                          # social-26-mem-v2; the env's social term appends v - 0.4 s * dv/dt); false: the 24-column sigma (docs/DEVIATIONS.md)
anchor: 1.0               # conditional: weight of anchor * (mean expert logit g - reward_init_bias)^2, which fixes the constant
                          # the one-step MaxEnt likelihood leaves free (R of an average expert step stays near -0.12)
