// Reading speed of the trajectory readers on a real 10 Hz file (5492 rows), with full validation
// and the kinematic swap check. Skips with a message when ../shared is absent.
#include <benchmark/benchmark.h>

#include <filesystem>
#include <iostream>

#include "data/readers.h"

#ifndef RACER_SHARED_DATA
#define RACER_SHARED_DATA ""
#endif

static void BM_ReadPairCsv(benchmark::State& state) {
  const std::filesystem::path path =
      std::filesystem::path(RACER_SHARED_DATA) / "openacc_zalazone/dyn_p01_S_pos2_BMW_I3.csv";
  if (!std::filesystem::exists(path)) {
    state.SkipWithError("real data absent (../shared/data/real); nothing to measure");
    return;
  }
  for (auto _ : state) {
    racer::Trajectory t = racer::read_trajectory(path);
    benchmark::DoNotOptimize(t.s.data());
  }
  state.counters["rows"] = 5492;
}
BENCHMARK(BM_ReadPairCsv)->Unit(benchmark::kMillisecond);

BENCHMARK_MAIN();
