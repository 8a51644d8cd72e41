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
