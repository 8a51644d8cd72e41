# @package _global_
# The small default profile: the whole pipeline end to end in minutes on a laptop.
profile_name: default
algo:                  # RL (idc rl train): a few minutes per variant
  max_iterations: 60
rl:
  resume: false
  run_name: null
  target_completion: null
  init_policy: null
  bc_frames: 0
  bc_epochs: 20
  constant_social: null
  collector: single
  eval_seed: 4242
irl:                   # IRL (idc irl train): a few minutes
  rounds: 40
  rl_iterations: 2
eval:                  # evaluation (idc eval): 20 paired episodes per policy and scene
  repeats: 20
