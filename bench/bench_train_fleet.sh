#!/usr/bin/env bash
# Training at fleet size: `racer-train train` on 1, 2, 5 and 10 runs at once (the ten longest dynamic
# short-gap OpenACC runs of ../shared/data/real, 80/10/10 inside every file: about 44k train windows
# per epoch with all ten), next to the PyTorch reference's throughput per window on ONE file (it reads
# one file at a time), in one run so both see the same machine load. RACER, 2x64 LSTM, batch 64,
# window 10, 1 thread each (the reference in its fastest setting, ../shared/reference/epoch_time.sh:
# OpenBLAS, 1 BLAS thread). Epoch time = the median over the epochs of (train pass + validation
# loss), the reference's s_per_epoch; ours uses --select val-loss so no closed-loop score is in it.
# Peak RSS (/usr/bin/time %M) is of the whole process (reading every file, training, test metrics).
# What to read: us/window should stay flat from 1 to 10 files (epoch time linear in the windows),
# and the speed-up per window is reference us/window over ours.
#
# Usage: bench/bench_train_fleet.sh [--bin PATH/racer-train] [--epochs N] [--counts "1 2 5 10"]
#   defaults: $RACER_TRAIN or build/bin/racer-train; 3 epochs.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SHARED="${RACER_SHARED:-$(cd "$ROOT/.." && pwd)/shared}"
BIN="${RACER_TRAIN:-$ROOT/build/bin/racer-train}"
EPOCHS=3
COUNTS="1 2 5 10"
while [ $# -gt 0 ]; do
  case "$1" in
    --bin) BIN=$2; shift 2 ;;
    --epochs) EPOCHS=$2; shift 2 ;;
    --counts) COUNTS=$2; shift 2 ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    *) echo "bench_train_fleet.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
REF="$SHARED/reference/epoch_time.sh"
INDEX="$SHARED/data/real/index.csv"
if [ ! -f "$REF" ] || [ ! -f "$INDEX" ]; then
  echo "bench_train_fleet.sh: skipped: $SHARED/reference or $INDEX is absent (the reference and the real data live there)"
  exit 0
fi
if [ ! -x "$BIN" ]; then
  echo "bench_train_fleet.sh: no racer-train at $BIN (build it, or pass --bin / set RACER_TRAIN)" >&2
  exit 2
fi
if [ ! -x /usr/bin/time ]; then
  echo "bench_train_fleet.sh: needs /usr/bin/time for the peak RSS (apt-get install -y time)" >&2
  exit 2
fi

# The ten longest dynamic short-gap pair files, longest first (ties by name), as absolute paths.
mapfile -t FILES < <(/usr/bin/python3 - "$INDEX" <<'EOF'
import csv, os, sys
index = sys.argv[1]
rows = [(int(r["rows"]), r["file"]) for r in csv.DictReader(open(index))
        if r["dataset"] == "openacc_zalazone" and r["kind"] == "pair" and r["setting"] == "S"
        and os.path.basename(r["file"]).startswith("dyn_")]
rows.sort(key=lambda x: (-x[0], x[1]))
for _, f in rows[:10]:
    print(os.path.join(os.path.dirname(index), f))
EOF
)
for f in "${FILES[@]}"; do
  [ -f "$f" ] || { echo "bench_train_fleet.sh: skipped: data file $f is absent"; exit 0; }
done

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
field() { /usr/bin/python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))" "$@"; }

echo "RACER 2x64, batch 64, seq 10, 1 thread, $EPOCHS epochs; $(nproc) cores; load $(cut -d' ' -f1-3 /proc/loadavg)"
# The reference on the first (longest) file.
/usr/bin/time -f %M -o "$tmp/ref.rss" bash "$REF" "${FILES[0]}" racer 2 64 1 "$EPOCHS" >"$tmp/ref.json"
ref_s=$(field "$tmp/ref.json" "d['median_s_per_epoch']")
ref_n=$(field "$tmp/ref.json" "d['n_train']")
ref_mb=$(( $(cat "$tmp/ref.rss") / 1024 ))
printf '%-28s %6s %14s %10s %12s %8s\n' run files train_windows s/epoch us/window peak_MB
printf '%-28s %6d %14d %10.3f %12.1f %8d\n' "reference (PyTorch)" 1 "$ref_n" "$ref_s" \
  "$(/usr/bin/python3 -c "print($ref_s / $ref_n * 1e6)")" "$ref_mb"
first_us=""
for n in $COUNTS; do
  /usr/bin/time -f %M -o "$tmp/ours.rss" "$BIN" train "${FILES[@]:0:$n}" --model racer --layers 2 --hidden 64 \
    --seq 10 --batch 64 --threads 1 --epochs "$EPOCHS" --patience 1000 --select val-loss --out "$tmp/m.json" \
    --force --json "$tmp/ours.json" >/dev/null 2>"$tmp/ours.err" || { cat "$tmp/ours.err" >&2; exit 1; }
  s=$(field "$tmp/ours.json" "d['training']['s_per_epoch']")
  w=$(field "$tmp/ours.json" "d['training']['windows']['train']")
  us=$(/usr/bin/python3 -c "print($s / $w * 1e6)")
  [ -n "$first_us" ] || first_us=$us
  printf '%-28s %6d %14d %10.3f %12.1f %8d\n' "racer-train" "$n" "$w" "$s" "$us" "$(( $(cat "$tmp/ours.rss") / 1024 ))"
  last_us=$us
done
/usr/bin/python3 -c "
ref = $ref_s / $ref_n * 1e6
print('us/window, %s files over 1 file: %.2f (1.00 = epoch time exactly linear in the windows)' % ('${COUNTS##* }', $last_us / $first_us))
print('speed-up per window over the reference on one file: %.2fx (1 file), %.2fx (%s files)' % (ref / $first_us, ref / $last_us, '${COUNTS##* }'))
print('load at the end: ' + open('/proc/loadavg').read().split(' ', 3)[0:3].__str__())"
