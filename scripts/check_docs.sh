#!/usr/bin/env bash
# Runs the commands of the docs as written, so that every command they show keeps working.
#
# Usage: scripts/check_docs.sh [--all] [FILE.md ...]      (default: README.md docs/guide.md docs/python.md)
#
# Every fenced ```sh block of each file runs from the repository root, in order, in one bash per
# file (so a variable set in one block is there in the next), under `set -euo pipefail`; the first
# failing command fails the check, and its block and the end of its output are printed. A block may
# be marked on the line above it:
#   <!-- docs-check: needs-shared ... -->  or "needs ../shared": skipped (and said so) where
#                                          ../shared/data/real is absent
#   <!-- docs-check: long ... -->          run only with --all
#   <!-- docs-check: not run: WHY -->      never run (e.g. it opens a window); WHY is printed
# The blocks write under out/ and never replace an output, so with README.md among the files the
# check refuses to start when out/ exists: run it on a clean clone (CI does) or move out/ away.
# Another file (docs/guide.md, docs/python.md) writes to out/<its name>/, which must not exist, and reads the
# demo's out/demo/, which must. The files run in the order given; the first that fails ends the
# check. Logs go to $DOCS_LOG_DIR (default: a temporary folder). It also checks that
# docs/guide.md's list of test labels is CTest's.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
ALL=0
FILES=()
for a in "$@"; do
  case "$a" in
    --all) ALL=1 ;;
    -h|--help) sed -n '2,19p' "$0"; exit 0 ;;
    *) FILES+=("$a") ;;
  esac
done
[ ${#FILES[@]} -gt 0 ] || FILES=(README.md docs/guide.md docs/python.md)
PY=/usr/bin/python3

for doc in "${FILES[@]}"; do
  if [ "$(basename "$doc")" = README.md ]; then
    if [ -e out ]; then
      echo "check_docs.sh: $ROOT/out exists; the README's commands write there and never replace an output." >&2
      echo "check_docs.sh: run this on a clean clone, or move out/ away first." >&2
      exit 2
    fi
    readme_first=1
  else
    name=$(basename "$doc" .md)
    if [ -e "out/$name" ]; then
      echo "check_docs.sh: $ROOT/out/$name exists; $doc's commands write there. Move it away first." >&2
      exit 2
    fi
    if [ "${readme_first:-0}" != 1 ] && [ ! -d out/demo ]; then
      echo "check_docs.sh: $doc uses the demo's out/demo/: run README.md first (or bash scripts/demo.sh)." >&2
      exit 2
    fi
  fi
done
[ -x build/bin/racer-train ] || { echo "check_docs.sh: build/bin/racer-train not found (bash scripts/build.sh)" >&2; exit 2; }
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
HAVE_SHARED=0
[ -d ../shared/data/real ] && HAVE_SHARED=1
LOG_DIR="${DOCS_LOG_DIR:-$(mktemp -d)}"
mkdir -p "$LOG_DIR"

# The label list of docs/guide.md against CTest's.
if [ ! -f build/CTestTestfile.cmake ]; then
  echo "docs-check: skipped the test-label check: build/ has no CTest tests (built without RACER_BUILD_TESTS?)"
else
  want=$(ctest --test-dir build --print-labels 2>/dev/null | sed -n '/^All Labels:/,$p' | tail -n +2 | tr -d ' ' | LC_ALL=C sort | tr '\n' ' ')
  have=$($PY -c 'import re,sys; m=re.search(r"Test labels[^`]*`([^`]*)`", open("docs/guide.md").read()); print("\n".join(sorted(m.group(1).split())) if m else "")' | tr '\n' ' ')
  if [ -z "$have" ] || [ "$want" != "$have" ]; then
    echo "check_docs.sh: docs/guide.md's test labels are '$have', CTest's are '$want'" >&2
    exit 1
  fi
  echo "docs-check: docs/guide.md's test labels are CTest's: $want"
fi

# One script per file: each runnable block behind an echo naming it; the others reported.
for doc in "${FILES[@]}"; do
  [ -f "$doc" ] || { echo "check_docs.sh: $doc not found" >&2; exit 2; }
  script="$LOG_DIR/$(basename "$doc" .md).sh"
  $PY - "$doc" "$ALL" "$HAVE_SHARED" >"$script" <<'EOF'
import re, sys, shlex
doc, run_all, have_shared = sys.argv[1], sys.argv[2] == "1", sys.argv[3] == "1"
lines = open(doc, encoding="utf-8").read().split("\n")
print("set -euo pipefail")
mark, i, n = None, 0, 0
while i < len(lines):
    m = re.match(r"\s*<!--\s*docs-check:\s*(.*?)\s*-->\s*$", lines[i])
    if m:
        mark = m.group(1)
        i += 1
        continue
    if lines[i].strip() == "```sh":
        start = i + 1
        j = start
        while j < len(lines) and lines[j].strip() != "```":
            j += 1
        if j == len(lines):
            sys.exit(f"check_docs.sh: {doc}:{i + 1}: a ```sh block is never closed")
        body = "\n".join(lines[start:j])
        n += 1
        where = f"{doc}:{start} (block {n})"
        why = None
        # A mark is a list of tokens separated by ';', each starting with its kind.
        tokens = [t.strip() for t in mark.split(";")] if mark else []
        has = lambda *kinds: any(t == k or t.startswith(k + " ") or t.startswith(k + ":") for t in tokens for k in kinds)
        if has("not run"):
            why = mark
        elif has("needs-shared", "needs ../shared") and not have_shared:
            why = "needs ../shared/data/real, which is absent here"
        elif has("long") and not run_all:
            why = "long (" + mark + "); --all runs it"
        if why:
            print(f"echo {shlex.quote('docs-check: skipped ' + where + ': ' + why)}")
        else:
            print(f"echo {shlex.quote('docs-check: running ' + where)}")
            print("set -x")
            print(body)
            print("{ set +x; } 2>/dev/null")
        mark = None
        i = j + 1
        continue
    if lines[i].strip():
        mark = None  # a mark applies to the block right below it
    i += 1
EOF
  log="$LOG_DIR/$(basename "$doc" .md).log"
  start=$(date +%s)
  if bash "$script" >"$log" 2>&1; then
    grep '^docs-check: ' "$log" || true
    echo "docs-check: $doc: every block ran ($(( $(date +%s) - start )) s; log: $log)"
  else
    grep '^docs-check: ' "$log" >&2 || true
    echo "check_docs.sh: a command of $doc failed; the end of its output ($log):" >&2
    tail -n 40 "$log" >&2
    exit 1  # the files after it may need its outputs (the guide reads the demo's)
  fi
done
