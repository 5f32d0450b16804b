#!/usr/bin/env bash
# Side-by-side epoch time and peak memory of `racer-train train` and the PyTorch reference
# (../shared/reference/epoch_time.sh, its fastest setting: OpenBLAS, 1 BLAS thread), RACER with
# batch 64 and window 10 on the same CSV, at 2x64 and 5x64, in one run so both see the same machine
# load. Both numbers are the median over the epochs of (train pass + validation loss), the
# reference's s_per_epoch. The reference is timed with 1 and 2 torch threads and its faster one is
# the yardstick; ours with 1 and 2 threads, the speedup is reference-fastest / ours-2-threads.
# Peak RSS (/usr/bin/time %M) is of the whole process (ours: reading, training, test metrics, saving;
# the reference: python + torch + its run).
#
# Usage: bench/bench_train.sh [--bin PATH/racer-train] [--data CSV] [--epochs N] [--sizes "2 5"]
#   defaults: $RACER_TRAIN or build/bin/racer-train; the BMW i3 S file of ../shared/data/real; 8.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SHARED="${RACER_SHARED:-$(cd "$ROOT/.." && pwd)/shared}"
BIN="${RACER_TRAIN:-$ROOT/build/bin/racer-train}"
DATA="$SHARED/data/real/openacc_zalazone/dyn_p01_S_pos2_BMW_I3.csv"
EPOCHS=8
SIZES="2 5"
while [ $# -gt 0 ]; do
  case "$1" in
    --bin) BIN=$2; shift 2 ;;
    --data) DATA=$2; shift 2 ;;
    --epochs) EPOCHS=$2; shift 2 ;;
    --sizes) SIZES=$2; shift 2 ;;
    -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
    *) echo "bench_train.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
REF="$SHARED/reference/epoch_time.sh"
if [ ! -d "$SHARED" ] || [ ! -f "$REF" ]; then
  echo "bench_train.sh: skipped: $SHARED/reference is absent (the reference and the real data live there)"
  exit 0
fi
if [ ! -f "$DATA" ]; then
  echo "bench_train.sh: skipped: data file $DATA is absent"
  exit 0
fi
if [ ! -x "$BIN" ]; then
  echo "bench_train.sh: no racer-train at $BIN (build it, or pass --bin / set RACER_TRAIN)" >&2
  exit 2
fi
if [ ! -x /usr/bin/time ]; then
  echo "bench_train.sh: needs /usr/bin/time for the peak RSS (apt-get install -y time)" >&2
  exit 2
fi

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
field() { /usr/bin/python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))" "$@"; }

# ref L THREADS -> "s_per_epoch rss_kb"
ref() {
  /usr/bin/time -f %M -o "$tmp/ref.rss" bash "$REF" "$DATA" racer "$1" 64 "$2" "$EPOCHS" >"$tmp/ref.json"
  # epoch_time.sh's python children are waited for, so %M covers the largest of them.
  echo "$(field "$tmp/ref.json" "d['median_s_per_epoch']") $(cat "$tmp/ref.rss")"
}
# ours L THREADS -> "s_per_epoch rss_kb"
ours() {
  /usr/bin/time -f %M -o "$tmp/ours.rss" "$BIN" train "$DATA" --model racer --layers "$1" --hidden 64 --seq 10 \
    --batch 64 --threads "$2" --epochs "$EPOCHS" --patience 1000 --out "$tmp/m.json" --force \
    --json "$tmp/ours.json" >/dev/null 2>"$tmp/ours.err" || { cat "$tmp/ours.err" >&2; exit 1; }
  echo "$(field "$tmp/ours.json" "d['training']['s_per_epoch']") $(cat "$tmp/ours.rss")"
}

echo "RACER, batch 64, seq 10, $EPOCHS epochs, $(basename "$DATA"); $(nproc) cores; load $(cut -d' ' -f1-3 /proc/loadavg)"
printf '%-6s %-22s %10s %10s\n' size run s/epoch peak_MB
for L in $SIZES; do
  read -r r1 m1 < <(ref "$L" 1)
  read -r r2 m2 < <(ref "$L" 2)
  read -r o1 n1 < <(ours "$L" 1)
  read -r o2 n2 < <(ours "$L" 2)
  for row in "reference 1 thread|$r1|$m1" "reference 2 threads|$r2|$m2" "racer-train 1 thread|$o1|$n1" \
             "racer-train 2 threads|$o2|$n2"; do
    IFS='|' read -r name s kb <<<"$row"
    printf '%-6s %-22s %10.4f %10.0f\n' "${L}x64" "$name" "$s" "$((kb / 1024))"
  done
  /usr/bin/python3 -c "
r=min($r1,$r2); o=$o2
print('%-6s speedup vs reference fastest (%.4f s/epoch): %.2fx with 2 threads, %.2fx with 1 thread' % ('${L}x64', r, r/o, r/$o1))"
done
