#!/usr/bin/env bash
# Configures and builds racer (Release, warnings as errors) into build/ (or $BUILD_DIR).
# Extra arguments go to the CMake configure step, e.g. -DRACER_SANITIZE=ON.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD_DIR="${BUILD_DIR:-$ROOT/build}"
JOBS="${JOBS:-$(nproc)}"
cmake -S "$ROOT" -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release -DRACER_WERROR=ON "$@"
cmake --build "$BUILD_DIR" -j "$JOBS"
