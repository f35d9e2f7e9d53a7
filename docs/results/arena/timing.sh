#!/usr/bin/env bash
# Timing target of issue 11: one arena job (6 learners x 10 seeds) against 6 separate
# one-learner jobs of 10 seeds, each a fresh process, on the same machine, reduced to 10 trials
# of 10 s episodes. Also the two `cpgjax train` runs that exist today (enac with the paper's
# feature, power), as a check that an arena of one costs what `cpgjax train` costs.
# Usage: docs/results/arena/timing.sh TASK OUTDIR   (PY = the python to use)
set -euo pipefail
TASK=${1:-gallop}; OUT=${2:-/tmp/arena-timing}; PY=${PY:-python}
TRIALS=${TRIALS:-10}; SEEDS=${SEEDS:-10}
rm -rf "$OUT"; mkdir -p "$OUT"
t() { local name=$1; shift; local t0; t0=$(date +%s.%N); "$@" >"$OUT/$name.log" 2>&1;
      echo "$name $(echo "$(date +%s.%N) - $t0" | bc)" | tee -a "$OUT/times.txt"; }
t arena6_a $PY -m cpgjax arena "$TASK" --seeds "$SEEDS" --trials "$TRIALS" --out "$OUT/arena6_a" --json
for l in enac power cmaes openes snes pibb; do
  t "one_$l" $PY -m cpgjax arena "$TASK" --learners $l --seeds "$SEEDS" --trials "$TRIALS" --out "$OUT/one_$l" --json
done
t train_enac $PY -m cpgjax train "$TASK" --learner enac --feature paper --seeds "$SEEDS" --trials "$TRIALS" --no-video --no-figures --out "$OUT/train_enac" --json
t train_power $PY -m cpgjax train "$TASK" --learner power --seeds "$SEEDS" --trials "$TRIALS" --no-video --no-figures --out "$OUT/train_power" --json
t arena6_b $PY -m cpgjax arena "$TASK" --seeds "$SEEDS" --trials "$TRIALS" --out "$OUT/arena6_b" --json
