#!/usr/bin/env bash
# Study 2 of docs/REPRODUCTION.md: the ablations preset, 8 methods x 3 seeds x 100k env steps.
set -euo pipefail
scenaug study --preset ablations --out studies/ablations-100k --jobs 2 \
    --suite-interval 100000 --set train.eval_interval=5000
scenaug report studies/ablations-100k --out studies/ablations-100k/report
# Each variant against SR and against SAug (the headline's pooled unseen suites):
for v in saug_p025 saug_p075 saug_m2 saug_m4 saug_mixed sr_goalcap; do
    scenaug report studies/ablations-100k --out "studies/ablations-100k/vs-sr/$v" --compare "$v,sac_sr" --no-trajectories
done
for v in saug_p025 saug_p075 saug_m2 saug_m4 saug_mixed; do
    scenaug report studies/ablations-100k --out "studies/ablations-100k/vs-saug/$v" --compare "$v,sac_saug" --no-trajectories
done
