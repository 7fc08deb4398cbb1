#!/bin/bash
# The issue-11 evidence study: sac_sr and sac_saug x seeds 0-4 x 300k env steps, packed as
# two `scenaug train --seeds 5` processes (what `scenaug study` packs), code at commit 7e44db7.
cd /work/studies/sr-saug-300k
for m in sac_sr sac_saug; do
  if [ -f runs/$m/checkpoint.pt ]; then resume="--resume runs/$m"; else resume="--run-dir runs --run-id $m"; fi
  nohup /work/wt-studyrun/.venv/bin/scenaug train --config $m --seeds 5 --seed 0 --steps 300000 \
    --set train.eval_interval=10000 $resume > $m.log 2> $m.err &
  echo $! > $m.pid
done
