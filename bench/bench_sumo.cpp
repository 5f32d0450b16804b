// Steps per second of a platoon study (straight road, sinusoid leader, N followers) for
//   SUMO alone (SUMO's ACC model drives the followers; only the leader is scripted),
//   OVRV-controlled and RACER-controlled (a randomly initialised network of the default 2x64
//   size: speed depends on the sizes, not on the weights' values),
// each with libsumo (in-process) and libtraci (socket to a spawned sumo), printed side by side.
//   bench_sumo [--quick]   (--quick: N = 10 and 100 only)
// Only the simulation loop is timed (scenario building and SUMO start-up excluded).
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include <unistd.h>

#include "models/ovrv.h"
#include "random_net.h"
#include "runtime/net_model.h"
#include "study/study.h"

namespace {

using namespace racer;
using namespace racer::sumo;

double steps_per_s(const CarFollowingModel* model, BackendKind backend, int n, int steps, const std::filesystem::path& dir) {
  PlatoonOptions o;
  o.common.session.backend = backend;
  o.common.work_dir = dir;
  o.common.record = false;
  o.common.warn = [](const std::string&) {};
  o.followers = n;
  o.warmup_s = 0.1;
  DisturbanceSpec d;
  d.start_s = 1.0;
  d.duration_s = 0.1 * steps;
  o.profile = builtin_profile(d, 0.1);
  const StudyResult r = run_platoon(model, o);
  return static_cast<double>(r.steps) / r.wall_s;
}

}  // namespace

int main(int argc, char** argv) {
  const bool quick = argc > 1 && std::strcmp(argv[1], "--quick") == 0;
  const auto dir = std::filesystem::temp_directory_path() / ("racer_bench_sumo_" + std::to_string(::getpid()));
  const OvrvModel ovrv({0.1, 0.8, 5.0, 1.2});
  // Small weights keep the random network's accelerations small, so the platoon stays ordered.
  const NetModel racer_net = racer::bench::random_racer_model(2, 64, 0.02);
  std::vector<int> sizes{10, 100};
  if (!quick) sizes.push_back(1000);
  std::printf("steps/s of a platoon study (dt 0.1 s); N followers; RACER = 2x64 LSTM, seq 10, one batched call per step\n");
  std::printf("%6s | %12s %12s %12s | %12s %12s %12s | %s\n", "N", "libsumo:SUMO", "OVRV", "RACER", "libtraci:SUMO",
              "OVRV", "RACER", "RACER/SUMO (libsumo)");
  for (int n : sizes) {
    double r[2][3];
    for (int b = 0; b < 2; ++b) {
      const BackendKind backend = b == 0 ? BackendKind::kLibsumo : BackendKind::kLibtraci;
      const int steps = backend == BackendKind::kLibsumo ? (n >= 1000 ? 300 : 600) : (n >= 1000 ? 50 : n >= 100 ? 150 : 300);
      r[b][0] = steps_per_s(nullptr, backend, n, steps, dir / "sumo");
      r[b][1] = steps_per_s(&ovrv, backend, n, steps, dir / "ovrv");
      r[b][2] = steps_per_s(&racer_net, backend, n, n >= 1000 ? std::min(steps, 100) : steps, dir / "racer");
    }
    std::printf("%6d | %12.0f %12.0f %12.0f | %12.0f %12.0f %12.0f | %.2f\n", n, r[0][0], r[0][1], r[0][2], r[1][0],
                r[1][1], r[1][2], r[0][2] / r[0][0]);
    std::fflush(stdout);
  }
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return 0;
}
