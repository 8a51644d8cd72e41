# @package _global_
# The small default profile: the whole pipeline end to end in minutes on a laptop.
profile_name: default  # the profile's name (run records, MLflow params)
algo:                  # RL (idc rl train): a few minutes per variant
  max_iterations: 60
rl:                    # warm start of algo=ppo_fast / adm_fast: 4 DAgger rounds of 15k decisions (paper: 8 x 40k)
  bc_frames: 15000
  bc_rounds: 4
irl:                   # IRL (idc irl train): a few minutes
  rounds: 40
  rl_iterations: 2
eval:                  # evaluation (idc eval): 20 paired episodes per policy and scene
  repeats: 20
