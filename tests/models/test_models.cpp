// The physical models: known values of each law, the templated law under Ceres Jets (the
// derivatives calibration relies on), parameter validation and the model-file round trip.
#include <cmath>
#include <vector>

#include <ceres/jet.h>
#include <gtest/gtest.h>

#include "common/error.h"
#include "models/gipps.h"
#include "models/idm.h"
#include "models/ovrv.h"
#include "runtime/model_file.h"

namespace racer {
namespace {

double accel(const CarFollowingModel& m, double s, double v, double vl) {
  const CfState x{s, v, vl};
  return m.acceleration(std::span<const CfState>(&x, 1));
}

TEST(Ovrv, KnownValue) {
  const OvrvModel m(OvrvParams{0.1, 0.3, 5.0, 1.5});
  EXPECT_NEAR(accel(m, 30.0, 10.0, 12.0), 0.1 * (30.0 - 5.0 - 15.0) + 0.3 * 2.0, 1e-12);
}

TEST(Idm, FreeRoadEquilibriumAndBraking) {
  const IdmParams p{30.0, 1.5, 2.0, 1.0, 1.5, 4.0};
  const IdmModel m(p);
  // Free road (huge gap): a = a_max (1 - (v/v0)^4).
  EXPECT_NEAR(accel(m, 1e7, 15.0, 15.0), 1.0 * (1.0 - std::pow(0.5, 4)), 1e-9);
  // At v = v0 on a free road the model neither speeds up nor slows down.
  EXPECT_NEAR(accel(m, 1e7, 30.0, 30.0), 0.0, 1e-9);
  // Same speeds, gap = desired gap s* = s0 + v T: a = a_max (1 - (v/v0)^4 - 1).
  const double v = 15.0, s_star = 2.0 + 15.0 * 1.5;
  EXPECT_NEAR(accel(m, s_star, v, v), -std::pow(0.5, 4), 1e-12);
  // Approaching (r < 0) raises s* by v |r| / (2 sqrt(a b)).
  const double s_dyn = s_star + 15.0 * 3.0 / (2.0 * std::sqrt(1.5));
  EXPECT_NEAR(accel(m, 20.0, v, 12.0), 1.0 * (1.0 - std::pow(0.5, 4) - std::pow(s_dyn / 20.0, 2)), 1e-12);
  // Pulling away fast: the dynamic part is clamped at 0 (SUMO's form), s* = s0.
  EXPECT_NEAR(accel(m, 10.0, 1.0, 30.0), 1.0 * (1.0 - std::pow(1.0 / 30.0, 4) - std::pow(2.0 / 10.0, 2)), 1e-12);
}

TEST(Gipps, FreeRoadSafeSpeedAndImpossibleCase) {
  const GippsParams p{1.5, 3.0, 3.5, 30.0, 0.8, 4.0};
  const GippsModel m(p);
  // Free road: the acceleration branch, (v_acc - v) / tau = 2.5 a (1 - v/v0) sqrt(0.025 + v/v0).
  EXPECT_NEAR(accel(m, 1e6, 15.0, 15.0), 2.5 * 1.5 * 0.5 * std::sqrt(0.525), 1e-12);
  // Close behind: the safe speed.
  const double s = 12.0, v = 15.0, vl = 13.0;
  const double v_safe = -3.0 * 0.8 + std::sqrt(9.0 * 0.64 + 3.0 * (2.0 * (s - 4.0) - v * 0.8 + vl * vl / 3.5));
  EXPECT_NEAR(accel(m, s, v, vl), (v_safe - v) / 0.8, 1e-12);
  // Gap already below the jam gap at speed: negative radicand -> hardest braking, finite.
  const double a = accel(m, 1.0, 25.0, 0.0);
  EXPECT_TRUE(std::isfinite(a));
  EXPECT_NEAR(a, (-3.0 * 0.8 - 25.0) / 0.8, 1e-12);
}

// The Jet derivative of each law equals a central difference: calibration's gradients are right.
template <class F>
void expect_jet_matches_difference(F law, std::vector<double> p, double s, double v, double vl) {
  using J = ceres::Jet<double, 8>;
  std::vector<J> pj;
  for (std::size_t i = 0; i < p.size(); ++i) pj.emplace_back(p[i], static_cast<int>(i));
  const J out = law(pj.data(), J(s), J(v), J(vl));
  for (std::size_t i = 0; i < p.size(); ++i) {
    const double h = 1e-6 * std::max(1.0, std::abs(p[i]));
    auto plus = p, minus = p;
    plus[i] += h;
    minus[i] -= h;
    const double fd = (law(plus.data(), s, v, vl) - law(minus.data(), s, v, vl)) / (2.0 * h);
    EXPECT_NEAR(out.v[static_cast<int>(i)], fd, 1e-5 * std::max(1.0, std::abs(fd))) << "parameter " << i;
  }
}

TEST(Laws, JetDerivativesMatchFiniteDifferences) {
  auto idm = [](const auto* p, auto s, auto v, auto vl) { return idm_acceleration(p[0], p[1], p[2], p[3], p[4], 4.0, s, v, vl - v); };
  expect_jet_matches_difference(idm, {30.0, 1.5, 2.0, 1.0, 1.5}, 20.0, 15.0, 12.0);
  auto gipps = [](const auto* p, auto s, auto v, auto vl) {
    return gipps_acceleration(p[0], p[1], p[2], p[3], p[4], p[5], s, v, vl);
  };
  expect_jet_matches_difference(gipps, {1.5, 3.0, 3.5, 30.0, 0.8, 4.0}, 12.0, 15.0, 13.0);  // safe branch
  expect_jet_matches_difference(gipps, {1.5, 3.0, 3.5, 30.0, 0.8, 4.0}, 200.0, 15.0, 15.0);  // free branch
  auto ovrv = [](const auto* p, auto s, auto v, auto vl) { return ovrv_acceleration(p[0], p[1], p[2], p[3], s, v, vl - v); };
  expect_jet_matches_difference(ovrv, {0.1, 0.3, 5.0, 1.5}, 20.0, 15.0, 12.0);
}

TEST(ModelFile, PhysicalModelsRoundTripThroughTheRegistry) {
  const IdmModel idm(IdmParams{28.0, 1.1, 2.5, 0.9, 1.7, 4.0});
  const GippsModel gipps(GippsParams{1.4, 2.8, 3.1, 29.0, 0.7, 3.5});
  const OvrvModel ovrv(OvrvParams{0.07, 0.45, 3.0, 1.2});
  for (const CarFollowingModel* m : std::vector<const CarFollowingModel*>{&idm, &gipps, &ovrv}) {
    const LoadedModel back = model_from_json(model_to_json(*m, {{"note", "test"}}), "mem.json");
    ASSERT_TRUE(back.model);
    EXPECT_EQ(back.model->kind(), m->kind());
    EXPECT_EQ(back.model->params_json(), m->params_json());
    EXPECT_EQ(back.meta.at("note"), "test");
    for (double s : {8.0, 25.0, 60.0}) EXPECT_EQ(accel(*back.model, s, 14.0, 13.0), accel(*m, s, 14.0, 13.0));
  }
}

TEST(ModelFile, RejectsImpossibleParametersNamingTheField) {
  nlohmann::json doc = model_to_json(IdmModel(IdmParams{}), {});
  doc["params"]["b"] = -1.0;
  try {
    model_from_json(doc, "bad.json");
    FAIL() << "negative IDM b accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "bad.json");
    EXPECT_EQ(e.field(), "params.b");
  }
  nlohmann::json g = model_to_json(GippsModel(GippsParams{}), {});
  g["params"].erase("tau");
  EXPECT_THROW(model_from_json(g, "bad.json"), InputError);
  g = model_to_json(GippsModel(GippsParams{}), {});
  g["params"]["tau"] = 0.0;
  EXPECT_THROW(model_from_json(g, "bad.json"), InputError);
}

}  // namespace
}  // namespace racer
