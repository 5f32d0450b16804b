// The fp32 inference path (runtime/net_kernels.h) against the double reference, and the streaming
// network's recurrent calls (racer-s, NetSpec.streaming) against the reference LSTM over the
// whole stream: agreement within 1e-5 m/s^2 per call, independence of every vehicle from the rest
// of its batch, thread-count invariance, and the warm-up identity start_states + step ==
// acceleration of the same window.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "common/error.h"
#include "models/net_monotone.h"
#include "runtime/net_model.h"
#include "runtime/net_test_util.h"

namespace racer {
namespace {

using test::random_states;
using test::random_weights;
using test::small_spec;

// What a layout is called and the kind that holds it.
struct Layout {
  const char* name;
  const char* kind;
  NetSpec spec;
};

NetSpec streaming_spec(int layers, int hidden, int seq_len, int dense, int merge) {
  NetSpec spec = small_spec(layers, hidden, seq_len, dense, merge, false);
  spec.monotone = true;
  spec.streaming = true;
  return spec;
}

std::vector<Layout> layouts(int layers, int hidden, int seq_len, int dense, int merge) {
  NetSpec past = small_spec(layers, hidden, seq_len, dense, merge, false);
  NetSpec mono = past;
  mono.monotone = true;
  NetSpec inc = test::increments_spec(layers, hidden, seq_len, dense, merge);
  inc.monotone = true;
  return {{"levels", "racer", small_spec(layers, hidden, seq_len, dense, merge, true)},
          {"past-only", "racer-past", past},
          {"monotone", "racer-m", mono},
          {"increments", "racer-mi", inc},
          {"streaming", "racer-s", streaming_spec(layers, hidden, seq_len, dense, merge)},
          {"physics", "racer-phys", test::physics_spec(layers, hidden, seq_len, dense, merge)}};
}

NetWeights weights_for(const NetSpec& spec, unsigned seed, double scale) {
  NetWeights w = random_weights(spec, seed, scale);
  if (spec.monotone) project_monotone(w);
  return w;
}

double max_abs_diff(const std::vector<double>& a, const std::vector<double>& b) {
  double d = 0;
  for (std::size_t i = 0; i < a.size(); ++i) d = std::max(d, std::abs(a[i] - b[i]));
  return d;
}

TEST(NetFp32, AgreesWithTheDoubleReferenceWithin1e5PerCall) {
  // Sizes that exercise padding (hidden 3 and 20 are no multiple of any packet size), the default
  // 2x64 net, every layout, and batches crossing tile and block boundaries.
  const int sizes[][5] = {{1, 3, 4, 2, 3}, {2, 20, 6, 5, 7}, {2, 64, 10, 32, 32}};
  double worst = 0;
  for (const auto& sz : sizes) {
    for (const Layout& lay : layouts(sz[0], sz[1], sz[2], sz[3], sz[4])) {
      for (const double scale : {1.0, 2.5}) {  // 2.5: saturated gates and activations
        const NetWeights w = weights_for(lay.spec, 31, scale);
        const NetModel f(lay.kind, lay.spec, w), d(lay.kind, lay.spec, w, NetPrecision::kDouble);
        ASSERT_EQ(f.precision(), NetPrecision::kFloat);
        for (const std::size_t n : {1u, 7u, 150u}) {
          const std::size_t hl = static_cast<std::size_t>(f.history_length());
          const std::vector<CfState> h = random_states(n * hl, 5 + static_cast<unsigned>(n));
          std::vector<double> af(n), ad(n);
          f.acceleration_batch(h, af);
          d.acceleration_batch(h, ad);
          worst = std::max(worst, max_abs_diff(af, ad));
          EXPECT_LT(max_abs_diff(af, ad), 1e-5) << lay.name << " " << sz[0] << "x" << sz[1] << " scale " << scale << " n " << n;
          // ... and they are not trivially equal: fp32 does round.
          if (n == 150 && sz[1] == 64) {
            EXPECT_GT(max_abs_diff(af, ad), 0.0) << lay.name;
          }
        }
      }
    }
  }
  std::printf("largest |fp32 - double| over all layouts and sizes: %.3g m/s^2\n", worst);
}

TEST(NetFp32, EachVehicleIsIndependentOfItsBatchAndOfTheThreadCount) {
  const NetSpec spec = small_spec(2, 24, 5, 6, 5, true);
  NetModel model("nn", spec, random_weights(spec, 3));
  const std::size_t n = 301, hl = static_cast<std::size_t>(model.history_length());
  const std::vector<CfState> h = random_states(n * hl, 9);
  std::vector<double> batch(n), threaded(n);
  model.acceleration_batch(h, batch);
  for (std::size_t i = 0; i < n; i += 37) {
    const std::span<const CfState> win(h.data() + i * hl, hl);
    ASSERT_EQ(model.acceleration(win), batch[i]) << "vehicle " << i;  // bit for bit
  }
  model.set_threads(2);
  model.acceleration_batch(h, threaded);
  EXPECT_EQ(threaded, batch);
  // A copy keeps the thread count and gets its own pool.
  const NetModel copy = model;
  EXPECT_EQ(copy.threads(), 2);
  std::vector<double> again(n);
  copy.acceleration_batch(h, again);
  EXPECT_EQ(again, batch);
}

TEST(NetFp32, ANonFiniteInputStaysInItsOwnColumn) {
  const NetSpec spec = small_spec(2, 20, 3, 4, 4, true);
  const NetModel model("nn", spec, random_weights(spec, 1));
  const std::size_t n = 13, hl = 3;
  std::vector<CfState> histories = random_states(n * hl, 3);
  std::vector<double> clean(n), dirty(n);
  model.acceleration_batch(histories, clean);
  histories[4 * hl + 1].v = std::numeric_limits<double>::quiet_NaN();
  histories[9 * hl + 2].s = std::numeric_limits<double>::quiet_NaN();
  // An infinite input may come out finite: tanh and the sigmoids saturate, and whether the fast
  // activations give +-1 or NaN there depends on the build (the -march=native Release build gave
  // NaN, CI's sanitizer build without -march a finite value). Either way it must stay in its column.
  histories[11 * hl + 2].s = std::numeric_limits<double>::infinity();
  model.acceleration_batch(histories, dirty);
  for (std::size_t i = 0; i < n; ++i) {
    if (i == 11) continue;
    if (i == 4 || i == 9) {
      EXPECT_FALSE(std::isfinite(dirty[i])) << "vehicle " << i;
    } else {
      EXPECT_EQ(dirty[i], clean[i]) << "vehicle " << i;
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Streaming.

// The states of a batch, one vector per vehicle, and the pointer spans the calls take.
struct States {
  std::vector<std::vector<double>> data;
  States(std::size_t n, std::size_t size) : data(n, std::vector<double>(size, 0.0)) {}
  std::vector<double*> ptrs() {
    std::vector<double*> p;
    for (auto& d : data) p.push_back(d.data());
    return p;
  }
  std::vector<const double*> cptrs() const {
    std::vector<const double*> p;
    for (const auto& d : data) p.push_back(d.data());
    return p;
  }
};

TEST(NetStreaming, StartThenStepIsTheWindowAccelerationBitForBit) {
  for (const NetPrecision precision : {NetPrecision::kFloat, NetPrecision::kDouble}) {
    const NetSpec spec = streaming_spec(2, 20, 6, 5, 7);
    const NetModel model("racer-s", spec, weights_for(spec, 4, 1.5), precision);
    ASSERT_EQ(model.recurrent_size(), 2u * 2u * 20u + 7u);  // h and c per layer, then the head's state part (merge 7)
    ASSERT_EQ(model.history_length(), 7);
    const std::size_t n = 90, hl = 7;
    const std::vector<CfState> h = random_states(n * hl, 2);
    std::vector<double> window(n), stepped(n);
    model.acceleration_batch(h, window);
    States st(n, model.recurrent_size());
    model.start_states(h, st.ptrs());
    std::vector<CfState> current(n);
    for (std::size_t i = 0; i < n; ++i) current[i] = h[i * hl + hl - 1];
    model.step_accelerations(current, st.cptrs(), stepped);
    EXPECT_EQ(stepped, window);
  }
}

TEST(NetStreaming, TheCarriedStateIsTheLstmOverTheWholeStream) {
  // From the zero state (the empty history), advancing through rows 0..T-1 one step at a time and
  // then stepping at row T gives the reference LSTM over all T rows followed by the head; and
  // start_states on a window is the same as advancing through its first seq_len rows.
  const NetSpec spec = streaming_spec(2, 9, 4, 5, 6);
  const NetWeights w = weights_for(spec, 12, 1.2);
  const NetModel model("racer-s", spec, w, NetPrecision::kDouble);
  const std::size_t T = 60;
  const std::vector<CfState> rows = random_states(T + 1, 8);
  States st(1, model.recurrent_size());
  for (std::size_t t = 0; t < T; ++t) model.advance_states(std::span(&rows[t], 1), st.ptrs());
  double a = 0;
  model.step_accelerations(std::span(&rows[T], 1), st.cptrs(), std::span(&a, 1));
  NetSpec whole = spec;
  whole.seq_len = static_cast<int>(T);
  const Eigen::VectorXd h = test::reference_lstm(whole, w, rows);
  EXPECT_NEAR(a, test::reference_head(spec, w, h, rows[T]), 1e-12);

  const std::size_t L = static_cast<std::size_t>(spec.seq_len);
  States started(1, model.recurrent_size()), advanced(1, model.recurrent_size());
  model.start_states(std::span(rows.data(), L + 1), started.ptrs());
  for (std::size_t t = 0; t < L; ++t) model.advance_states(std::span(&rows[t], 1), advanced.ptrs());
  EXPECT_EQ(started.data[0], advanced.data[0]);
}

TEST(NetStreaming, Fp32AgreesWithDoubleAlongALongStream) {
  // The fp32 and double models each carry their own state through 400 steps of a random stream
  // (vehicles differ); every step's acceleration agrees within 1e-5 m/s^2, i.e. fp32 rounding in
  // the state does not accumulate, and so does each call from the same state.
  const NetSpec spec = streaming_spec(2, 64, 10, 32, 32);
  const NetWeights w = weights_for(spec, 6, 1.0);
  const NetModel f("racer-s", spec, w), d("racer-s", spec, w, NetPrecision::kDouble);
  const std::size_t n = 20, T = 400;
  const std::vector<CfState> rows = random_states(n * (T + 11), 17);
  std::vector<CfState> first(n * 11);
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t k = 0; k < 11; ++k) first[i * 11 + k] = rows[i * (T + 11) + k];
  States sf(n, f.recurrent_size()), sd(n, d.recurrent_size());
  f.start_states(first, sf.ptrs());
  d.start_states(first, sd.ptrs());
  double worst = 0, worst_same_state = 0;
  std::vector<CfState> cur(n);
  std::vector<double> af(n), ad(n), af_same(n);
  for (std::size_t t = 10; t < T + 11; ++t) {
    for (std::size_t i = 0; i < n; ++i) cur[i] = rows[i * (T + 11) + t];
    f.step_accelerations(cur, sf.cptrs(), af);
    d.step_accelerations(cur, sd.cptrs(), ad);
    f.step_accelerations(cur, sd.cptrs(), af_same);  // fp32 from the double state
    worst = std::max(worst, max_abs_diff(af, ad));
    worst_same_state = std::max(worst_same_state, max_abs_diff(af_same, ad));
    f.advance_states(cur, sf.ptrs());
    d.advance_states(cur, sd.ptrs());
  }
  std::printf("400-step stream: largest |fp32 - double| %.3g m/s^2 (own states), %.3g (same state)\n", worst,
              worst_same_state);
  EXPECT_LT(worst_same_state, 1e-5);
  EXPECT_LT(worst, 1e-5);
}

TEST(NetStreaming, RecurrentCallsAreForStreamingKindsOnly) {
  const NetSpec spec = small_spec(1, 4, 3, 2, 2, false);
  const NetModel model("racer-past", spec, random_weights(spec, 1));
  EXPECT_EQ(model.recurrent_size(), 0u);
  EXPECT_FALSE(model.recurrent());
  std::vector<double> s(8);
  std::vector<double*> p{s.data()};
  const std::vector<CfState> win = random_states(4, 1);
  EXPECT_THROW(model.start_states(win, p), std::logic_error);
  // A streaming model checks its sizes.
  const NetSpec sspec = streaming_spec(1, 4, 3, 2, 2);
  const NetModel stream("racer-s", sspec, weights_for(sspec, 2, 1.0));
  EXPECT_THROW(stream.start_states(std::span(win.data(), 3), p), std::invalid_argument);
  std::vector<double> out(2);
  EXPECT_THROW(stream.step_accelerations(std::span(win.data(), 2), std::vector<const double*>{s.data()}, out),
               std::invalid_argument);
}

TEST(NetStreaming, TheKindPromisesWhatTheSpecHolds) {
  auto message = [](const std::string& kind, const NetSpec& spec) -> std::string {
    try {
      NetModel m(kind, spec, weights_for(spec, 1, 1.0));
    } catch (const InputError& e) {
      return e.what();
    }
    return "(no error)";
  };
  const NetSpec spec = streaming_spec(1, 4, 3, 2, 2);
  EXPECT_EQ(message("racer-s", spec), "(no error)");
  EXPECT_NE(message("racer-m", spec).find("spec.streaming"), std::string::npos) << message("racer-m", spec);
  NetSpec not_streaming = spec;
  not_streaming.streaming = false;
  EXPECT_NE(message("racer-s", not_streaming).find("spec.streaming"), std::string::npos);
  NetSpec not_monotone = spec;
  not_monotone.monotone = false;
  EXPECT_NE(message("racer-s", not_monotone).find("monotone"), std::string::npos);
  NetSpec sees = spec;
  sees.seq_sees_current = true;
  EXPECT_NE(message("racer-s", sees).find("seq_sees_current"), std::string::npos);
}

}  // namespace
}  // namespace racer
