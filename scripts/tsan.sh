#!/usr/bin/env bash
# ThreadSanitizer on the code that runs threads: builds build-tsan/ (or $BUILD_DIR) with
# -DRACER_TSAN=ON and runs the tests that exercise it. Any report fails the run, and is printed.
#   test_common   WorkerPool and AsyncWorker themselves (all of test_common: a second)
#   test_runtime  NetModel's calls from two threads at once and its own worker pool (set_threads(2))
#   test_train    the trainer's mini-batch split over 2 threads: determinism, resume, rollout and
#                 stream losses (thread_local tapes, per-part gradients)
#   test_sumo     every SUMO test: the controller's state advance on its AsyncWorker beside the
#                 simulation step, libsumo in-process, racer-sumo run/sweep as subprocesses
# Only what those four executables need is built (not racer-train, the benchmarks or the other
# tests), at -O1 with line tables only (-g1): the stage is part of .ci/run and kept short.
# Extra arguments go to the CMake configure step (e.g. -DCMAKE_CXX_COMPILER_LAUNCHER=ccache).
# libsumo, Ceres and libstdc++'s compiled part are not instrumented, so TSan cannot see a race inside
# them; racer calls libsumo from the simulation's thread only (the background job runs the model).
# No report is suppressed.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD_DIR="${BUILD_DIR:-$ROOT/build-tsan}"
JOBS="${JOBS:-$(nproc)}"
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"

# The tests outside the SUMO suite that run threads, by name. Each must still exist: a renamed test
# would otherwise drop out of this stage without a word.
THREADED_TESTS=(
  'NetForward\.ConcurrentCallsAgreeWithSerial'
  'NetFp32\.EachVehicleIsIndependentOfItsBatchAndOfTheThreadCount'
  'Trainer\.SameSeedSameWeightsOtherSeedOtherWeights'
  'Trainer\.FloatTrainingIsDeterministicAndTracksDouble'
  'Trainer\.ResumeRacerWithTwoThreadsIsBitForBit'
  'RolloutTraining\..*'
  'StreamTraining\..*'
)

start=$(date +%s)
cmake -S "$ROOT" -B "$BUILD_DIR" -DRACER_TSAN=ON -DRACER_WERROR=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG" -DRACER_BUILD_BENCH=OFF -DRACER_NATIVE=OFF "$@"
cmake --build "$BUILD_DIR" --target test_common test_runtime test_train test_sumo -j "$JOBS"
echo "tsan.sh: build took $(( $(date +%s) - start )) s"

start=$(date +%s)
for t in "${THREADED_TESTS[@]}"; do
  n=$(ctest --test-dir "$BUILD_DIR" -N -R "^$t\$" | sed -n 's/^Total Tests: //p')
  if [ "${n:-0}" = 0 ]; then
    echo "tsan.sh: no test matches '$t' (renamed? update THREADED_TESTS in scripts/tsan.sh)" >&2
    exit 1
  fi
done
# Reports go to files (one per process), so that one from a subprocess (racer-sumo) whose output a
# test keeps to itself is seen too; halt_on_error makes the process fail at the first.
REPORTS="$BUILD_DIR/tsan-reports"
rm -rf "$REPORTS"
mkdir -p "$REPORTS"
export TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1:log_path=$REPORTS/report"
status=0
regex="^($(IFS='|'; echo "${THREADED_TESTS[*]}"))\$"
ctest --test-dir "$BUILD_DIR" --output-on-failure -j "$JOBS" --timeout 900 -R "$regex" || status=1
ctest --test-dir "$BUILD_DIR" --output-on-failure -j "$JOBS" --timeout 900 -L '^(common|sumo)$' || status=1
if [ -n "$(ls -A "$REPORTS")" ]; then
  for f in "$REPORTS"/*; do
    echo "tsan.sh: ThreadSanitizer report $f:" >&2
    cat "$f" >&2
  done
  status=1
fi
echo "tsan.sh: tests took $(( $(date +%s) - start )) s"
exit "$status"
