// Inference speed of the learned network (runtime/net_model.h): one acceleration_batch call for N
// vehicles, as the SUMO controller makes once per simulation step, at the 2x64 default and the
// paper's 5x64, sequence length 10, dense/merge 32 (the reference's layer sizes).
//   bench_runtime [--benchmark_filter=...]
// Reported per call, with vehicle evaluations per second as a counter. Random weights: speed does
// not depend on their values (no data-dependent branches), only on the sizes.
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "random_net.h"
#include "runtime/net_model.h"

namespace {

using racer::CfState;
using racer::NetModel;

// Any weight range would do here: the timing does not depend on the weights' values (see above).
NetModel make_model(int layers, int hidden) { return racer::bench::random_racer_model(layers, hidden, 0.125); }

void BM_AccelerationBatch(benchmark::State& state) {
  const NetModel model = make_model(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  const std::size_t n = static_cast<std::size_t>(state.range(2));
  const std::size_t hl = static_cast<std::size_t>(model.history_length());
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<double> s(5.0, 60.0), v(0.0, 30.0), r(-2.0, 2.0);
  std::vector<CfState> histories(n * hl);
  for (auto& st : histories) {
    st.s = s(rng);
    st.v = v(rng);
    st.vl = st.v + r(rng);
  }
  std::vector<double> out(n);
  for (auto _ : state) {
    model.acceleration_batch(histories, out);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  // Vehicle evaluations per second of CPU time (1e6 / this = microseconds per vehicle).
  state.counters["vehicles"] = benchmark::Counter(static_cast<double>(n), benchmark::Counter::kIsIterationInvariantRate);
  state.SetLabel(std::to_string(state.range(0)) + "x" + std::to_string(state.range(1)) + " N=" + std::to_string(n));
}

// The single-vehicle entry point as the offline closed-loop evaluator uses it.
void BM_AccelerationSingle(benchmark::State& state) {
  const NetModel model = make_model(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  std::vector<CfState> history(static_cast<std::size_t>(model.history_length()), CfState{20.0, 15.0, 15.5});
  for (auto _ : state) benchmark::DoNotOptimize(model.acceleration(history));
}

}  // namespace

BENCHMARK(BM_AccelerationBatch)
    ->ArgNames({"layers", "hidden", "N"})
    ->ArgsProduct({{2, 5}, {64}, {1, 10, 100, 1000}})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_AccelerationSingle)->ArgNames({"layers", "hidden"})->Args({2, 64})->Args({5, 64})->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
