#!/usr/bin/env bash
# The README's results: every table and figure of its "Results" section, from the shipped models
# (models/MANIFEST.json). Each evaluation writes to its own folder under outputs/readme/, which holds no trained
# policy, so `idc eval` uses the shipped copies in models/ (one notice line each). Run from the repository root
# after `idc data fetch`, on an otherwise idle machine (the decision times are measured):
#
#   bash tools/readme_results.sh            # the three evaluations, then the figures copied to docs/figures/
#   bash tools/readme_results.sh ablation   # the R_s ablation: trains its "off" arm first (about 10 min)
#
# Every command below is also quoted in README.md next to its table.
set -euo pipefail
IDC=${IDC:-.venv/bin/idc}
PY=${PY:-.venv/bin/python}
OUT=outputs/readme
mkdir -p "$OUT"

if [ "${1:-}" = "ablation" ]; then
  # R_s ablation: the shipped IDC-SRAN recipe trained again without the learned social reward, and both
  # evaluated on the same paired episodes (reactive, blind, replay), then compared episode by episode.
  [ -f outputs/rl/idc_sran-nosocial/policy.pt ] || \
    $IDC rl train algo=ppo_fast profile=paper algo.max_iterations=80 reward.social=false rl.run_name=idc_sran-nosocial
  $IDC eval profile=paper paths.outputs=$OUT/ablation_rs --policies idc_sran,idc_sran_nosocial,social_force \
    +eval.policy_paths.idc_sran_nosocial=outputs/rl/idc_sran-nosocial/policy.pt \
    --conditions reactive,blind,replay eval.figures=false eval.gif=false eval.oracle=false
  $PY tools/paired_ablation.py $OUT/ablation_rs/eval/episodes.csv --on idc_sran --off idc_sran_nosocial \
    | tee $OUT/ablation_rs/paired_ablation.md
  exit 0
fi

# the main table: 100 paired episodes per policy and cell (the profile's), three conditions, with figures
$IDC eval profile=paper paths.outputs=$OUT/main --conditions reactive,blind,replay eval.gif=false
# eth as a replay scene, at its physical 0.667 s per frame step
$IDC eval profile=paper paths.outputs=$OUT/eth_replay --replay data/raw/eth_ucy/eth/biwi_eth.txt --repeats 10 \
  eval.figures=false eval.gif=false
# the density stress test (blind crowd, scene 1)
$IDC eval profile=paper paths.outputs=$OUT/density --conditions '' --density 5,10,15,25 --repeats 10 eval.gif=false

cp $OUT/main/eval/reactive/eth/fig_trajectories.png docs/figures/eth_trajectories.png
cp $OUT/main/eval/reactive/corridor/fig_trajectories.png docs/figures/corridor_trajectories.png
cp $OUT/main/eval/fig_acc_bars.png docs/figures/acc_bars.png
cp $OUT/main/eval/reactive/eth/fig_distances.png docs/figures/eth_distances.png
cp $OUT/density/eval/fig_density.png docs/figures/density_blind_eth.png
cp models/irl/eth/fig_reward_loss.png docs/figures/irl_reward_loss.png
cp models/rl/idc_sran-eth-social_force-ppo-fast/fig_tar.png docs/figures/rl_tar_idc_sran.png
echo "tables: $OUT/{main,eth_replay,density}/eval/table.md; figures copied to docs/figures/"
