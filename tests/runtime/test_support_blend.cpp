// The training support and the blend of a learned model with its car's ACC law
// (runtime/support_blend.h): what the support excludes that a box does not, the gate's slopes, the
// blended command (learned inside, physics outside, rational across the edge), and its model file.
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "common/error.h"
#include "eval/envelope.h"
#include "models/net_monotone.h"
#include "runtime/model_file.h"
#include "runtime/net_model.h"
#include "runtime/net_test_util.h"
#include "runtime/support_blend.h"

namespace racer {
namespace {

AccParams physics() {
  AccParams p;
  p.T = 1.2;
  p.s0 = 3.0;
  p.k_s = 0.15;
  p.k_v = 0.4;
  p.k_ca_s = 0.3;
  p.k_ca_v = 0.3;
  p.v_set = 33.0;
  return p;
}

// Training rows of a car that stood at 3 m behind its leader and otherwise followed at 20-30 m/s
// with its usual time gap: no short gap at speed.
struct Rows {
  std::vector<double> s, v, vl;
};
Rows standstill_and_cruise() {
  Rows r;
  for (int i = 0; i < 300; ++i) {  // 30 s standing 3 m behind
    r.s.push_back(3.0);
    r.v.push_back(0.0);
    r.vl.push_back(0.0);
  }
  for (int i = 0; i < 3000; ++i) {  // following between 20 and 30 m/s near the equilibrium gap
    const double v = 20.0 + 10.0 * (0.5 + 0.5 * std::sin(i * 0.01));
    const double r_ = 0.5 * std::sin(i * 0.037);
    r.s.push_back(acc_equilibrium_gap(physics(), v) + 3.0 * std::sin(i * 0.023));
    r.v.push_back(v);
    r.vl.push_back(v + r_);
  }
  return r;
}

SupportBlend blend_of(const Rows& rows, double band, const Envelope& box) {
  SupportBlend b;
  b.physics = physics();
  b.band = band;
  b.envelope = box;
  std::vector<double> v, z;
  support_samples(b.physics, rows.s, rows.v, rows.vl, v, z);
  const auto ramps = SupportBlend::ramps(b.physics, band);
  b.support = SupportGrid::from_samples({}, v, z, ramps[0], ramps[1]);
  return b;
}

Envelope box_of(const Rows& rows) {
  Envelope e;
  e.s_min = *std::min_element(rows.s.begin(), rows.s.end());
  e.s_max = *std::max_element(rows.s.begin(), rows.s.end());
  e.v_min = *std::min_element(rows.v.begin(), rows.v.end());
  e.v_max = *std::max_element(rows.v.begin(), rows.v.end());
  e.r_min = -0.5;
  e.r_max = 0.5;
  e.from_model = true;
  return e;
}

TEST(Support, ExcludesACutInAtMotorwaySpeedThatTheBoxCountsAsSeen) {
  const Rows rows = standstill_and_cruise();
  const Envelope box = box_of(rows);
  const SupportBlend b = blend_of(rows, 1.0, box);
  const CfState cut_in{3.0, 28.0, 28.0};
  EXPECT_EQ(envelope_exits(box, cut_in), 0u) << "the box counts (3 m, 30 m/s) as inside";
  EXPECT_EQ(b.gate(cut_in), 0.0) << "the support does not";
  // What the car did see is inside: standing at 3 m, following at 25 m/s.
  EXPECT_EQ(b.gate({3.0, 0.0, 0.0}), 1.0);
  EXPECT_EQ(b.gate({acc_equilibrium_gap(physics(), 25.0), 25.0, 25.0}), 1.0);
}

TEST(Support, GateIsNoSteeperThanItsRampsAndBetweenZeroAndOne) {
  const SupportBlend b = blend_of(standstill_and_cruise(), 1.0, box_of(standstill_and_cruise()));
  const auto steepest = b.support.max_slopes();
  EXPECT_LE(steepest[0], 1.0 / b.support.ramp_v() * (1 + 1e-12));
  EXPECT_LE(steepest[1], 1.0 / b.support.ramp_z() * (1 + 1e-12));
  EXPECT_GT(steepest[1], 0.0);
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> V(-5, 60), Z(-20, 20);
  for (int i = 0; i < 2000; ++i) {
    const double e = b.support.gate(V(rng), Z(rng));
    ASSERT_GE(e, 0.0);
    ASSERT_LE(e, 1.0);
  }
}

// A rational learned model that disagrees with the physics (a monotone racer-m network in double).
NetModel monotone_net(unsigned seed) {
  NetSpec spec = test::small_spec(1, 6, 5, 4, 4, false);
  spec.monotone = true;
  NetWeights w = test::random_weights(spec, seed, 3.0);
  project_monotone(w);
  return NetModel("racer-m", spec, w, NetPrecision::kDouble);
}

TEST(SupportBlend, LearnedInsideWithinTheBandAndThePhysicsOutside) {
  const Rows rows = standstill_and_cruise();
  const SupportBlend b = blend_of(rows, 1.0, box_of(rows));
  const SupportBlendModel m(monotone_net(3).clone(), b);
  const NetModel bare = monotone_net(3);
  const EnvelopePolicy policy(b.envelope);
  const std::size_t H = static_cast<std::size_t>(m.history_length());
  auto window = [&](CfState x) { return std::vector<CfState>(H, x); };
  // Inside: the learned command, held within +-B of the gap law, under the set-speed law.
  const CfState inside{acc_equilibrium_gap(physics(), 25.0) + 1.0, 25.0, 25.2};
  std::vector<CfState> w = window(inside);
  std::vector<CfState> fed = w;
  policy.feed(std::span<CfState>(fed));
  const double z = acc_gap_law(physics(), inside.s, inside.v, inside.r());
  const double expect = acc_arbitrate(physics(), std::clamp(bare.acceleration(fed), z - 1.0, z + 1.0), inside.s,
                                      inside.v, inside.r());
  EXPECT_DOUBLE_EQ(m.acceleration(w), expect);
  // Outside (the cut-in): exactly the car's ACC law at the true state.
  const CfState cut_in{3.0, 30.0, 30.0};
  EXPECT_DOUBLE_EQ(m.acceleration(window(cut_in)), acc_acceleration(physics(), 3.0, 30.0, 0.0));
  std::vector<double> share(1);
  m.learned_shares(std::span<const CfState>(&cut_in, 1), share);
  EXPECT_EQ(share[0], 0.0);
  m.learned_shares(std::span<const CfState>(&inside, 1), share);
  EXPECT_EQ(share[0], 1.0);
  // The batch is the single call, vehicle by vehicle.
  std::vector<CfState> both = window(inside);
  for (const CfState& x : window(cut_in)) both.push_back(x);
  std::vector<double> out(2);
  m.acceleration_batch(both, out);
  EXPECT_DOUBLE_EQ(out[0], m.acceleration(window(inside)));
  EXPECT_DOUBLE_EQ(out[1], m.acceleration(window(cut_in)));
  // A set speed carried by the state (SUMO's road) is the law's, in the blend too: an open road
  // at 30 m/s, the physics' calibrated v_set below it.
  CfState open{150.0, 30.0, 35.0};
  open.set_speed = physics().v_set + 10.0;
  EXPECT_DOUBLE_EQ(m.acceleration(window(open)), acc_acceleration(physics(), 150.0, 30.0, 5.0, open.set_speed));
  EXPECT_NE(m.acceleration(window(open)), acc_acceleration(physics(), 150.0, 30.0, 5.0));
}

TEST(SupportBlend, RationalAcrossTheSupportsEdge) {
  // Central differences of the blended command along each coordinate of the current state, at
  // random states, many on the ramps of the support's edge where the gate is neither 0 nor 1.
  const Rows rows = standstill_and_cruise();
  for (double band : {0.5, 1.0, 2.0}) {
    const SupportBlend b = blend_of(rows, band, box_of(rows));
    for (unsigned seed : {1u, 2u, 5u}) {
      const SupportBlendModel m(monotone_net(seed).clone(), b);
      // racer-m is rational in the current state for any fixed history: the past rows stay.
      std::vector<CfState> win = test::random_states(static_cast<std::size_t>(m.history_length()), seed + 100);
      auto a = [&](double s, double v, double r) {
        win.back() = CfState{s, v, v + r};
        return m.acceleration(win);
      };
      const double h = 1e-4;
      std::mt19937 rng(seed);
      std::uniform_real_distribution<double> S(1, 80), V(0, 40), R(-4, 4);
      int gate_between = 0;
      for (int i = 0; i < 4000; ++i) {
        const double s = S(rng), v = V(rng), r = R(rng);
        const double e = b.gate({s, v, v + r});
        if (e > 0 && e < 1) ++gate_between;
        ASSERT_LE((a(s, v + h, r) - a(s, v - h, r)) / (2 * h), 1e-7) << "da/dv at " << s << " " << v << " " << r;
        ASSERT_GE((a(s + h, v, r) - a(s - h, v, r)) / (2 * h), -1e-7) << "da/ds at " << s << " " << v << " " << r;
        ASSERT_GE((a(s, v, r + h) - a(s, v, r - h)) / (2 * h), -1e-7) << "da/dr at " << s << " " << v << " " << r;
      }
      EXPECT_GT(gate_between, 100) << "the probe must visit the edge's ramps";
    }
  }
}

TEST(SupportBlend, WhereTheLearnedPartReadsAClampedStateItIsNeverBolderThanTheLaw) {
  // Above the envelope's v_max the learned part reads v_max, i.e. a slower car: rational, it then
  // accelerates more than at the true speed. The band's upper edge is closed there.
  const Rows rows = standstill_and_cruise();
  const SupportBlend b = blend_of(rows, 1.0, box_of(rows));
  const SupportBlendModel m(monotone_net(3).clone(), b);
  const std::size_t H = static_cast<std::size_t>(m.history_length());
  int checked = 0;
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> S(5, 60), R(-0.4, 0.4), dV(1.0, 12.0);
  for (int i = 0; i < 500; ++i) {
    const double v = b.envelope.v_max + dV(rng), s = S(rng), r = R(rng);
    const CfState x{s, v, v + r};
    const double law = acc_acceleration(physics(), s, v, r);
    EXPECT_LE(m.acceleration(std::vector<CfState>(H, x)), law + 1e-12) << s << " " << v << " " << r;
    if (b.gate(x) > 0) ++checked;
  }
  EXPECT_GT(checked, 100) << "states where the support alone would still give the learned part authority";
  // Inside the envelope the upper edge is open as before.
  EXPECT_EQ(b.bolder_factor({acc_equilibrium_gap(physics(), 25.0), 25.0, 25.0}), 1.0);
}

nlohmann::json blended_doc(const SupportBlendModel& m) { return model_to_json(m, nlohmann::json::object()); }

// A racer-m in the precision model files load as (fp32), blended over standstill_and_cruise().
SupportBlendModel blended_racer_m() {
  const Rows rows = standstill_and_cruise();
  const NetModel net = monotone_net(4);
  return SupportBlendModel(std::make_unique<NetModel>("racer-m", net.spec(), net.weights()), blend_of(rows, 1.0, box_of(rows)));
}

TEST(SupportBlend, ModelFileRoundTripsAndRefusesAGateSteeperThanTheGuarantee) {
  const SupportBlendModel m = blended_racer_m();
  const nlohmann::json doc = blended_doc(m);
  ASSERT_TRUE(doc.contains("blend"));
  const LoadedModel back = model_from_json(doc, "blend.json");
  EXPECT_EQ(back.model->kind(), "racer-m");
  EXPECT_TRUE(back.model->defined_everywhere());
  for (const CfState& x : test::random_states(50, 9)) {
    const std::vector<CfState> win(static_cast<std::size_t>(m.history_length()), x);
    EXPECT_DOUBLE_EQ(back.model->acceleration(win), m.acceleration(win));
  }
  auto error = [](const nlohmann::json& d) -> std::string {
    try {
      model_from_json(d, "blend.json");
    } catch (const InputError& e) {
      return e.what();
    }
    return "(no error)";
  };
  nlohmann::json steep = doc;
  steep["blend"]["support"]["ramp_z"] = 0.1;  // a gate that closes within 0.1 m/s^2: too steep for B = 1
  EXPECT_NE(error(steep).find("blend.support.ramp_z"), std::string::npos) << error(steep);
  nlohmann::json no_time_gap = doc;
  no_time_gap["blend"]["physics"]["params"]["T"] = 0.0;
  EXPECT_NE(error(no_time_gap).find("blend.physics.params.T"), std::string::npos) << error(no_time_gap);
  nlohmann::json physical = doc;
  physical["kind"] = "ovrv";
  physical["params"] = {{"k1", 0.1}, {"k2", 0.3}, {"eta", 5}, {"tau", 1.2}};
  EXPECT_NE(error(physical).find("blend"), std::string::npos) << error(physical);
}

TEST(SupportBlend, HostileGridsAreRefusedOrLoad) {
  const SupportBlendModel m = blended_racer_m();
  const nlohmann::json doc = blended_doc(m);
  // An axis of no cell at all (its range below one step) would have the gate read outside its nodes.
  nlohmann::json empty_axis = doc;
  empty_axis["blend"]["support"]["v"] = {0, 1e-7, 1};
  empty_axis["blend"]["support"]["cells"] = nlohmann::json::array();
  EXPECT_THROW(model_from_json(empty_axis, "b.json"), InputError);
  // The largest grid with a ramp that reaches every cell from every node: still a quick load
  // (the distance field is separable), and the gate as flat as allowed is accepted.
  nlohmann::json wide = doc;
  wide["blend"]["support"]["v"] = {0, 200, 1};
  wide["blend"]["support"]["z"] = {-125, 125, 0.25};
  wide["blend"]["support"]["ramp_v"] = 1e6;
  wide["blend"]["support"]["ramp_z"] = 1e6;
  nlohmann::json cells = nlohmann::json::array();
  for (int iv = 0; iv < 200; iv += 3) cells.push_back({iv, iv % 1000, iv % 1000 + 2});
  wide["blend"]["support"]["cells"] = cells;
  const LoadedModel loaded = model_from_json(wide, "b.json");
  EXPECT_TRUE(loaded.model->defined_everywhere());
}

TEST(Support, GateIsTheDistanceToTheNearestOccupiedCell) {
  // The separable distance field against the definition, node by node, on random grids.
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> V(0, 20), Z(-3, 3), U(0, 1);
  for (int trial = 0; trial < 5; ++trial) {
    std::vector<double> v, z;
    for (int i = 0; i < 40; ++i) {
      v.push_back(V(rng));
      z.push_back(Z(rng));
    }
    SupportGridSpec spec;
    spec.v_hi = 20;
    spec.z_lo = -4;
    spec.z_hi = 4;
    spec.min_count = 1;
    const double ramp_v = 1 + 5 * U(rng), ramp_z = 0.3 + 2 * U(rng);
    const SupportGrid g = SupportGrid::from_samples(spec, v, z, ramp_v, ramp_z);
    for (int a = 0; a <= 20; ++a)
      for (int b = 0; b <= 32; ++b) {
        const double vn = a * 1.0, zn = -4 + b * 0.25;
        double d = std::numeric_limits<double>::infinity();
        for (int iv = 0; iv < 20; ++iv)
          for (int iz = 0; iz < 32; ++iz) {
            const double cv = iv + 0.5, cz = -4 + (iz + 0.5) * 0.25;
            if (!g.occupied(cv, cz)) continue;
            const double dv = std::max({0.0, iv - vn, vn - (iv + 1.0)}) / ramp_v;
            const double dz = std::max({0.0, (-4 + iz * 0.25) - zn, zn - (-4 + (iz + 1) * 0.25)}) / ramp_z;
            d = std::min(d, std::max(dv, dz));
          }
        ASSERT_NEAR(g.gate(vn, zn), std::max(0.0, 1.0 - d), 1e-12) << trial << " " << vn << " " << zn;
      }
  }
}

TEST(SupportBlend, StreamingStepsAreTheWindowCalls) {
  // racer-s blended: the state is started and advanced on the clamped rows, the command blended at
  // the true current state, so a step after start_states is exactly the window call.
  const Rows rows = standstill_and_cruise();
  NetSpec spec = test::small_spec(1, 6, 5, 4, 4, false);
  spec.monotone = true;
  spec.streaming = true;
  NetWeights w = test::random_weights(spec, 8, 3.0);
  project_monotone(w);
  const SupportBlendModel m(std::make_unique<NetModel>("racer-s", spec, w, NetPrecision::kDouble),
                            blend_of(rows, 1.0, box_of(rows)));
  ASSERT_TRUE(m.recurrent());
  const std::size_t H = static_cast<std::size_t>(m.history_length());
  const auto states = test::random_states(H * 4, 12);  // 4 windows
  std::vector<double> window_out(4), step_out(4);
  m.acceleration_batch(states, window_out);
  std::vector<std::vector<double>> buf(4, std::vector<double>(m.recurrent_size()));
  std::vector<double*> ptr;
  std::vector<const double*> cptr;
  std::vector<CfState> current;
  for (std::size_t i = 0; i < 4; ++i) {
    ptr.push_back(buf[i].data());
    cptr.push_back(buf[i].data());
    current.push_back(states[i * H + H - 1]);
  }
  m.start_states(states, ptr);
  m.step_accelerations(current, cptr, step_out);
  for (std::size_t i = 0; i < 4; ++i) EXPECT_NEAR(step_out[i], window_out[i], 1e-12) << i;
}

}  // namespace
}  // namespace racer
