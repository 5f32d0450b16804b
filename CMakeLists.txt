cmake_minimum_required(VERSION 3.22)
project(racer VERSION 0.1.0 LANGUAGES CXX)

# racer: learn rational car-following models of ACC vehicles, certify them and drive them in SUMO.
# The pipeline is the architecture: data -> models -> calibrate/train -> eval -> runtime -> sumo_cf.
# Each stage is its own library so CMake enforces the dependency directions of docs/DESIGN.md.

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# All executables (racer-train, racer-sumo, tests, benchmarks) land in build/bin so scripts and the
# README can name them without knowing the source layout.
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(RACER_WERROR "Treat warnings as errors" OFF)
option(RACER_SANITIZE "Build with AddressSanitizer and UBSan" OFF)
option(RACER_TSAN "Build with ThreadSanitizer" OFF)
option(RACER_BUILD_TESTS "Build the GoogleTest suite" ON)
option(RACER_BUILD_BENCH "Build the benchmarks" ON)
option(RACER_WITH_SUMO "Build sumo_cf (needs Debian's sumo package)" ON)
option(RACER_BUILD_PYTHON "Build the Python module (import racer; skipped without pybind11)" ON)
# The trainer's float matrix products are the whole cost of an epoch; AVX2/AVX-512 roughly double
# their throughput over the x86-64 baseline. Project-wide on purpose: Eigen's alignment and packet
# sizes follow the instruction set, so mixing flags between our targets would break its ABI.
# Turn off to build binaries that run on other machines.
option(RACER_NATIVE "Compile for this machine's CPU (-march=native)" ON)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Ceres REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)

# Warnings for our own targets only (Eigen and Ceres headers are SYSTEM includes).
add_library(racer_warnings INTERFACE)
target_compile_options(racer_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor
  # GCC 12 reports -Wrestrict false positives inside libstdc++ for "literal" + std::string at -O2
  # (GCC bug 105329); it flags correct code, so it is off rather than worked around everywhere.
  -Wno-restrict)
if(RACER_WERROR)
  target_compile_options(racer_warnings INTERFACE -Werror)
endif()
if(RACER_NATIVE)
  # -ffp-contract=off: with FMA available GCC would otherwise fuse a*b+c in plain C++ code, and the
  # synthetic data (bit-identical from a seed on every machine) and the determinism tests depend on
  # exactly rounded operations. Eigen's kernels use FMA intrinsics explicitly and keep their speed.
  add_compile_options(-march=native -ffp-contract=off)
  # GCC 12's own AVX-512 intrinsics (avxintrin.h: `__m256d __Y = __Y;`) trip -Wmaybe-uninitialized
  # when Eigen's packet code inlines them (GCC bug 105593, fixed in 13); it is not our code.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
    target_compile_options(racer_warnings INTERFACE -Wno-maybe-uninitialized)
  endif()
endif()
if(RACER_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
# ThreadSanitizer, for the code that runs threads (the worker pool, AsyncWorker, the trainer's split
# batches, the SUMO controller's background state advance); scripts/tsan.sh builds and runs those
# tests. TSan excludes ASan. Only racer's code is instrumented (not libsumo, Ceres or libstdc++'s
# compiled part).
if(RACER_TSAN)
  if(RACER_SANITIZE)
    message(FATAL_ERROR "RACER_TSAN and RACER_SANITIZE cannot be combined (TSan and ASan exclude each other)")
  endif()
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()

add_subdirectory(trainer)
if(RACER_WITH_SUMO)
  find_package(SUMO CONFIG REQUIRED)
  if(EXISTS ${PROJECT_SOURCE_DIR}/sumo_cf/CMakeLists.txt)
    add_subdirectory(sumo_cf)
  endif()
endif()

if(RACER_BUILD_TESTS)
  find_package(GTest REQUIRED)
  enable_testing()
  add_subdirectory(tests)
endif()
# After tests/ (its pytest suite needs enable_testing()); it links the trainer's libraries.
if(RACER_BUILD_PYTHON)
  add_subdirectory(python)
endif()
if(RACER_BUILD_BENCH)
  find_package(benchmark QUIET)
  add_subdirectory(bench)
endif()
# libFuzzer targets for the model-file loader and the CSV readers: only with clang (configure a
# separate build with -DCMAKE_CXX_COMPILER=clang++); with GCC the folder adds nothing.
if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_subdirectory(fuzz)
endif()
