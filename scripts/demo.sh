#!/usr/bin/env bash
# The README's main command: on a fresh Debian 12 machine, install the packages, build, and run the
# whole pipeline on the built-in data:
#   synth (virtual ACC test track) -> calibrate OVRV/IDM/Gipps/ACC (Ceres) -> train RACER (own autodiff)
#   -> evaluate both as closed-loop controllers -> drive RACER, OVRV and SUMO's ACC in a 10-car
#   SUMO platoon -> plots.
# Everything goes to OUT (default out/demo). An existing OUT is never overwritten: the script stops
# and says so, unless FORCE=1. SKIP_INSTALL=1 skips apt-get; EPOCHS=N caps training (default 200,
# early stopping usually ends it far sooner).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${OUT:-$ROOT/out/demo}"
EPOCHS="${EPOCHS:-200}"
PY=/usr/bin/python3  # Debian's python with python3-matplotlib, whatever python3 comes first on PATH

if [ -e "$OUT" ] && [ -n "$(ls -A "$OUT" 2>/dev/null)" ]; then
  if [ "${FORCE:-0}" != "1" ]; then
    echo "demo: $OUT already holds results; not overwriting them. Re-run with FORCE=1, or OUT=another/folder." >&2
    exit 1
  fi
  FORCE_FLAG=--force
else
  FORCE_FLAG=
fi

if [ "${SKIP_INSTALL:-0}" != "1" ]; then bash "$ROOT/scripts/install_deps.sh"; fi
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
bash "$ROOT/scripts/build.sh"
BIN="${BUILD_DIR:-$ROOT/build}/bin"
mkdir -p "$OUT"
step() { printf '\n=== %s\n' "$*"; }

step "1/6 built-in data: a virtual ACC test track (seed 0), minimum- and maximum-gap settings"
# The synth files are regenerated identically from the seed, so replacing them is harmless.
"$BIN/racer-train" synth --out "$OUT/data" --seed 0 --force
DATA="$OUT/data/synth_min_gap.csv"

step "2/6 physical models calibrated with Ceres (one-step and trajectory objectives)"
"$BIN/racer-train" calibrate "$DATA" --model all --save-dir "$OUT/models" --json "$OUT/calibrate.json" $FORCE_FLAG

step "3/6 RACER: LSTM + dense net trained with the rational-driving penalties (exact derivatives)"
"$BIN/racer-train" train "$DATA" --model racer --epochs "$EPOCHS" --seed 0 \
  --out "$OUT/models/racer.json" --json "$OUT/train_racer.json" $FORCE_FLAG

step "4/6 closed-loop evaluation on the test split (the model drives, reading its own history)"
for m in ovrv_trajectory racer; do
  "$BIN/racer-train" evaluate "$DATA" --model "$OUT/models/$m.json" \
    --trace "$OUT/eval_$m.csv" --json "$OUT/eval_$m.json" $FORCE_FLAG
done

step "5/6 SUMO: 10 followers behind a leader that brakes 4 m/s and recovers (the built-in dip)"
for m in racer ovrv_trajectory; do
  "$BIN/racer-sumo" platoon --model "$OUT/models/$m.json" --vehicles 10 --leader dip \
    --out "$OUT/platoon_$m" $FORCE_FLAG
done
"$BIN/racer-sumo" platoon --sumo-model ACC --vehicles 10 --leader dip --out "$OUT/platoon_sumo_acc" $FORCE_FLAG

step "6/6 plots"
if $PY -c "import matplotlib" 2>/dev/null; then
  for m in racer ovrv_trajectory sumo_acc; do $PY "$ROOT/scripts/plot_platoon.py" "$OUT/platoon_$m"; done
  $PY "$ROOT/scripts/plot_evaluate.py" "$OUT/eval_racer.csv" "$OUT/eval_ovrv_trajectory.csv" \
    --labels RACER OVRV --out "$OUT/eval.png"
else
  echo "demo: python3-matplotlib is missing for $PY; skipping the plots" >&2
fi

printf '\n=== done. Results in %s:\n' "$OUT"
printf '  calibrate.json, train_racer.json, eval_*.json   fits, training and closed-loop metrics\n'
printf '  models/*.json                                  model files (for evaluate and racer-sumo)\n'
printf '  platoon_*/metrics.json, platoon_*/platoon.png  SUMO platoon runs: collisions, gaps, amplification\n'
