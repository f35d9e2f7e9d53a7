#!/usr/bin/env bash
# `cpgjax paper` at full size on a GPU machine, timed, as benchmarks/results/paper_<gpu>.json
# rows {"machine", "backend", "chosen", "wall_s", "per_experiment", "batches"} (per_experiment:
# each experiment's own time after its batch trained; batches: the shared training batches).
# From the repository root, after benchmarks/gpu.sh or warp.sh installed the wheels into
# /tmp/site:
#   OUT=out TAG=auto bash benchmarks/paper_gpu.sh --backend auto
#   OUT=out TAG=warp bash benchmarks/paper_gpu.sh --backend mjx --mjx-impl warp
# Knobs: OUT, PYTHON, TAG (names the files), T_PAPER (default 560 s).
set -u
PY=${PYTHON:-python3}
OUT=${OUT:-./gpu_out}
TAG=${TAG:-auto}
mkdir -p "$OUT"
export PYTHONPATH=/tmp/site:$PWD MUJOCO_GL=disabled PYTHONUNBUFFERED=1 CPGJAX_CACHE=/tmp/cpgjax_cache
export WARP_CACHE_PATH=/tmp/warp_cache XLA_PYTHON_CLIENT_MEM_FRACTION=0.5
t0=$(date +%s)
timeout --signal=INT --kill-after=15 "${T_PAPER:-560}" "$PY" -m cpgjax paper --no-video \
  --no-checkpoints --out "/tmp/paper_$TAG" "$@" > "$OUT/paper_$TAG.log" 2>&1
rc=$?
wall=$(($(date +%s) - t0))
"$PY" - "$OUT" "$TAG" "$rc" "$wall" "$@" <<'PY'
import json, subprocess, sys
out, tag, rc, wall, args = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5:]
try:
    s = json.load(open(f"/tmp/paper_{tag}/summary.json"))
except OSError:
    s = {}
try:
    gpu = subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"],
                         capture_output=True, text=True).stdout.strip()
except OSError:
    gpu = "no GPU"
chosen, per = {}, {}
for name, e in s.items():
    if name.startswith("_"):
        continue
    per[name] = round(e["wall_s"], 1)
    r = e.get("result", {})
    found = []
    def walk(x):
        if isinstance(x, dict):
            if "backend" in x and "learner" in x and x["backend"] != "auto":
                found.append(x["backend"])
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)
    walk(r)
    chosen[name] = sorted(set(found))
import os
batches = [{k: b.get(k) for k in ("task", "learner", "backend", "runs", "rollouts_per_trial",
                                   "train_wall_s", "wall_s")} for b in s.get("_batches") or []]
row = {"machine": f"{gpu}, {os.cpu_count()} CPU cores", "args": args, "exit": rc,
       "backend": args[args.index("--backend") + 1] if "--backend" in args else "auto",
       "chosen": chosen, "wall_s": wall, "per_experiment": per, "batches": batches,
       "complete": rc == 0}
json.dump(row, open(f"{out}/paper_{tag}.json", "w"), indent=1)
print(json.dumps(row))
PY
tail -n 3 "$OUT/paper_$TAG.log"
