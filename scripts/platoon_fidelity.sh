#!/usr/bin/env bash
# Fidelity to real platoons (docs/results.md, "Fidelity to real platoons"): for each OpenACC run,
# train one model per follower on its own link's training split (OVRV with the trajectory
# objective, RACER, racer-m, racer-mi; the learned ones with 3 seeds), then replay the run's test
# part in SUMO with `racer-sumo platoon --leader <the run's pair files> --models <one per
# follower>`: the real leader is replayed, the followers start from their measured states, and each
# follower's speed/spacing RMSE and measured vs simulated per-link amplification are reported.
#
#   scripts/platoon_fidelity.sh OUT [RUN ...]        RUN: an OpenACC run prefix, default dyn_p01_S dyn_p02_L
#
# Resumable: models and replays already in OUT are kept. Long (about 2 h on one core); runs under
# nice with one thread per training, JOBS (default 1) at a time. DATA (default ../shared/data/real/openacc_zalazone) holds the
# pair files; BIN the executables (default build/bin); TRAIN_ONLY=1 stops after training. The table
# goes to OUT/fidelity.md.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${1:?usage: platoon_fidelity.sh OUT [RUN ...]}"
shift
RUNS=("$@")
[ ${#RUNS[@]} -gt 0 ] || RUNS=(dyn_p01_S dyn_p02_L)
DATA="${DATA:-$ROOT/../shared/data/real/openacc_zalazone}"
BIN="${BIN:-${BUILD_DIR:-$ROOT/build}/bin}"
SEEDS="${SEEDS:-0 1 2}"
NICE="nice -n 10"
mkdir -p "$OUT"
[ -d "$DATA" ] || { echo "platoon_fidelity: no data at $DATA" >&2; exit 2; }

files_of() { ls "$DATA"/"$1"_pos*.csv | sort -V; }
# 1. The models, one per link: a job list (skipping what exists), run JOBS at a time.
jobs_file="$OUT/train_jobs.txt"
: >"$jobs_file"
for run in "${RUNS[@]}"; do
  mapfile -t files < <(files_of "$run")
  [ ${#files[@]} -ge 2 ] || { echo "platoon_fidelity: fewer than 2 files for $run in $DATA" >&2; exit 2; }
  for f in "${files[@]}"; do
    link="$(basename "$f" .csv)"
    dir="$OUT/models/$link"
    mkdir -p "$dir"
    [ -e "$dir/ovrv_trajectory.json" ] ||
      echo "$NICE '$BIN/racer-train' calibrate '$f' --model ovrv --objective trajectory --save-dir '$dir' >'$dir/calibrate.log' 2>&1" >>"$jobs_file"
    for model in racer racer-m racer-mi; do
      for seed in $SEEDS; do
        m="$dir/${model}_s$seed.json"
        [ -e "$m" ] && continue
        # Every learned model is kept as a controller (--select closed-loop: the epoch with the lowest
        # closed-loop validation spacing error), racer-m too: its default val-loss selection trains
        # about 4x the epochs, hours more for 30 models, for a one-step gain (docs/results.md).
        echo "$NICE '$BIN/racer-train' train '$f' --model $model --seed $seed --select closed-loop --threads 1 --out '$m' >'${m%.json}.log' 2>&1" >>"$jobs_file"
      done
    done
  done
done
echo "platoon_fidelity: $(wc -l <"$jobs_file") trainings to do on ${JOBS:-1} workers" >&2
xargs -P "${JOBS:-1}" -I{} -d '\n' sh -c '{}' <"$jobs_file"
[ "${TRAIN_ONLY:-0}" = 1 ] && exit 0
for run in "${RUNS[@]}"; do  # 2. the replays: one model per follower, the run's test part
  mapfile -t files < <(files_of "$run")
  leader="$(IFS=,; echo "${files[*]}")"
  replay() {  # name, comma-separated models
    local out="$OUT/replay/$run/$1" log="$OUT/replay/$run/$1.log"
    [ -e "$out/metrics.json" ] && return 0
    mkdir -p "$OUT/replay/$run"
    $NICE "$BIN/racer-sumo" platoon --leader "$leader" --models "$2" --split test --warmup 1 --out "$out" --force \
      >"$log" 2>&1 || { echo "platoon_fidelity: replay $run $1 failed, see $log" >&2; return 1; }
  }
  models_of() {  # the file of that name in each link's folder, in platoon order
    local list=()
    for f in "${files[@]}"; do list+=("$OUT/models/$(basename "$f" .csv)/$1"); done
    (IFS=,; echo "${list[*]}")
  }
  replay ovrv_trajectory "$(models_of ovrv_trajectory.json)"
  for model in racer racer-m racer-mi; do
    for seed in $SEEDS; do replay "${model}_s$seed" "$(models_of "${model}_s$seed.json")"; done
  done
done
/usr/bin/python3 "$ROOT/scripts/fidelity_table.py" "$OUT" >"$OUT/fidelity.md"
echo "platoon_fidelity: table in $OUT/fidelity.md" >&2
