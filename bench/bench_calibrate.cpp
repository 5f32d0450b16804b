// Calibration speed on 5.5k rows (issue 2: accel objective < 0.1 s, trajectory objective < 1 s),
// printed, not asserted. Data: the real OpenACC file of the acceptance test if present (the
// train split of its 5.5k rows), else a simulated OVRV follower of 5.5k rows (noise added so the
// optimiser has real work to do).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <string>

#include <benchmark/benchmark.h>

#include "calibrate/calibrate.h"
#include "data/dataset.h"
#include "data/readers.h"

namespace {

racer::Trajectory simulated(std::size_t rows) {
  racer::Trajectory d;
  d.source = "bench:simulated";
  d.dt = 0.1;
  double s = 24.0, v = 15.0;
  std::uint64_t state = 12345;
  auto noise = [&state] {  // xorshift, uniform in [-0.5, 0.5)
    state ^= state << 13;
    state ^= state >> 7;
    state ^= state << 17;
    return static_cast<double>(state >> 11) / 9007199254740992.0 - 0.5;
  };
  for (std::size_t i = 0; i < rows; ++i) {
    const double t = static_cast<double>(i) * d.dt;
    const double vl = 17.0 + 9.0 * std::sin(t / 38.0) + 2.0 * std::sin(t / 3.7);
    d.t.push_back(t);
    d.vl.push_back(vl);
    d.v.push_back(v + 0.05 * noise());
    d.s.push_back(s + 0.1 * noise());
    const double a = 0.08 * (s - 4.0 - 1.3 * v) + 0.4 * (vl - v);
    s += (vl - v) * d.dt;
    v = std::max(0.0, v + a * d.dt);
  }
  return d;
}

struct Data {
  racer::Trajectory d;
  std::vector<double> a;
  std::size_t hi = 0;
  Data() {
    const std::filesystem::path real =
        std::filesystem::path(RACER_SHARED_DATA) / "openacc_zalazone" / "dyn_p01_S_pos2_BMW_I3.csv";
    if (std::filesystem::exists(real)) {
      d = racer::read_trajectory(real);
      // The whole file (5.5k rows) so the size matches the requirement.
      hi = d.size();
    } else {
      d = simulated(5500);
      hi = d.size();
    }
    a = racer::target_acceleration(d, 1);
  }
};

const Data& data() {
  static const Data instance;
  return instance;
}

void calibrate_bench(benchmark::State& state, const std::string& kind, racer::Objective objective) {
  const Data& x = data();
  double rmse = 0.0;
  int iterations = 0;
  for (auto _ : state) {
    const racer::CalibrationResult r = racer::calibrate(kind, objective, x.d, x.a, 1, 0, x.hi);
    rmse = r.rmse;
    iterations = r.iterations;
    benchmark::DoNotOptimize(r.cost);
  }
  state.counters["rows"] = static_cast<double>(x.hi);
  state.counters["fit_rmse"] = rmse;
  state.counters["ceres_iterations"] = iterations;
  std::string label = x.d.source.substr(x.d.source.find_last_of('/') + 1);
  if (kind == "ovrv") label += objective == racer::Objective::kAccel ? " (limit 0.1 s)" : " (limit 1 s)";
  state.SetLabel(label);
}

BENCHMARK_CAPTURE(calibrate_bench, ovrv_accel, std::string("ovrv"), racer::Objective::kAccel)
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(calibrate_bench, ovrv_trajectory, std::string("ovrv"), racer::Objective::kTrajectory)
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(calibrate_bench, idm_accel, std::string("idm"), racer::Objective::kAccel)
    ->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(calibrate_bench, gipps_accel, std::string("gipps"), racer::Objective::kAccel)
    ->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
