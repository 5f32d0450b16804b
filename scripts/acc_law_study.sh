#!/usr/bin/env bash
# The ACC law per car (issue 23, docs/results.md "The ACC law per car"): for every OpenACC ZalaZone
# car x gap setting (S/L) with >= 4 runs and for AstaZero cars 2-5, calibrate OVRV (accel and
# trajectory objectives) and the ACC law (trajectory) on the group's training runs together (one
# calibrate call over several files), judge them on held-out whole runs (--test-files), and write
# OUT/acc_law.md and OUT/acc_law.json (scripts/acc_law_table.py).
#
# Hold-out rule, fixed before any result was seen:
#   ZalaZone: a run is index.csv's `run` (dynamic_partN / handling_partN; all pieces of a run, its
#     _segK files, go together). Runs are ordered dynamic first, then handling, each by N. The last
#     run is the test run; groups with >= 10 runs hold out their last two. Every other run trains.
#   AstaZero: car K has one file per run (p7, p8): train on p7 and test on p8, and the reverse.
#
# Usage: scripts/acc_law_study.sh OUT
#   OUT must not exist (FORCE=1 deletes it first; RESUME=1 continues in it, skipping the groups whose
#   calibrate outputs are there). JOBS=N runs N groups at once (default 1; each calibrate uses one
#   core). $RACER_TRAIN or build/bin/racer-train; the data is ../shared/data/real ($RACER_SHARED/data/real).
# Per group OUT/groups/<id>/: ovrv.json, acc.json (calibrate --json), models/*.json, acc_vtype.add.xml
# (the ACC fit as a SUMO vType), *.log; OUT/time.txt: the wall time.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DATA="${RACER_SHARED:-$(cd "$ROOT/.." && pwd)/shared}/data/real"
BIN="${RACER_TRAIN:-$ROOT/build/bin/racer-train}"
[ $# -eq 1 ] || { sed -n '2,21p' "$0"; exit 2; }
OUT=$1
if [ ! -d "$DATA/openacc_zalazone" ] || [ ! -f "$DATA/index.csv" ]; then
  echo "acc_law_study.sh: skipped: $DATA is absent (the OpenACC data lives outside the project)"
  exit 0
fi
[ -x "$BIN" ] || { echo "acc_law_study.sh: $BIN not found (bash scripts/build.sh)" >&2; exit 2; }
if [ -e "$OUT" ]; then
  if [ "${FORCE:-0}" = 1 ]; then
    rm -rf -- "$OUT"
  elif [ "${RESUME:-0}" != 1 ]; then
    echo "acc_law_study.sh: $OUT exists; FORCE=1 redoes it, RESUME=1 continues it" >&2
    exit 1
  fi
fi
mkdir -p "$OUT/groups"
OUT="$(cd "$OUT" && pwd)"
START=$(date +%s)

run_group() {  # id car setting train_files test_files (comma lists, relative to $DATA)
  local id=$1 train=$4 test=$5 g="$OUT/groups/$1"
  mkdir -p "$g/models"
  local files=() tests=() f
  IFS=, read -ra tr <<<"$train"
  IFS=, read -ra te <<<"$test"
  for f in "${tr[@]}" "${te[@]}"; do files+=("$DATA/$f"); done
  for f in "${te[@]}"; do tests+=("$DATA/$f"); done
  local t0=$SECONDS
  if [ ! -s "$g/ovrv.json" ]; then
    "$BIN" calibrate "${files[@]}" --test-files "${tests[@]}" --model ovrv --objective both \
      --save-dir "$g/models" --force --json "$g/ovrv.json" >"$g/ovrv.log" 2>&1 ||
      { echo "acc_law_study.sh: $id: ovrv calibrate failed (see $g/ovrv.log)" >&2; return 1; }
  fi
  if [ ! -s "$g/acc.json" ]; then
    "$BIN" calibrate "${files[@]}" --test-files "${tests[@]}" --model acc --objective trajectory \
      --save-dir "$g/models" --sumo-vtypes "$g/acc_vtype.add.xml" --force --json "$g/acc.json" >"$g/acc.log" 2>&1 ||
      { echo "acc_law_study.sh: $id: acc calibrate failed (see $g/acc.log)" >&2; return 1; }
  fi
  echo "acc_law_study.sh: $id done ($((SECONDS - t0)) s)" >&2
}
export -f run_group
export OUT DATA BIN

/usr/bin/python3 "$ROOT/scripts/acc_law_table.py" groups "$DATA" >"$OUT/groups.tsv"
echo "acc_law_study.sh: $(wc -l <"$OUT/groups.tsv") groups, ${JOBS:-1} at a time" >&2
# One group per line; xargs runs JOBS of them at once and fails if any failed.
tr '\t' '\n' <"$OUT/groups.tsv" | xargs -d '\n' -n 5 -P "${JOBS:-1}" bash -c 'run_group "$@"' _
/usr/bin/python3 "$ROOT/scripts/acc_law_table.py" table "$OUT" "$DATA"
END=$(date +%s)
echo "wall time $((END - START)) s for this invocation ($(date -u +%FT%TZ)), JOBS=${JOBS:-1}" >>"$OUT/time.txt"
echo "acc_law_study.sh: wrote $OUT/acc_law.md and $OUT/acc_law.json ($((END - START)) s)"
