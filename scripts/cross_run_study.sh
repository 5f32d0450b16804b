#!/usr/bin/env bash
# The cross-run table of docs/results.md ("One model per car from all its runs"): per car (BMW i3,
# Tesla Model X, Mercedes GLE 450, short gap), every dynamic OpenACC run but three trains, one
# validates whole (--val-files) and two are held out for test; every model, 5 seeds; then the table
# and the issue-16 checks (scripts/cross_run_table.py). About an hour on one core; a stopped run
# continues where it stopped (compare reuses the models it already wrote).
#
# Usage: scripts/cross_run_study.sh OUT_DIR [--models LIST] [--seeds LIST]
#   defaults: every model of the table, seeds 0,1,2,3,4; $RACER_TRAIN or build/bin/racer-train.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
D="${RACER_SHARED:-$(cd "$ROOT/.." && pwd)/shared}/data/real/openacc_zalazone"
BIN="${RACER_TRAIN:-$ROOT/build/bin/racer-train}"
MODELS=ovrv,nn,pinn,racer,racer-m,racer-mi,racer-phys
SEEDS=0,1,2,3,4
[ $# -ge 1 ] || { sed -n '2,9p' "$0"; exit 2; }
OUT=$1; shift
while [ $# -gt 0 ]; do
  case "$1" in
    --models) MODELS=$2; shift 2 ;;
    --seeds) SEEDS=$2; shift 2 ;;
    *) echo "cross_run_study.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
if [ ! -d "$D" ]; then
  echo "cross_run_study.sh: skipped: $D is absent (the OpenACC data lives outside the project)"
  exit 0
fi
mkdir -p "$OUT"
# car, its file glob, the two test runs, the validation run (the rule: the highest-numbered
# remaining short-gap run with >= 600 rows, fixed before any result was seen).
while read -r car glob t1 t2 val; do
  echo "cross_run_study.sh: $car" >&2
  "$BIN" compare "$D/$glob" --test-files "$D/$t1" "$D/$t2" --val-files "$D/$val" --models "$MODELS" \
    --seeds "$SEEDS" --threads 1 --out "$OUT/$car"
done <<'CARS'
bmw dyn_p*_S_pos*_BMW_I3.csv dyn_p23_S_pos5_BMW_I3.csv dyn_p26_S_pos2_BMW_I3.csv dyn_p21_S_pos5_BMW_I3.csv
tesla dyn_p*_S_pos*_TESLA_MODELX.csv dyn_p20_S_pos8_TESLA_MODELX.csv dyn_p21_S_pos8_TESLA_MODELX.csv dyn_p14_S_pos2_TESLA_MODELX.csv
merc dyn_p*_S_pos*_MERCEDES_GLE450.csv dyn_p22_S_pos6_MERCEDES_GLE450.csv dyn_p23_S_pos6_MERCEDES_GLE450.csv dyn_p21_S_pos6_MERCEDES_GLE450.csv
CARS
/usr/bin/python3 "$ROOT/scripts/cross_run_table.py" "$OUT/bmw" "$OUT/tesla" "$OUT/merc" --labels "BMW i3" "Tesla X" "Merc."
