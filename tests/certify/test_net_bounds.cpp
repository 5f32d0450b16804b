// The propagated bounds are sound: for random small nets (both window layouts, 1 and 2 layers) and
// random sub-boxes of current states, the exact autodiff derivatives (net_input_derivatives, total
// and phy) and the predicted acceleration at many concrete windows lie inside the bounds, for
// histories of the claim: arbitrary ones for kAny, rows inside the box for kBox.
#include <ostream>
#include <random>
#include <string>

#include <limits>

#include <gtest/gtest.h>

#include "certify/counterexample_search.h"
#include "certify/net_bounds.h"
#include "runtime/net_test_util.h"
#include "net/net_eval.h"

namespace racer {
namespace {

const StateBox kRoot{{2, 0, -6}, {60, 35, 6}};

struct Case {
  int layers;
  bool sees_current;
  HistoryClaim claim;
  int seq_len = 4;
  bool increments = false;  // racer-mi's change-reading LSTM (with sees_current)
  bool physics = false;     // racer-phys's head on a past-only net (test::physics_spec)
  bool acc = false;         // ... on the ACC law instead of OVRV
};

// e.g. "L2_past_box_seq4": names the layout, in test names and in gtest's parameter printout (the
// default printout dumps Case's bytes, padding included, into ctest's test names).
std::string case_name(const Case& c) {
  return "L" + std::to_string(c.layers) +
         (c.acc ? "_acc_physics" : c.physics ? "_physics" : c.increments ? "_changes" : c.sees_current ? "_current" : "_past") +
         (c.claim == HistoryClaim::kAny ? "_any" : "_box") + "_seq" + std::to_string(c.seq_len);
}
void PrintTo(const Case& c, std::ostream* os) { *os << case_name(c); }

class NetBoundsSoundness : public ::testing::TestWithParam<Case> {};

TEST_P(NetBoundsSoundness, ExactDerivativesLieInsideTheBounds) {
  const Case c = GetParam();
  std::mt19937_64 rng(1234 + static_cast<unsigned>(c.layers) * 7 + (c.sees_current ? 1 : 0));
  auto u = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };
  for (int net = 0; net < 3; ++net) {
    NetSpec spec = c.physics      ? test::physics_spec(c.layers, 6, c.seq_len, 5, 4)
                   : c.increments ? test::increments_spec(c.layers, 6, c.seq_len, 5, 4)
                                  : test::small_spec(c.layers, 6, c.seq_len, 5, 4, c.sees_current);
    if (c.acc) {
      // Over the root box every piece acts somewhere: the gap law, the set speed (25 m/s), the
      // closing brake, both limits.
      AccParams law;
      law.v_set = 25.0;
      spec.physics = make_acc_physics_head(law, 0.8, spec.physics->lo, spec.physics->hi);
    }
    // Scale 2 drives gates into saturation; the small seq_len keeps the history bounds meaningful.
    const NetWeights w = test::random_weights(spec, 100 + static_cast<unsigned>(net), 2.0);
    NetBounder bounder(spec, w, c.claim, kRoot);
    const auto n = static_cast<std::size_t>(spec.history_length());
    for (int boxes = 0; boxes < 6; ++boxes) {
      // A random sub-box, 1/8 of the root's width per coordinate (the first one is the root itself).
      StateBox sub = kRoot;
      if (boxes > 0)
        for (std::size_t k = 0; k < 3; ++k) {
          const double width = (kRoot.hi[k] - kRoot.lo[k]) / 8;
          sub.lo[k] = u(kRoot.lo[k], kRoot.hi[k] - width);
          sub.hi[k] = sub.lo[k] + width;
        }
      const NetDerivativeBounds b = bounder.bounds(sub);
      const std::size_t count = 150;
      std::vector<CfState> windows(count * n);
      for (std::size_t i = 0; i < count; ++i) {
        CfState* win = &windows[i * n];
        for (std::size_t k = 0; k + 1 < n; ++k) {
          if (c.claim == HistoryClaim::kBox) {
            win[k].s = u(kRoot.lo[0], kRoot.hi[0]);
            win[k].v = u(kRoot.lo[1], kRoot.hi[1]);
            win[k].vl = win[k].v + u(kRoot.lo[2], kRoot.hi[2]);
          } else {  // anything, far outside the box too
            win[k].s = u(-100, 400);
            win[k].v = u(-50, 120);
            win[k].vl = u(-50, 120);
          }
        }
        CfState& cur = win[n - 1];
        cur.s = i == 0 ? sub.lo[0] : u(sub.lo[0], sub.hi[0]);
        cur.v = i == 0 ? sub.lo[1] : u(sub.lo[1], sub.hi[1]);
        cur.vl = cur.v + (i == 0 ? sub.hi[2] : u(sub.lo[2], sub.hi[2]));
      }
      for (int kind : {kTotalDerivative, kPhyDerivative}) {
        const Eigen::MatrixXd d = window_derivatives(spec, w, windows, kind);
        for (Eigen::Index i = 0; i < d.rows(); ++i)
          for (int j = 0; j < 3; ++j) {
            const iv::Interval bd = b.d[static_cast<std::size_t>(kind)][static_cast<std::size_t>(j)];
            ASSERT_TRUE(bd.contains(d(i, j))) << "net " << net << " box " << boxes << " derivative " << kind
                                              << " direction " << j << ": " << d(i, j) << " outside [" << bd.lo
                                              << ", " << bd.hi << "]";
          }
      }
      // The acceleration itself, through the runtime-equivalent reference forward pass.
      for (std::size_t i = 0; i < count; ++i) {
        const std::vector<CfState> win(windows.begin() + static_cast<std::ptrdiff_t>(i * n),
                                       windows.begin() + static_cast<std::ptrdiff_t>((i + 1) * n));
        // Level LSTMs read rows 0..L-1; a change-reading one the changes over all L + 1 rows.
        std::vector<CfState> lstm_rows(win.begin(), win.begin() + (spec.seq_increments ? spec.seq_len + 1 : spec.seq_len));
        double a = test::reference_head(spec, w, test::reference_lstm(spec, w, lstm_rows), win.back());
        // The ACC head's bounds hold for any set speed (the driver's): a random one, or the law's.
        const double set_speed = c.acc && i % 2 == 1 ? u(1.0, 60.0) : std::numeric_limits<double>::quiet_NaN();
        if (spec.physics) a = physics_head_acceleration(*spec.physics, win.back().v, win.back().s, win.back().r(), a, set_speed);
        ASSERT_TRUE(b.a.contains(a)) << a << " outside [" << b.a.lo << ", " << b.a.hi << "]";
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(AllLayouts, NetBoundsSoundness,
                         ::testing::Values(Case{1, true, HistoryClaim::kAny}, Case{2, true, HistoryClaim::kAny},
                                           Case{1, false, HistoryClaim::kAny}, Case{2, false, HistoryClaim::kAny},
                                           Case{1, true, HistoryClaim::kBox}, Case{2, true, HistoryClaim::kBox},
                                           Case{1, false, HistoryClaim::kBox}, Case{2, false, HistoryClaim::kBox},
                                           // One-step windows: no history before the current step.
                                           Case{2, true, HistoryClaim::kAny, 1}, Case{2, false, HistoryClaim::kBox, 1},
                                           // Change-reading LSTM (racer-mi): the current step reads the
                                           // change into the current row.
                                           Case{1, true, HistoryClaim::kAny, 4, true}, Case{2, true, HistoryClaim::kAny, 4, true},
                                           Case{2, true, HistoryClaim::kBox, 4, true}, Case{2, true, HistoryClaim::kBox, 1, true},
                                           // racer-phys: the physics head, its gates' kinks inside the sub-boxes.
                                           Case{1, false, HistoryClaim::kAny, 4, false, true},
                                           Case{2, false, HistoryClaim::kBox, 4, false, true},
                                           // ... on the ACC law: its pieces' kinks inside the sub-boxes.
                                           Case{1, false, HistoryClaim::kAny, 4, false, true, true},
                                           Case{2, false, HistoryClaim::kBox, 4, false, true, true}),
                         [](const ::testing::TestParamInfo<Case>& p) { return case_name(p.param); });

// A streaming net's carried state has read an unbounded stream: its bounds must hold for the
// acceleration after streams far longer than its warm-up window (saturating weights, wild
// histories), where a window's |c_t| <= t would not.
TEST(NetBounds, StreamingBoundsHoldForStatesOfLongStreams) {
  std::mt19937_64 rng(77);
  auto u = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };
  NetSpec spec = test::small_spec(2, 6, 3, 5, 4, false);
  spec.monotone = true;
  spec.streaming = true;
  for (int net = 0; net < 3; ++net) {
    NetWeights w = test::random_weights(spec, 300 + static_cast<unsigned>(net), 2.5);
    for (auto& l : w.lstm) l.b.segment(spec.hidden, spec.hidden).array() += 4.0;  // forget gates near 1: c grows
    for (HistoryClaim claim : {HistoryClaim::kAny, HistoryClaim::kBox}) {
      NetBounder bounder(spec, w, claim, kRoot);
      const NetDerivativeBounds b = bounder.bounds(kRoot);
      for (int stream = 0; stream < 20; ++stream) {
        std::vector<CfState> rows(400);
        for (auto& r : rows) r = {u(kRoot.lo[0], kRoot.hi[0]), u(kRoot.lo[1], kRoot.hi[1]), 0};
        for (auto& r : rows) r.vl = r.v + u(kRoot.lo[2], kRoot.hi[2]);
        NetSpec whole = spec;
        whole.seq_len = static_cast<int>(rows.size()) - 1;  // every row before the last
        const double a = test::reference_head(spec, w, test::reference_lstm(whole, w, rows), rows.back());
        ASSERT_TRUE(b.a.contains(a)) << a << " outside [" << b.a.lo << ", " << b.a.hi << "]";
      }
    }
  }
}

// Tighter claims give tighter (never looser) history bounds: kBox is at least as tight as kAny.
TEST(NetBounds, BoxHistoryIsNoLooserThanAnyHistory) {
  const NetSpec spec = test::small_spec(2, 6, 4, 5, 4, true);
  const NetWeights w = test::random_weights(spec, 7, 1.0);
  NetBounder any(spec, w, HistoryClaim::kAny, kRoot), box(spec, w, HistoryClaim::kBox, kRoot);
  const StateBox sub{{10, 10, -1}, {12, 12, 0}};
  const auto a = any.bounds(sub), b = box.bounds(sub);
  for (int k = 0; k < 2; ++k)
    for (int j = 0; j < 3; ++j) {
      const auto ka = a.d[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)];
      const auto kb = b.d[static_cast<std::size_t>(k)][static_cast<std::size_t>(j)];
      EXPECT_LE(kb.hi - kb.lo, ka.hi - ka.lo + 1e-12);
    }
}

}  // namespace
}  // namespace racer
