# idc rl sweep: one `idc rl train` run per seed (run name <name>-s<seed>), on launcher=local (one after the
# other) or launcher=ray (in parallel); summary in outputs/rl/sweep-<name>/summary.csv.
seeds: [0, 1, 2, 3]    # one training run per seed
name: null             # null: the run name the config gives `idc rl train` (e.g. idc_sran-eth-random_walk)
