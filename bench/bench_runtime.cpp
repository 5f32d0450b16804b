// Inference speed of the learned network (runtime/net_model.h) against the machine's own fp32
// peak, measured in the same run:
//   bench_runtime [--threads T] [--json FILE] [--quick]
// 1. The yardstick: the fp32 FMA peak of this machine, from a microbenchmark of independent
//    fused-multiply-add chains in the same SIMD packets the kernels use (Eigen's, 16 floats on
//    AVX-512), on one thread and on T threads at once. The peak of a run with T threads is the
//    larger of T x the one-thread rate and the T-thread rate, measured before and after the runs
//    (so a quiet moment cannot flatter the fraction).
// 2. For every network kind at the default size (2x64 LSTM, sequence 10, dense/merge 32, random
//    weights: the speed depends on the sizes, not the values) and N = 1, 10, 100, 1000 vehicles:
//    one batched call as the SUMO controller makes it once per step (a window kind's
//    acceleration_batch; the streaming racer-s's step_accelerations + advance_states), with
//    set_threads(T). GFLOP/s counts the multiply-adds of the matrix products (weights times
//    inputs, padding excluded) as 2 flops each; the activations, the input scaling and the state
//    copies are work that is not counted.
//    The same calls for racer and racer-s with Eigen's approximate tanh in the dense layers
//    ("(Eigen's tanh)"): what the monotone tanh costs.
// 3. The double reference path of the same RACER (one thread) as the yardstick of the old runtime.
// Times are wall-clock medians over several rounds. --json writes
//   {"peak_gflops": x, "runs": [{"kind": k, "n": n, "gflops": g, "peak_fraction": f, ...}], ...}.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <iostream>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "random_net.h"
#include "runtime/net_model.h"

namespace {

using racer::CfState;
using racer::NetModel;
using racer::NetPrecision;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// One thread's fp32 FMA rate (GFLOP/s): kChains independent accumulators, more than the FMA
// latency times the FMA ports, so the loop is bound by FMA throughput alone.
double fma_chains_gflops(double seconds) {
  namespace ei = Eigen::internal;
  using Packet = ei::packet_traits<float>::type;
  constexpr int kP = ei::packet_traits<float>::size;
  constexpr int kChains = 16;
  Packet acc[kChains];
  for (int i = 0; i < kChains; ++i) acc[i] = ei::pset1<Packet>(1e-3f * static_cast<float>(i));
  const Packet a = ei::pset1<Packet>(0.9999999f), b = ei::pset1<Packet>(1e-7f);
  constexpr long kInner = 1 << 16;
  long rounds = 0;
  const auto t0 = Clock::now();
  double elapsed = 0;
  do {
    for (long it = 0; it < kInner; ++it) {
#pragma GCC unroll 16
      for (int i = 0; i < kChains; ++i) acc[i] = ei::pmadd(acc[i], a, b);
    }
    ++rounds;
    elapsed = seconds_since(t0);
  } while (elapsed < seconds);
  float sink = 0;
  for (int i = 0; i < kChains; ++i) sink += ei::predux(acc[i]);
  volatile float keep = sink;  // the chains' results are used, so they cannot be optimised away
  (void)keep;
  return 2.0 * kP * kChains * static_cast<double>(kInner) * static_cast<double>(rounds) / elapsed / 1e9;
}

struct Peak {
  double one_thread = 0, all_threads = 0;
  double for_threads(int threads) const { return std::max(threads * one_thread, all_threads); }
};

Peak measure_peak(int threads, double seconds) {
  Peak p;
  p.one_thread = fma_chains_gflops(seconds);
  std::vector<double> rates(static_cast<std::size_t>(threads));
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back([&, t] { rates[static_cast<std::size_t>(t)] = fma_chains_gflops(seconds); });
  rates[0] = fma_chains_gflops(seconds);
  for (auto& t : pool) t.join();
  for (double r : rates) p.all_threads += r;
  return p;
}

// Median seconds per call over `rounds` rounds of at least `min_round_s` each (after a warm-up).
double time_per_call(const std::function<void()>& call, double min_round_s, int rounds) {
  call();
  std::vector<double> per_call;
  for (int r = 0; r < rounds; ++r) {
    long calls = 0;
    const auto t0 = Clock::now();
    double elapsed = 0;
    do {
      call();
      ++calls;
      elapsed = seconds_since(t0);
    } while (elapsed < min_round_s);
    per_call.push_back(elapsed / static_cast<double>(calls));
  }
  std::sort(per_call.begin(), per_call.end());
  return per_call[per_call.size() / 2];
}

std::vector<CfState> random_states(std::size_t count, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> s(5.0, 60.0), v(0.0, 30.0), r(-2.0, 2.0);
  std::vector<CfState> out(count);
  for (auto& st : out) {
    st.s = s(rng);
    st.v = v(rng);
    st.vl = st.v + r(rng);
  }
  return out;
}

// What of a streaming step is timed: both halves, as one SUMO step needs them, or one of them (the
// controller waits for step_accelerations while advance_states overlaps SUMO's own step).
enum class StreamPart { kBoth, kStep, kAdvance };

// Seconds per batched call for n vehicles, as the SUMO controller calls the model once per step.
double time_model(const NetModel& model, std::size_t n, double min_round_s, int rounds,
                  StreamPart part = StreamPart::kBoth) {
  const std::size_t hl = static_cast<std::size_t>(model.history_length());
  const std::vector<CfState> windows = random_states(n * hl, 2);
  std::vector<double> out(n);
  if (!model.recurrent()) {
    return time_per_call([&] { model.acceleration_batch(windows, out); }, min_round_s, rounds);
  }
  std::vector<std::vector<double>> states(n, std::vector<double>(model.recurrent_size()));
  std::vector<double*> ptrs;
  for (auto& s : states) ptrs.push_back(s.data());
  const std::vector<const double*> cptrs(ptrs.begin(), ptrs.end());
  model.start_states(windows, ptrs);
  std::vector<CfState> current(n);
  for (std::size_t i = 0; i < n; ++i) current[i] = windows[i * hl + hl - 1];
  return time_per_call(
      [&] {
        if (part != StreamPart::kAdvance) model.step_accelerations(current, cptrs, out);
        if (part != StreamPart::kStep) model.advance_states(current, ptrs);
      },
      min_round_s, rounds);
}

double flops_per_call(const NetModel& model, std::size_t n, StreamPart part = StreamPart::kBoth) {
  const auto m = model.multiply_adds();
  if (!model.recurrent()) return 2.0 * m.window * static_cast<double>(n);
  const double step = part == StreamPart::kAdvance ? 0.0 : m.step, advance = part == StreamPart::kStep ? 0.0 : m.advance;
  return 2.0 * (step + advance) * static_cast<double>(n);
}

std::string load_average() {
  std::ifstream in("/proc/loadavg");
  std::string a, b, c;
  in >> a >> b >> c;
  return a.empty() ? "unknown" : a + " " + b + " " + c;
}

}  // namespace

int main(int argc, char** argv) {
  int threads = std::max(1, std::min(2, static_cast<int>(std::thread::hardware_concurrency())));
  std::string json_path;
  bool quick = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--threads" && i + 1 < argc) {
      threads = std::max(1, std::atoi(argv[++i]));
    } else if (a == "--json" && i + 1 < argc) {
      json_path = argv[++i];
    } else if (a == "--quick") {
      quick = true;
    } else {
      std::fprintf(stderr, "usage: bench_runtime [--threads T] [--json FILE|-] [--quick]\n");
      return 2;
    }
  }
  std::FILE* table = json_path == "-" ? stderr : stdout;
  const double peak_s = quick ? 0.1 : 0.3, round_s = quick ? 0.02 : 0.06;
  const int rounds = quick ? 3 : 5;
  std::fprintf(table, "bench_runtime: %d thread(s), %d floats per SIMD packet, load average %s\n", threads,
               static_cast<int>(Eigen::internal::packet_traits<float>::size), load_average().c_str());
  const Peak before = measure_peak(threads, peak_s);

  struct Run {
    std::string kind;
    std::size_t n;
    double seconds, gflops;
  };
  std::vector<Run> runs;
  const std::vector<std::string> kinds = NetModel::kinds();
  const std::vector<std::size_t> sizes{1, 10, 100, 1000};
  for (const std::string& kind : kinds) {
    NetModel model = racer::bench::random_model(kind, 2, 64, 0.125);
    model.set_threads(threads);
    for (const std::size_t n : sizes) {
      const double s = time_model(model, n, round_s, rounds);
      runs.push_back({kind, n, s, flops_per_call(model, n) / s / 1e9});
    }
  }
  // The price of the monotone tanh (runtime/monotone_tanh.h) in the dense layers: the same calls
  // with Eigen's approximate tanh there instead, side by side in this run.
  for (const std::string kind : {"racer", "racer-s"}) {
    NetModel model = racer::bench::random_model(kind, 2, 64, 0.125, NetPrecision::kFloatApproxTanh);
    model.set_threads(threads);
    for (const std::size_t n : sizes) {
      const double s = time_model(model, n, round_s, rounds);
      runs.push_back({kind + " (Eigen's tanh)", n, s, flops_per_call(model, n) / s / 1e9});
    }
  }
  // The streaming step's two halves on their own: a SUMO step waits for the first, the second
  // runs on a background thread while SUMO moves the vehicles (sumo_cf/control/controller.h).
  std::vector<Run> halves;
  for (const std::string& kind : kinds) {
    NetModel model = racer::bench::random_model(kind, 2, 64, 0.125);
    if (!model.recurrent()) continue;
    model.set_threads(threads);
    for (const auto& [part, name] : {std::pair{StreamPart::kStep, ": step_accelerations"},
                                     std::pair{StreamPart::kAdvance, ": advance_states"}}) {
      for (const std::size_t n : sizes) {
        const double s = time_model(model, n, round_s, rounds, part);
        halves.push_back({kind + name, n, s, flops_per_call(model, n, part) / s / 1e9});
      }
    }
  }
  std::vector<Run> reference;
  {
    const NetModel model = racer::bench::random_model("racer", 2, 64, 0.125, NetPrecision::kDouble);
    for (const std::size_t n : sizes) {
      const double s = time_model(model, n, round_s, rounds);
      reference.push_back({"racer (double, 1 thread)", n, s, flops_per_call(model, n) / s / 1e9});
    }
  }
  const Peak after = measure_peak(threads, peak_s);
  const double peak = std::max(before.for_threads(threads), after.for_threads(threads));

  std::fprintf(table,
               "fp32 FMA peak: %.1f GFLOP/s per thread (%.1f after the runs), %d threads at once %.1f (%.1f)"
               " -> peak %.1f GFLOP/s\n",
               before.one_thread, after.one_thread, threads, before.all_threads, after.all_threads, peak);
  std::fprintf(table,
               "2x64 LSTM, seq 10, dense/merge 32; one batched call for N vehicles (racer-s: one streaming step);\n"
               "GFLOP/s counts the matrix products' multiply-adds as 2 flops each (activations not counted)\n");
  std::fprintf(table, "%-26s %6s %12s %12s %10s %8s\n", "kind", "N", "us/call", "us/vehicle", "GFLOP/s", "peak");
  auto row = [&](const Run& r) {
    std::fprintf(table, "%-26s %6zu %12.1f %12.2f %10.1f %7.1f%%\n", r.kind.c_str(), r.n, r.seconds * 1e6,
                 r.seconds * 1e6 / static_cast<double>(r.n), r.gflops, 100.0 * r.gflops / peak);
  };
  for (const Run& r : runs) row(r);
  for (const Run& r : halves) row(r);
  for (const Run& r : reference) row(r);
  std::fflush(table);

  if (!json_path.empty()) {
    nlohmann::json j;
    j["peak_gflops"] = peak;
    j["peak_one_thread_gflops"] = std::max(before.one_thread, after.one_thread);
    j["threads"] = threads;
    j["load_average"] = load_average();
    j["counted"] = "2 flops per multiply-add of the matrix products (padding and activations excluded)";
    j["runs"] = nlohmann::json::array();
    for (const Run& r : runs) {
      j["runs"].push_back({{"kind", r.kind}, {"n", r.n}, {"gflops", r.gflops}, {"peak_fraction", r.gflops / peak},
                           {"us_per_call", r.seconds * 1e6}});
    }
    j["streaming_halves"] = nlohmann::json::array();
    for (const Run& r : halves) {
      j["streaming_halves"].push_back({{"kind", r.kind}, {"n", r.n}, {"gflops", r.gflops}, {"us_per_call", r.seconds * 1e6}});
    }
    j["reference_double"] = nlohmann::json::array();
    for (const Run& r : reference) {
      j["reference_double"].push_back({{"kind", "racer"}, {"n", r.n}, {"gflops", r.gflops}, {"us_per_call", r.seconds * 1e6}});
    }
    if (json_path == "-") {
      std::cout << j.dump(1) << "\n";
    } else {
      std::ofstream(json_path) << j.dump(1) << "\n";
    }
  }
  return 0;
}
