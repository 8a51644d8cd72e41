# The idc pipeline. Each stage's cmd is the CLI; deps are its inputs and the code it runs; params are the conf/
# keys it reads; outs are what it writes (paths depend on the config alone). `dvc repro` reruns what changed.
# Run it from the activated venv (or with .venv/bin on PATH).
stages:
  fetch:
    cmd: idc data fetch
    deps:
      - idc/data/fetch.py
      - idc/data/eth_ucy.sha256
      - idc/stages/fetch.py
    params:
      - conf/data/default.yaml:
          - source
    outs:
      - data/raw/eth_ucy:
          cache: false
          persist: true

  goed:
    cmd: idc goed build
    deps:
      - data/raw/eth_ucy
      - idc/data/ethucy.py
      - idc/data/goed.py
      - idc/envs/observation.py
      - idc/envs/scene.py
      - idc/stages/goed.py
    params:
      - conf/goed/default.yaml:
          - scenes
          - min_frames
          - min_displacement
          - box_pad
          - val_fraction
          - seed
      - conf/data/default.yaml:
          - dt
    outs:
      - data/goed/goed.parquet
      - data/goed/fig_goed_frame.png:
          cache: false
      - data/goed/config.yaml:
          cache: false
    metrics:
      - data/goed/summary.json:
          cache: false

  irl:
    cmd: idc irl train scene=eth
    deps:
      - data/goed/goed.parquet
      - data/raw/eth_ucy
      - idc/algos/ciirl.py
      - idc/algos/irl_eval.py
      - idc/algos/maxent.py
      - idc/algos/reward_loss.py
      - idc/algos/rl.py
      - idc/models/reward_net.py
      - idc/models/policy.py
      - idc/envs
      - idc/stages/irl.py
    params:
      - conf/irl/default.yaml:
      - conf/goed/default.yaml:
    outs:
      - outputs/irl/eth/reward.pt
      - outputs/irl/eth/checkpoint.pt:
          cache: false
          persist: true
      - outputs/irl/eth/curves.csv:
          cache: false
      - outputs/irl/eth/fig_reward_loss.png:
          cache: false
      - outputs/irl/eth/config.yaml:
          cache: false
    metrics:
      - outputs/irl/eth/metrics.json:
          cache: false

  rl:
    foreach:
      idc_sran:
        args: ""
      idc:
        args: reward.force=false
      adm_rl:
        args: algo=adm
    do:
      cmd: idc rl train ${item.args}
      deps:
        - outputs/irl/eth/reward.pt
        - idc/algos/rl.py
        - idc/models/policy.py
        - idc/envs
        - idc/stages/rl.py
      params:
        - conf/algo/a2c.yaml:
        - conf/reward/default.yaml:
        - conf/env/default.yaml:
        - conf/robot/fmwr.yaml:
      outs:
        - outputs/rl/${key}-eth-random_walk/policy.pt
        - outputs/rl/${key}-eth-random_walk/checkpoint.pt:
            cache: false
            persist: true
        - outputs/rl/${key}-eth-random_walk/curves.csv:
            cache: false
        - outputs/rl/${key}-eth-random_walk/fig_losses.png:
            cache: false
        - outputs/rl/${key}-eth-random_walk/fig_tar.png:
            cache: false
      metrics:
        - outputs/rl/${key}-eth-random_walk/metrics.json:
            cache: false

  eval:
    cmd: idc eval
    deps:
      - outputs/rl/idc_sran-eth-random_walk/policy.pt
      - outputs/rl/idc-eth-random_walk/policy.pt
      - outputs/rl/adm_rl-eth-random_walk/policy.pt
      - idc/eval
      - idc/envs
      - idc/metrics.py
      - idc/stages/evaluate.py
    params:
      - conf/eval/default.yaml:
      - conf/scene/eth.yaml:
      - conf/scene/corridor.yaml:
      - conf/crowd/social_force.yaml:
    outs:
      - outputs/eval/eth:
          cache: false
      - outputs/eval/corridor:
          cache: false
      - outputs/eval/episodes.csv:
          cache: false
      - outputs/eval/summary.csv:
          cache: false
      - outputs/eval/table.md:
          cache: false
    metrics:
      - outputs/eval/metrics.json:
          cache: false
