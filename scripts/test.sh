#!/usr/bin/env bash
# The README's test command: installs the Debian packages, builds, and runs the whole test suite
# (unit tests, gradient checks, real-SUMO integration tests) with CTest.
# Set SKIP_INSTALL=1 to skip apt-get on a machine that already has the packages.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ "${SKIP_INSTALL:-0}" != "1" ]; then bash "$ROOT/scripts/install_deps.sh"; fi
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
bash "$ROOT/scripts/build.sh"
ctest --test-dir "${BUILD_DIR:-$ROOT/build}" --output-on-failure -j "${JOBS:-$(nproc)}" --timeout 600
