# idc rl sweep: one `idc rl train` run per (arm, seed) (run name <name>-s<seed>, or <name>-<arm>-s<seed> with
# arms), on launcher=local (one after the other) or launcher=ray (in parallel); summary, rliable aggregates and
# figures in outputs/rl/sweep-<name>/.
seeds: [0, 1, 2, 3]    # one training run per seed (and arm)
name: null             # null: the run name the config gives `idc rl train` (e.g. idc_sran-eth-random_walk)
arms: null             # null: one arm, the composed config; else [{name: on, overrides: ["reward.force=true"]}, ...]
bootstrap_reps: 2000   # stratified bootstrap resamples of the 95% CIs of the IQMs over seeds (rliable)
bootstrap_seed: 0      # seed of those resamples: the same numbers run to run
eval: false            # after training: one paired `idc eval` of every run's policy; paired.md, paired.csv
