#!/usr/bin/env bash
# Installs every Debian 12 package racer needs to build, test, run SUMO studies and plot.
# Needs root (runs apt-get through sudo when not root). Safe to run again.
set -euo pipefail
PACKAGES=(
  build-essential cmake pkg-config git
  libeigen3-dev libceres-dev libcli11-dev nlohmann-json3-dev libpugixml-dev zlib1g-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  sumo sumo-tools
  xvfb
  python3 python3-matplotlib python3-numpy
  # `import racer` (python/, docs/python.md): the extension's headers and its pytest suite.
  python3-dev pybind11-dev python3-pytest python3-pandas
  # The fuzz stage of .ci/run: libFuzzer needs clang, and Debian 12 ships its runtime (with the
  # sanitizers' clang runtimes) in a package that clang only suggests.
  clang libclang-rt-14-dev
)
# The PyTorch reference the training benchmarks run as their yardstick (bench/bench_train.sh,
# bench/bench_train_fleet.sh; ../shared/reference/README.md): only with WITH_REFERENCE=1, since the
# reference lives outside the repository and neither CI nor the tests need it.
if [ "${WITH_REFERENCE:-0}" = 1 ]; then
  PACKAGES+=(python3-torch python3-pandas python3-scipy libopenblas0-pthread time)
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
# A missing package list (fresh machine image) makes apt-get install fail: update first.
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${PACKAGES[@]}"
