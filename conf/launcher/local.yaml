# Parallel work on this machine: eval chunks over a process pool (eval.workers), training seeds one after
# the other (idc rl sweep). No extra dependency.
name: local
ray:
  address: null
  num_cpus: null
  cpus_per_task: 1.0
  log_to_driver: false
