# The R_f ablation (MODEL.md §6): every seed trained with the force term on and off, then one paired
# evaluation of every run's policy. Only reward.force differs between the arms; the training recipe is the
# rest of the command line (e.g. experiment=..., algo=...).
defaults:
  - default
  - _self_
arms:                  # <name>-force_on-s<seed> and <name>-force_off-s<seed>
  - name: force_on
    overrides: ["reward.force=true"]
  - name: force_off
    overrides: ["reward.force=false"]
seeds: [0, 1, 2]       # three seeds per arm
eval: true             # paired evaluation of the arms' policies (paired.md, paired.csv)
