// Steps per second of a platoon study (straight road, sinusoid leader, N followers) for
//   sumo:    SUMO alone (SUMO's ACC model drives the followers; only the leader is scripted),
//   ovrv:    OVRV-controlled (the controller's own cost: SUMO calls, no model to speak of),
//   racer:   window RACER (2x64 LSTM re-running its 10-row window per vehicle and step),
//   racer-s: the streaming racer-s (2x64 LSTM, one LSTM step per vehicle and step, its state
//            advanced on a background thread while SUMO steps),
// for N = 10, 100, 1000 with libsumo (in-process) and libtraci (socket to a spawned sumo), each
// with its ratio to SUMO alone in the same run. The networks are randomly initialised (speed
// depends on the sizes, not on the weights' values) and run in fp32 with --threads T (default 2).
// For controlled runs the controller's time per vehicle and step is split into reading SUMO (the
// libsumo/libtraci calls for speed, leader and speed limit), the model (the batched call, and for
// racer-s waiting for the previous advance) and commanding the speeds; the rest of a step is SUMO.
//   bench_sumo [--quick] [--n N ...] [--backend libsumo|libtraci] [--rounds R] [--threads T] [--json FILE]
// (--quick: N = 10 and 100 only; --n: these sizes instead; --backend: that one only; --rounds: R
// interleaved rounds of the four runs per row, the table giving each model's median steps/s, the
// upper of the two middle ones for an even R).
// racer-s also reports the background advance's busy time and the calling thread's wait for it.
// --json writes {"runs": [{"backend": b, "model": m, "n": n, "steps_per_s": x, ...}], ...}.
// Only the simulation loop is timed (scenario building and SUMO start-up excluded).
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include "models/ovrv.h"
#include "random_net.h"
#include "runtime/net_model.h"
#include "study/study.h"

namespace {

using namespace racer;
using namespace racer::sumo;

struct Measured {
  double steps_per_s = 0;
  // Controller seconds per vehicle-step (read, model, command); zero for SUMO alone.
  double read_us = 0, model_us = 0, command_us = 0;
  // racer-s: the background advance's busy time and the calling thread's finishing of it (within model_us).
  double advance_us = 0, wait_us = 0;
  int fallbacks = 0, collisions = 0;
};

Measured run(const CarFollowingModel* model, BackendKind backend, int n, int steps, int threads,
             const std::filesystem::path& dir) {
  PlatoonOptions o;
  o.common.session.backend = backend;
  o.common.work_dir = dir;
  o.common.record = false;
  o.common.warn = [](const std::string&) {};
  o.common.threads = threads;
  o.followers = n;
  // The warm-up fills the windows (11 rows for racer-s) before the timed part is controlled.
  o.warmup_s = 1.2;
  DisturbanceSpec d;
  d.start_s = 1.5;
  d.duration_s = 0.1 * steps;
  o.profile = builtin_profile(d, 0.1);
  const StudyResult r = run_platoon(model, o);
  Measured m;
  m.steps_per_s = static_cast<double>(r.steps) / r.wall_s;
  m.collisions = r.metrics.value("collisions", 0);
  m.fallbacks = r.metrics.value("fallbacks", 0);
  if (r.metrics.contains("controller_seconds")) {
    const auto& c = r.metrics["controller_seconds"];
    const double per = 1e6 / (static_cast<double>(r.steps) * n);
    m.read_us = c["read"].get<double>() * per;
    m.model_us = c["model"].get<double>() * per;
    m.command_us = c["command"].get<double>() * per;
    m.advance_us = c.value("advance", 0.0) * per;
    m.wait_us = c.value("wait", 0.0) * per;
  }
  return m;
}

std::string load_average() {
  std::ifstream in("/proc/loadavg");
  std::string a, b, c;
  in >> a >> b >> c;
  return a.empty() ? "unknown" : a + " " + b + " " + c;
}

}  // namespace

int main(int argc, char** argv) {
  bool quick = false;
  int threads = 2, rounds = 1;
  std::vector<int> sizes;
  std::vector<BackendKind> backends{BackendKind::kLibsumo, BackendKind::kLibtraci};
  std::string json_path;
  const char* usage =
      "usage: bench_sumo [--quick] [--n N ...] [--backend libsumo|libtraci] [--rounds R] [--threads T] [--json FILE|-]\n";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const bool has_value = i + 1 < argc;
    if (a == "--quick") {
      quick = true;
    } else if (a == "--threads" && has_value) {
      threads = std::max(1, std::atoi(argv[++i]));
    } else if (a == "--rounds" && has_value) {
      rounds = std::max(1, std::atoi(argv[++i]));
    } else if (a == "--n" && has_value) {
      const int n = std::atoi(argv[++i]);
      if (n < 1) {
        std::fprintf(stderr, "bench_sumo: --n must be a positive number of followers, not '%s'\n%s", argv[i], usage);
        return 2;
      }
      sizes.push_back(n);
    } else if (a == "--backend" && has_value) {
      const std::string b = argv[++i];
      if (b != "libsumo" && b != "libtraci") {
        std::fprintf(stderr, "bench_sumo: --backend must be libsumo or libtraci, not '%s'\n%s", b.c_str(), usage);
        return 2;
      }
      backends = {b == "libsumo" ? BackendKind::kLibsumo : BackendKind::kLibtraci};
    } else if (a == "--json" && has_value) {
      json_path = argv[++i];
    } else {
      std::fprintf(stderr, "%s", usage);
      return 2;
    }
  }
  std::FILE* table = json_path == "-" ? stderr : stdout;
  const auto dir = std::filesystem::temp_directory_path() / ("racer_bench_sumo_" + std::to_string(::getpid()));
  const OvrvModel ovrv({0.1, 0.8, 5.0, 1.2});
  // Small weights keep the random networks' accelerations small, so the platoon stays ordered.
  const NetModel racer_net = racer::bench::random_model("racer", 2, 64, 0.02);
  const NetModel stream_net = racer::bench::random_model("racer-s", 2, 64, 0.02);
  struct Model {
    const char* name;
    const CarFollowingModel* model;
  };
  const Model models[] = {{"sumo", nullptr}, {"ovrv", &ovrv}, {"racer", &racer_net}, {"racer-s", &stream_net}};
  if (sizes.empty()) {
    sizes = {10, 100};
    if (!quick) sizes.push_back(1000);
  }
  std::fprintf(table,
               "bench_sumo: steps/s of a platoon study (dt 0.1 s), N followers; racer = 2x64 LSTM window of 10 rows,\n"
               "racer-s = the same net streaming (one LSTM step per vehicle and step); fp32, %d model thread(s);\n"
               "%d interleaved round(s) per row (the median of each model's); load average %s\n",
               threads, rounds, load_average().c_str());
  std::fprintf(table, "%-8s %5s | %9s %9s %9s %9s | %6s %6s %7s | %s\n", "backend", "N", "sumo", "ovrv", "racer",
               "racer-s", "ovrv/", "racer/", "racer-s/",
               "controller us per vehicle-step: read / model / command (racer-s: advance in background, finish)");
  nlohmann::json runs = nlohmann::json::array();
  bool unclean = false;
  auto median = [](std::vector<Measured> v) {
    std::sort(v.begin(), v.end(), [](const Measured& a, const Measured& b) { return a.steps_per_s < b.steps_per_s; });
    return v[v.size() / 2];
  };
  for (const int n : sizes) {
    for (const BackendKind backend : backends) {
      const bool lib = backend == BackendKind::kLibsumo;
      const int steps = lib ? (n >= 1000 ? 300 : 600) : (n >= 1000 ? 50 : n >= 100 ? 150 : 300);
      std::vector<Measured> rounds_of[4];
      for (int round = 0; round < rounds; ++round) {
        // Interleaved (all four models, then again) so a change in the machine's load hits each alike.
        for (int k = 0; k < 4; ++k) {
          // The window RACER at N = 1000 costs ~1 GFLOP per step: fewer steps keep the run short.
          const int s = k == 2 && n >= 1000 ? std::min(steps, 100) : steps;
          const Measured r = run(models[k].model, backend, n, s, threads, dir / models[k].name);
          unclean = unclean || r.fallbacks > 0;
          rounds_of[k].push_back(r);
        }
      }
      Measured m[4];
      for (int k = 0; k < 4; ++k) m[k] = median(rounds_of[k]);
      for (int k = 0; k < 4; ++k) {
        nlohmann::json per_round = nlohmann::json::array();
        for (const Measured& r : rounds_of[k]) per_round.push_back(r.steps_per_s);
        runs.push_back({{"backend", lib ? "libsumo" : "libtraci"},
                        {"model", models[k].name},
                        {"n", n},
                        {"steps_per_s", m[k].steps_per_s},
                        {"steps_per_s_rounds", per_round},
                        {"ratio_to_sumo", m[k].steps_per_s / m[0].steps_per_s},
                        {"controller_us_per_vehicle_step",
                         {{"read", m[k].read_us},
                          {"model", m[k].model_us},
                          {"command", m[k].command_us},
                          {"advance", m[k].advance_us},
                          {"wait", m[k].wait_us}}},
                        {"fallbacks", m[k].fallbacks},
                        {"collisions", m[k].collisions}});
      }
      std::fprintf(table, "%-8s %5d | %9.0f %9.0f %9.1f %9.0f | %6.2f %6.3f %7.2f | ", lib ? "libsumo" : "libtraci", n,
                   m[0].steps_per_s, m[1].steps_per_s, m[2].steps_per_s, m[3].steps_per_s,
                   m[1].steps_per_s / m[0].steps_per_s, m[2].steps_per_s / m[0].steps_per_s,
                   m[3].steps_per_s / m[0].steps_per_s);
      for (int k = 1; k < 4; ++k) {
        std::fprintf(table, "%s %.2f/%.2f/%.2f", models[k].name, m[k].read_us, m[k].model_us, m[k].command_us);
        if (k == 3) std::fprintf(table, " (%.2f, %.2f)", m[k].advance_us, m[k].wait_us);
        std::fprintf(table, "%s", k < 3 ? ", " : "\n");
      }
      std::fflush(table);
    }
  }
  if (unclean) std::fprintf(table, "note: some runs released vehicles to SUMO (a random net's NaN); see the JSON\n");
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  if (!json_path.empty()) {
    const nlohmann::json j = {{"runs", runs}, {"threads", threads}, {"rounds", rounds}, {"load_average", load_average()}};
    if (json_path == "-") {
      std::cout << j.dump(1) << "\n";
    } else {
      std::ofstream(json_path) << j.dump(1) << "\n";
    }
  }
  return 0;
}
