#!/usr/bin/env bash
# Fidelity of a catalogue's fleet to a real platoon it never saw (issue 24, docs/results.md "The
# catalogue"): the AstaZero run RUN (default asta_p8) is replayed in SUMO with the real lead car and
# each follower driven by its own car's models from CATALOG (racer-train catalog's catalog.json):
# the car's ACC law, its OVRV, every seed of each learned kind, and the recommended model.
# `racer-sumo platoon --leader <the run's pair files> --models <one per follower> --split all`:
# the followers start from their measured states (1 s warm-up) and every row of the run is
# replayed, since RUN must be a held-out test run of every follower's car (checked). The table goes
# to OUT/fidelity.md (scripts/fidelity_table.py), next to the ZalaZone ones of platoon_fidelity.sh.
#
#   scripts/fleet_fidelity.sh CATALOG OUT [RUN]
#
# Resumable: replays already in OUT are kept. DATA (default ../shared/data/real/openacc_astazero)
# holds the run's pair files; BIN the executables (default build/bin).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
[ $# -ge 2 ] || { sed -n '2,16p' "$0"; exit 2; }
CATALOG=$1
OUT=$2
RUN=${3:-asta_p8}
DATA="${DATA:-$ROOT/../shared/data/real/openacc_astazero}"
BIN="${BIN:-${BUILD_DIR:-$ROOT/build}/bin}"
if [ ! -d "$DATA" ]; then
  echo "fleet_fidelity.sh: skipped: $DATA is absent (the OpenACC data lives outside the project)"
  exit 0
fi
[ -s "$CATALOG" ] || { echo "fleet_fidelity.sh: $CATALOG not found (racer-train catalog writes it)" >&2; exit 2; }
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
mapfile -t files < <(ls "$DATA/${RUN}"_pos*.csv | sort -V)
[ ${#files[@]} -ge 2 ] || { echo "fleet_fidelity.sh: fewer than 2 pair files for $RUN in $DATA" >&2; exit 2; }
mkdir -p "$OUT/replay/$RUN"
leader="$(IFS=,; echo "${files[*]}")"

# name<TAB>model,model,... one line per replay, from the catalogue (every follower's car must hold
# RUN out, and have the model).
/usr/bin/python3 - "$CATALOG" "$RUN" "${files[@]}" >"$OUT/replays.tsv" <<'EOF'
import json, os, re, sys
catalog_path, run, files = sys.argv[1], sys.argv[2], sys.argv[3:]
cat = json.load(open(catalog_path))
base = os.path.dirname(os.path.abspath(catalog_path))
cars = {c["id"]: c for c in cat["cars"]}
entries = []
for f in files:
    m = re.search(r"_pos\d+_(car\d+)\.csv$", f)
    cid = "asta_" + m.group(1) if m else None
    if cid not in cars:
        sys.exit(f"fleet_fidelity.sh: {catalog_path} has no car {cid} for {f}")
    c = cars[cid]
    if run not in c["runs"]["test"]:
        sys.exit(f"fleet_fidelity.sh: {run} is not a held-out run of {cid} (its test runs: {c['runs']['test']})")
    entries.append(c)
def path(rel):
    return os.path.join(base, rel)
replays = {"acc_trajectory": [path(c["physics"]["acc"]["file"]) for c in entries],
           "ovrv_trajectory": [path(c["physics"]["ovrv"]["file"]) for c in entries],
           "recommended": [path(c["recommended"]["file"]) for c in entries]}
kinds = sorted({m["kind"] for c in entries for m in c["models"]})
for kind in kinds:
    seeds = sorted({m["seed"] for c in entries for m in c["models"] if m["kind"] == kind})
    for s in seeds:
        files_ = []
        for c in entries:
            hit = [m for m in c["models"] if m["kind"] == kind and m["seed"] == s]
            if not hit:
                sys.exit(f"fleet_fidelity.sh: {c['id']} has no {kind} seed {s}")
            files_.append(path(hit[0]["file"]))
        replays[f"{kind}_s{s}"] = files_
for name, models in replays.items():
    print(name + "\t" + ",".join(models))
EOF

while IFS=$'\t' read -r name models; do
  out="$OUT/replay/$RUN/$name"
  [ -e "$out/metrics.json" ] && continue
  "$BIN/racer-sumo" platoon --leader "$leader" --models "$models" --split all --warmup 1 --out "$out" --force \
    >"$out.log" 2>&1 || { echo "fleet_fidelity.sh: replay $name failed, see $out.log" >&2; exit 1; }
  echo "fleet_fidelity.sh: $name replayed" >&2
done <"$OUT/replays.tsv"
/usr/bin/python3 "$ROOT/scripts/fidelity_table.py" "$OUT" >"$OUT/fidelity.md"
echo "fleet_fidelity.sh: table in $OUT/fidelity.md" >&2
