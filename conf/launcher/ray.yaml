# Parallel work on a Ray cluster (pip install 'idc[ray]'; docs/RAY.md): eval chunks and training seeds are
# Ray tasks. Results are identical to launcher=local.
name: ray
ray:
  address: null        # null: start a local Ray cluster in this process | "<head>:6379" | auto
  num_cpus: null       # local cluster only: CPUs it offers (null: all available cores)
  cpus_per_task: 1.0   # CPUs reserved per work unit (one eval chunk or one training seed)
  log_to_driver: false # true: forward the workers' output to this terminal
