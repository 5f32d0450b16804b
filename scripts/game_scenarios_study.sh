#!/usr/bin/env bash
# Every scenario SUMO ships in $SUMO_HOME/tools/game, driven by racer (issue 25, docs/results.md
# "SUMO's own scenarios, safely"): for each .sumocfg, SUMO alone (no car switched) and 30 % of its
# passenger type switched to each model, with --safety sumo and off, all from one copy of the
# scenario folder whose files are checked byte for byte after the runs (no file written outside
# --out). Writes OUT/runs.tsv (one line per run) and OUT/game_scenarios.md
# (scripts/game_scenarios_table.py).
#
# Usage: scripts/game_scenarios_study.sh OUT NAME=MODEL.json [NAME=MODEL.json ...]
#   OUT must not exist (FORCE=1 deletes it first; RESUME=1 continues in it, skipping finished runs).
#   SHARE (default 0.3), SEED (default 1), JOBS (runs at once, default 1), SCENARIOS="corridor ramp"
#   (default: every .sumocfg there). $RACER_SUMO or build/bin.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SUMO_BIN="${RACER_SUMO:-$ROOT/build/bin/racer-sumo}"
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
GAME="$SUMO_HOME/tools/game"
[ $# -ge 2 ] || { sed -n '2,12p' "$0"; exit 2; }
OUT=$1
shift
[ -x "$SUMO_BIN" ] || { echo "game_scenarios_study.sh: $SUMO_BIN not found (bash scripts/build.sh)" >&2; exit 2; }
[ -d "$GAME" ] || { echo "game_scenarios_study.sh: $GAME not found (apt-get install sumo-tools)" >&2; exit 2; }
declare -A MODELS
for spec in "$@"; do
  name=${spec%%=*} file=${spec#*=}
  [ "$name" != "$spec" ] && [ -s "$file" ] || { echo "game_scenarios_study.sh: '$spec' is not NAME=MODEL.json of an existing file" >&2; exit 2; }
  MODELS[$name]=$(cd "$(dirname "$file")" && pwd)/$(basename "$file")
done
if [ -e "$OUT" ]; then
  if [ "${FORCE:-0}" = 1 ]; then
    chmod -R u+w -- "$OUT" 2>/dev/null || true
    rm -rf -- "$OUT"
  elif [ "${RESUME:-0}" != 1 ]; then
    echo "game_scenarios_study.sh: $OUT exists; FORCE=1 redoes it, RESUME=1 continues it" >&2
    exit 1
  fi
fi
mkdir -p "$OUT/runs"
OUT="$(cd "$OUT" && pwd)"
SHARE=${SHARE:-0.3}
SEED=${SEED:-1}
JOBS=${JOBS:-1}

# The vType racer's cars are drawn from: each scenario's passenger cars (SUMO's default type where
# the scenario writes none; the taxis of the DRT scenarios, which have no other cars).
declare -A TYPE=(
  [A10KW]=veh_passenger [DRT]=drt_small [DRT2]=drt_small [DRT_demo]=drt_small [bs3Dosm]=passenger [bs3d]=passenger
  [corridor]=DEFAULT_VEHTYPE [cross]=passenger [cross_demo]=passenger [grid6]=DEFAULT_VEHTYPE [highway]=passenger
  [ramp]=passenger [square]=DEFAULT_VEHTYPE)

# One copy of the game folder, read-only, and the hash of every file in it.
if [ ! -d "$OUT/game" ]; then
  cp -r "$GAME" "$OUT/game"
  find "$OUT/game" -name __pycache__ -prune -exec rm -rf {} +
  chmod -R a-w "$OUT/game"
  (cd "$OUT/game" && find . -type f -print0 | sort -z | xargs -0 sha256sum) >"$OUT/game.sha256"
fi

# The runs: scenario, label, model name, safety. SUMO alone is a run with no car switched (the
# first model's file names the step, 0.1 s, so that every run of a scenario steps alike).
FIRST=$(printf '%s\n' "${!MODELS[@]}" | sort | head -1)
: >"$OUT/plan.tsv"
for cfg in "$OUT"/game/*.sumocfg; do
  sc=$(basename "$cfg" .sumocfg)
  [ -z "${SCENARIOS:-}" ] || [[ " $SCENARIOS " == *" $sc "* ]] || continue
  [ -n "${TYPE[$sc]:-}" ] || { echo "game_scenarios_study.sh: no passenger type known for $sc (add it to TYPE)" >&2; exit 2; }
  printf '%s\t%s\t%s\t%s\n' "$sc" alone "$FIRST" sumo >>"$OUT/plan.tsv"
  for name in $(printf '%s\n' "${!MODELS[@]}" | sort); do
    for safety in sumo off; do printf '%s\t%s_%s\t%s\t%s\n' "$sc" "$name" "$safety" "$name" "$safety" >>"$OUT/plan.tsv"; done
  done
done
TOTAL=$(wc -l <"$OUT/plan.tsv")

one_run() {  # scenario label model safety
  local sc=$1 label=$2 name=$3 safety=$4 dir="$OUT/runs/$1/$2" share=$SHARE
  [ -s "$dir/metrics.json" ] && return 0
  [ "$label" = alone ] && share=0
  mkdir -p "$(dirname "$dir")"
  local t0
  t0=$(date +%s.%N)
  if ! "$SUMO_BIN" run --sumocfg "$OUT/game/$sc.sumocfg" --share "$share" --from-type "${TYPE[$sc]}" --seed "$SEED" \
      --control "acc=${MODELS[$name]}" --safety "$safety" --out "$dir" --force >"$dir.log" 2>&1; then
    echo "game_scenarios_study.sh: $sc $label failed (see $dir.log)" >&2
    return 1
  fi
  printf '%s\t%s\t%.1f\n' "$sc" "$label" "$(echo "$(date +%s.%N) - $t0" | bc)" >>"$OUT/wall.tsv"
}
START=$(date +%s)
done_runs=0
failed=0
while IFS=$'\t' read -r sc label name safety; do
  while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n || failed=$((failed + 1)); done
  one_run "$sc" "$label" "$name" "$safety" &
  done_runs=$((done_runs + 1))
  el=$(($(date +%s) - START))
  printf '\r  %d / %d runs started, %d s, ETA %s s   ' "$done_runs" "$TOTAL" "$el" "$((el * (TOTAL - done_runs) / done_runs))" >&2
done <"$OUT/plan.tsv"
while [ "$(jobs -rp | wc -l)" -gt 0 ]; do wait -n || failed=$((failed + 1)); done
echo >&2

# The scenario folder, byte for byte.
if (cd "$OUT/game" && sha256sum --quiet -c "$OUT/game.sha256") && [ "$(cd "$OUT/game" && find . -type f | wc -l)" = "$(wc -l <"$OUT/game.sha256")" ]; then
  echo "scenario folder unchanged: $(wc -l <"$OUT/game.sha256") files" | tee "$OUT/game_check.txt"
else
  echo "game_scenarios_study.sh: the scenario folder changed during the runs" | tee "$OUT/game_check.txt" >&2
  failed=$((failed + 1))
fi
/usr/bin/python3 "$ROOT/scripts/game_scenarios_table.py" "$OUT" >"$OUT/game_scenarios.md"
echo "wrote $OUT/game_scenarios.md ($(($(date +%s) - START)) s)"
[ "$failed" = 0 ]
