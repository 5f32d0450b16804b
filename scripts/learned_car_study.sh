#!/usr/bin/env bash
# The learned car per car (issue 23, docs/results.md "The learned car per car"): for every group of
# the ACC-law study (scripts/acc_law_study.sh: each OpenACC ZalaZone car x gap setting with >= 4
# runs, AstaZero cars 2-5 both ways), train the learned kinds on the group's training runs, judge
# them and the group's ACC law on its held-out runs with the same `evaluate`, and drive each as 10
# followers behind the real lead of the group's first held-out run in SUMO with `--safety off`.
# Writes OUT/learned_cars.md and OUT/learned_cars.json (scripts/learned_car_table.py).
#
# Same groups and hold-out rule as the ACC-law study (its groups.tsv); training picks its own
# validation rows (the last 10 % of every training run). One seed (0), default settings.
#
# Usage: scripts/learned_car_study.sh ACC_STUDY OUT
#   ACC_STUDY: a finished scripts/acc_law_study.sh folder (its groups.tsv and each group's
#   models/acc_trajectory.json, the ACC law every learned kind is compared with).
#   OUT must not exist (FORCE=1 deletes it first; RESUME=1 continues in it, skipping what is there).
#   KINDS="racer-phys racer-s" (default) are the kinds trained; JOBS=N groups at once (default 1).
#   $RACER_TRAIN / $RACER_SUMO or build/bin; the data is ../shared/data/real ($RACER_SHARED/data/real).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DATA="${RACER_SHARED:-$(cd "$ROOT/.." && pwd)/shared}/data/real"
BIN="${RACER_TRAIN:-$ROOT/build/bin/racer-train}"
SUMO_BIN="${RACER_SUMO:-$ROOT/build/bin/racer-sumo}"
[ $# -eq 2 ] || { sed -n '2,19p' "$0"; exit 2; }
ACC=$1
OUT=$2
if [ ! -d "$DATA/openacc_zalazone" ]; then
  echo "learned_car_study.sh: skipped: $DATA is absent (the OpenACC data lives outside the project)"
  exit 0
fi
[ -s "$ACC/groups.tsv" ] || { echo "learned_car_study.sh: $ACC/groups.tsv not found (run scripts/acc_law_study.sh first)" >&2; exit 2; }
for b in "$BIN" "$SUMO_BIN"; do [ -x "$b" ] || { echo "learned_car_study.sh: $b not found (bash scripts/build.sh)" >&2; exit 2; }; done
if [ -e "$OUT" ]; then
  if [ "${FORCE:-0}" = 1 ]; then
    rm -rf -- "$OUT"
  elif [ "${RESUME:-0}" != 1 ]; then
    echo "learned_car_study.sh: $OUT exists; FORCE=1 redoes it, RESUME=1 continues it" >&2
    exit 1
  fi
fi
mkdir -p "$OUT/groups"
OUT="$(cd "$OUT" && pwd)"
ACC="$(cd "$ACC" && pwd)"
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
KINDS="${KINDS:-racer-phys racer-s}"
START=$(date +%s)

# One model of a group: held-out evaluation and the 10-car platoon behind the first held-out run's lead.
judge() {  # group_dir name model_file lead_file test_files...
  local g=$1 name=$2 model=$3 lead=$4
  shift 4
  if [ ! -s "$g/eval_$name.json" ]; then
    "$BIN" evaluate "$@" --test-files "$@" --model "$model" --json "$g/eval_$name.json" >"$g/eval_$name.log" 2>&1 ||
      { echo "learned_car_study.sh: $g: evaluate $name failed (see $g/eval_$name.log)" >&2; return 1; }
  fi
  if [ ! -s "$g/platoon_$name/metrics.json" ]; then
    "$SUMO_BIN" platoon --model "$model" --vehicles 10 --leader "$lead" --safety off --out "$g/platoon_$name" --force \
      >"$g/platoon_$name.log" 2>&1 ||
      { echo "learned_car_study.sh: $g: platoon $name failed (see $g/platoon_$name.log)" >&2; return 1; }
  fi
}

run_group() {  # id car setting train_files test_files (comma lists, relative to $DATA)
  local id=$1 train=$4 test=$5 g="$OUT/groups/$1"
  mkdir -p "$g"
  local files=() tests=() f kind
  IFS=, read -ra tr <<<"$train"
  IFS=, read -ra te <<<"$test"
  for f in "${tr[@]}" "${te[@]}"; do files+=("$DATA/$f"); done
  for f in "${te[@]}"; do tests+=("$DATA/$f"); done
  local t0=$SECONDS
  judge "$g" acc "$ACC/groups/$id/models/acc_trajectory.json" "${tests[0]}" "${tests[@]}" || return 1
  for kind in $KINDS; do
    if [ ! -s "$g/$kind.json" ]; then
      "$BIN" train "${files[@]}" --test-files "${tests[@]}" --model "$kind" --out "$g/$kind.json" --force \
        >"$g/train_$kind.log" 2>&1 ||
        { echo "learned_car_study.sh: $id: train $kind failed (see $g/train_$kind.log)" >&2; return 1; }
    fi
    if [ ! -s "$g/certify_$kind.json" ]; then
      # certify exits 3 (refuted) or 4 (unknown) with its verdict written: a result, not a failure.
      local rc=0
      "$BIN" certify "$g/$kind.json" --json "$g/certify_$kind.json" >"$g/certify_$kind.log" 2>&1 || rc=$?
      if [ "$rc" -ne 0 ] && { [ "$rc" -ne 3 ] && [ "$rc" -ne 4 ] || [ ! -s "$g/certify_$kind.json" ]; }; then
        echo "learned_car_study.sh: $id: certify $kind failed (exit $rc, see $g/certify_$kind.log)" >&2
        return 1
      fi
    fi
    judge "$g" "$kind" "$g/$kind.json" "${tests[0]}" "${tests[@]}" || return 1
  done
  echo "learned_car_study.sh: $id done ($((SECONDS - t0)) s)" >&2
}
export -f run_group judge
export OUT DATA BIN SUMO_BIN ACC KINDS

echo "learned_car_study.sh: $(wc -l <"$ACC/groups.tsv") groups, kinds $KINDS, ${JOBS:-1} at a time" >&2
tr '\t' '\n' <"$ACC/groups.tsv" | xargs -d '\n' -n 5 -P "${JOBS:-1}" bash -c 'run_group "$@"' _
/usr/bin/python3 "$ROOT/scripts/learned_car_table.py" "$OUT" "$ACC" $KINDS
END=$(date +%s)
echo "wall time $((END - START)) s for this invocation ($(date -u +%FT%TZ)), JOBS=${JOBS:-1}" >>"$OUT/time.txt"
echo "learned_car_study.sh: wrote $OUT/learned_cars.md and $OUT/learned_cars.json ($((END - START)) s)"
