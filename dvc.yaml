# The idc pipeline (docs/PIPELINE.md). `dvc repro` runs what changed; a second `dvc repro` runs nothing.
#
# * cmd: the CLI, as `python -m idc ...` so that the code run is the code of this checkout (run from the
#   activated venv, or with .venv/bin first on PATH). `${profile}` comes from params.yaml (quick | default |
#   paper): `dvc exp run -S profile=paper`. fetch and goed take no profile (no profile changes them).
# * deps: the stage's inputs, and its code: the static import closure of its idc/stages/ module (every idc
#   module it can import), less the plumbing that cannot change a result (CLI, tracking, errors, package
#   __init__ files, idc/launch: where work runs). tests/test_dvc_pipeline.py recomputes the closure.
# * params: the conf/ files and keys the stage reads, as `python -m idc.stages.dvc_params` derives them from
#   idc/stages/dvc_params.py STAGE_READS (the config keys each stage reads) and the files Hydra composes for
#   its command: a file at a section the stage reads is a whole-file param, of the others (conf/config.yaml,
#   the profile) the keys it reads, and `defaults` (the group choices). Of conf/profile/${profile}.yaml each
#   stage names only its own keys (irl: irl, RL: algo and rl, eval: eval), so an eval-only change reruns eval
#   alone; every profile has each of these keys (a missing key is an error). A launcher (local | ray) is not
#   a param: every launcher gives the same results. tests/test_dvc_params.py checks this list and edits
#   every key of every param file, in every profile, to see that exactly the stages that read it go stale.
# * outs: what the stage computes; paths depend on the config alone. Large binary outputs are cached. Every
#   out is content-stable: the same config and inputs give the same bytes (no timings, dates, paths or git
#   commit in them), so a committed dvc.lock matches a fresh `make demo`. What is not content is written
#   beside them and not declared: run.json (MLflow run id, git commit, timings), timings.csv / timing_*.csv,
#   config.yaml (the whole resolved config, paths included) and the resume checkpoints. Each stage folder's
#   manifest.json lists the content files of the run that wrote it (docs/RESUME.md): `idc eval`, run here,
#   refuses a policy beside another run's files.
# * metrics: headline.json, a few figures per stage for `dvc metrics show`; the rest are in metrics.json.
# MLflow: each stage's run is tagged with its DVC stage (DVC_STAGE), e.g. `rl@idc_sran`.
stages:
  fetch:
    cmd: python -m idc data fetch
    deps:
      - idc/data/eth_ucy.sha256
      - idc/config.py
      - idc/config_rules.py
      - idc/data/ethucy.py
      - idc/data/fetch.py
      - idc/data/tracks.py
      - idc/io.py
      - idc/stages/fetch.py
    params:
      - conf/data/default.yaml:
          - source
    outs:
      - data/raw/eth_ucy:
          cache: false
          persist: true

  goed:
    cmd: python -m idc goed build
    deps:
      - data/raw/eth_ucy
      - idc/config.py
      - idc/config_rules.py
      - idc/data/ethucy.py
      - idc/data/fetch.py
      - idc/data/goed.py
      - idc/data/tracks.py
      - idc/envs/observation.py
      - idc/io.py
      - idc/sim/scene.py
      - idc/stages/fetch.py
      - idc/stages/goed.py
    params:
      - conf/goed/default.yaml:
      - conf/data/default.yaml:
          - dt
    outs:
      - data/goed/goed.parquet
      - data/goed/fig_goed_frame.png:
          cache: false
      - data/goed/summary.json:
          cache: false
      - data/goed/manifest.json:    # the unit's file list (idc/io.py): readers refuse a mixed folder
          cache: false
    metrics:
      - data/goed/headline.json:
          cache: false

  irl:
    cmd: python -m idc irl train scene=eth profile=${profile}
    deps:
      - data/goed/goed.parquet
      - data/raw/eth_ucy
      - idc/algos/irl/bc.py
      - idc/algos/irl/ciirl.py
      - idc/algos/irl/conditional.py
      - idc/algos/irl/envs.py
      - idc/algos/irl/eval.py
      - idc/algos/irl/expert.py
      - idc/algos/irl/forward_rl.py
      - idc/algos/irl/maxent.py
      - idc/algos/irl/reward_loss.py
      - idc/algos/irl/sampling.py
      - idc/algos/irl/workers.py
      - idc/algos/rl/actor_critic.py
      - idc/algos/rl/dagger.py
      - idc/algos/rl/rollout.py
      - idc/algos/rl/trainer.py
      - idc/checkpoint.py
      - idc/config.py
      - idc/config_rules.py
      - idc/data/ethucy.py
      - idc/data/fetch.py
      - idc/data/goed.py
      - idc/data/tracks.py
      - idc/envs/nav_core.py
      - idc/envs/nav_env.py
      - idc/envs/observation.py
      - idc/envs/replay.py
      - idc/envs/rewards.py
      - idc/envs/task.py
      - idc/eval/conditions.py
      - idc/eval/fairness.py
      - idc/io.py
      - idc/models/policy.py
      - idc/models/reward_net.py
      - idc/params.py
      - idc/report/plots.py
      - idc/resume.py
      - idc/shipped.py
      - idc/sim/crowd/base.py
      - idc/sim/crowd/random_walk.py
      - idc/sim/crowd/social_force.py
      - idc/sim/fmwr.py
      - idc/sim/motion.py
      - idc/sim/point_mass.py
      - idc/sim/scene.py
      - idc/stages/algo_params.py
      - idc/stages/fetch.py
      - idc/stages/goed.py
      - idc/stages/irl.py
      - idc/stages/sections.py
      - idc/stages/social_reward.py
    # The learner's reward, robot and A2C settings come from irl.* (idc/algos/irl/envs.py: learner_config),
    # so conf/reward and conf/algo are not params: a reward weight never reruns IRL. The GOED-replay envs
    # compose conf/scene/zara0*.yaml and conf/crowd/zara_replay.yaml (idc/stages/sections.py).
    params:
      - conf/config.yaml:
          - defaults
          - seed
      - conf/scene/eth.yaml:
      - conf/crowd/random_walk.yaml:
      - conf/robot/fmwr.yaml:
      - conf/env/default.yaml:
      - conf/irl/default.yaml:
      - conf/goed/default.yaml:
      - conf/data/default.yaml:
          - dt
      - conf/scene/zara01.yaml:
      - conf/crowd/zara_replay.yaml:
      - conf/scene/zara02.yaml:
      - conf/profile/${profile}.yaml:
          - irl
    outs:
      - outputs/irl/eth/reward.pt
      - outputs/irl/eth/curves.csv:
          cache: false
      - outputs/irl/eth/fig_reward_loss.png:
          cache: false
      - outputs/irl/eth/metrics.json:
          cache: false
      - outputs/irl/eth/manifest.json:
          cache: false
    metrics:
      - outputs/irl/eth/headline.json:
          cache: false

  rl:
    # One stage per variant: rl@idc_sran, rl@idc, rl@adm_rl, trained with the labelled-deviation recipe
    # (conf/algo/ppo_fast.yaml: PPO, social-force training crowd, DAgger warm start; docs/DEVIATIONS.md) whose
    # runs conf/eval/default.yaml evaluates. The paper-literal A2C runs: `idc rl train` / `algo=adm` by hand.
    foreach:
      idc_sran:               # IDC-SRAN: torque policy with R_f
        algo: ppo_fast
        robot: fmwr
        args: reward.force=true
      idc:                    # the paper's "IDC" ablation: no R_f
        algo: ppo_fast
        robot: fmwr
        args: reward.force=false
      adm_rl:                 # ADM-RL: point mass, velocity actions (conf/algo/adm_fast.yaml selects the robot)
        algo: adm_fast
        robot: point_mass
        args: reward.force=true
    do:
      cmd: python -m idc rl train algo=${item.algo} ${item.args} profile=${profile}
      deps:
        - outputs/irl/eth/reward.pt
        - idc/algos/rl/actor_critic.py
        - idc/algos/rl/dagger.py
        - idc/algos/rl/rollout.py
        - idc/algos/rl/trainer.py
        - idc/checkpoint.py
        - idc/config.py
        - idc/config_rules.py
        - idc/controllers/goal_pd.py
        - idc/controllers/sf_robot.py
        - idc/data/ethucy.py
        - idc/data/fetch.py
        - idc/data/goed.py
        - idc/data/tracks.py
        - idc/envs/multi.py
        - idc/envs/nav_core.py
        - idc/envs/nav_env.py
        - idc/envs/observation.py
        - idc/envs/replay.py
        - idc/envs/rewards.py
        - idc/envs/task.py
        - idc/eval/conditions.py
        - idc/eval/fairness.py
        - idc/io.py
        - idc/models/policy.py
        - idc/models/reward_net.py
        - idc/params.py
        - idc/report/plots.py
        - idc/resume.py
        - idc/shipped.py
        - idc/sim/crowd/base.py
        - idc/sim/crowd/random_walk.py
        - idc/sim/crowd/social_force.py
        - idc/sim/fmwr.py
        - idc/sim/motion.py
        - idc/sim/point_mass.py
        - idc/sim/scene.py
        - idc/stages/algo_params.py
        - idc/stages/rl.py
        - idc/stages/rl_setup.py
        - idc/stages/sections.py
        - idc/stages/social_reward.py
      # The DAgger teacher reads sim.kp/kv/v_pref; env.train_scenes composes conf/scene/corridor.yaml. Of the
      # profile, algo and rl only: an eval-only change (eval.repeats) never retrains a policy.
      params:
        - conf/config.yaml:
            - defaults
            - seed
            - rl
            - sim.kp
            - sim.kv
            - sim.v_pref
        - conf/scene/eth.yaml:
        - conf/crowd/random_walk.yaml:
        - conf/crowd/social_force.yaml:
        - conf/robot/fmwr.yaml:
        - conf/robot/${item.robot}.yaml:
        - conf/env/default.yaml:
        - conf/reward/default.yaml:
        - conf/algo/a2c.yaml:
        - conf/algo/ppo.yaml:
        - conf/algo/ppo_fast.yaml:
        - conf/algo/${item.algo}.yaml:
        - conf/scene/corridor.yaml:
        - conf/profile/${profile}.yaml:
            - algo
            - rl
      outs:
        - outputs/rl/${key}-eth-social_force-ppo-fast/policy.pt
        - outputs/rl/${key}-eth-social_force-ppo-fast/curves.csv:
            cache: false
        - outputs/rl/${key}-eth-social_force-ppo-fast/fig_losses.png:
            cache: false
        - outputs/rl/${key}-eth-social_force-ppo-fast/fig_tar.png:
            cache: false
        - outputs/rl/${key}-eth-social_force-ppo-fast/metrics.json:
            cache: false
        - outputs/rl/${key}-eth-social_force-ppo-fast/manifest.json:
            cache: false
      metrics:
        - outputs/rl/${key}-eth-social_force-ppo-fast/headline.json:
            cache: false

  eval:
    cmd: python -m idc eval profile=${profile}
    deps:
      - outputs/rl/idc_sran-eth-social_force-ppo-fast/policy.pt
      - outputs/rl/idc-eth-social_force-ppo-fast/policy.pt
      - outputs/rl/adm_rl-eth-social_force-ppo-fast/policy.pt
      - idc/checkpoint.py
      - idc/config.py
      - idc/config_rules.py
      - idc/controllers/goal_pd.py
      - idc/controllers/oracle.py
      - idc/controllers/orca.py
      - idc/controllers/sf_robot.py
      - idc/data/ethucy.py
      - idc/data/fetch.py
      - idc/data/goed.py
      - idc/data/tracks.py
      - idc/envs/nav_core.py
      - idc/envs/nav_env.py
      - idc/envs/observation.py
      - idc/envs/replay.py
      - idc/envs/rewards.py
      - idc/envs/task.py
      - idc/eval/conditions.py
      - idc/eval/fairness.py
      - idc/eval/oracle.py
      - idc/eval/parallel.py
      - idc/eval/policies.py
      - idc/eval/runner.py
      - idc/io.py
      - idc/models/policy.py
      - idc/params.py
      - idc/report/figures.py
      - idc/report/metrics.py
      - idc/report/plots.py
      - idc/report/tables.py
      - idc/shipped.py
      - idc/sim/crowd/base.py
      - idc/sim/crowd/random_walk.py
      - idc/sim/crowd/social_force.py
      - idc/sim/fmwr.py
      - idc/sim/motion.py
      - idc/sim/point_mass.py
      - idc/sim/scene.py
      - idc/stages/evaluate.py
      - idc/stages/sections.py
    # Learned policies carry their own env settings; the scripted baselines read sim.kp/kv/v_pref; the replay
    # condition reads data.dt and goed.box_pad; the cells compose the eval.scenes and the crowds of
    # idc/stages/sections.py eval_sections.
    # The outs are the results without the computation times (those differ between two runs of the same
    # config; they are in timing_*.csv and table.md). table.md, the per-scene folders (figures, GIFs,
    # per-scene tables) and config.yaml are reports: written on every run, not tracked by DVC.
    params:
      - conf/config.yaml:
          - defaults
          - seed
          - sim.kp
          - sim.kv
          - sim.v_pref
      - conf/scene/eth.yaml:
      - conf/crowd/random_walk.yaml:
      - conf/robot/fmwr.yaml:
      - conf/env/default.yaml:
      - conf/goed/default.yaml:
          - box_pad
      - conf/data/default.yaml:
          - dt
      - conf/eval/default.yaml:
      - conf/crowd/social_force.yaml:
      - conf/crowd/zara_replay.yaml:
      - conf/scene/corridor.yaml:
      - conf/profile/${profile}.yaml:
          - eval
    outs:
      - outputs/eval/fairness.csv:
          cache: false
      - outputs/eval/episodes.csv:
          cache: false
      - outputs/eval/summary.csv:
          cache: false
      - outputs/eval/paired.csv:
          cache: false
      - outputs/eval/metrics.json:
          cache: false
      - outputs/eval/manifest.json:
          cache: false
    metrics:
      - outputs/eval/headline.json:
          cache: false

# `dvc plots show` (and `dvc plots diff` between experiments): the learning curves and the figures.
plots:
  - irl_reward_loss:          # Fig. 5: the normalised reward loss on GOED-replay and on the TE, per round
      x: round
      y:
        outputs/irl/eth/curves.csv: [loss_goed, loss_te]
  - rl_tar:                   # Fig. 9: total average reward per iteration, the three variants overlaid
      x: iteration
      y:
        outputs/rl/idc_sran-eth-social_force-ppo-fast/curves.csv: tar
        outputs/rl/idc-eth-social_force-ppo-fast/curves.csv: tar
        outputs/rl/adm_rl-eth-social_force-ppo-fast/curves.csv: tar
  - rl_losses:                # Fig. 8: policy loss per iteration
      x: iteration
      y:
        outputs/rl/idc_sran-eth-social_force-ppo-fast/curves.csv: loss_policy
        outputs/rl/idc-eth-social_force-ppo-fast/curves.csv: loss_policy
        outputs/rl/adm_rl-eth-social_force-ppo-fast/curves.csv: loss_policy
  - data/goed/fig_goed_frame.png
  - outputs/irl/eth/fig_reward_loss.png
  - outputs/rl/idc_sran-eth-social_force-ppo-fast/fig_tar.png
  - outputs/eval/fig_acc_bars.png
  - outputs/eval/reactive/eth/fig_trajectories.png
  - outputs/eval/reactive/corridor/fig_trajectories.png
