// Ceres calibration: parameter recovery on noise-free data from known laws, both objectives, the
// bounds and multi-start, bad requests; and (where the real data is present) the issue's
// acceptance on four OpenACC files against the SciPy yardstick.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <ostream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "calibrate/calibrate.h"
#include "calibrate/physical_laws.h"
#include "calibrate/sumo_vtype.h"
#include "common/error.h"
#include "data/dataset.h"
#include "data/readers.h"
#include "eval/closed_loop.h"
#include "eval/sim_data.h"

namespace racer {
namespace {

const OvrvParams kTrueOvrv{0.08, 0.4, 4.0, 1.3};

Trajectory ovrv_data(Integrator method = Integrator::kPaperEuler) {
  const OvrvParams p = kTrueOvrv;
  return testing::simulate_follower(
      [p](double s, double v, double vl) { return ovrv_acceleration(p.k1, p.k2, p.eta, p.tau, s, v, vl - v); },
      5000, 24.0, 15.0, method);
}

void expect_within_1pct(const CalibrationResult& r, const std::vector<double>& truth) {
  ASSERT_EQ(r.params.size(), truth.size());
  for (std::size_t i = 0; i < truth.size(); ++i) {
    EXPECT_NEAR(r.params[i], truth[i], 0.01 * std::abs(truth[i])) << r.kind << " " << to_string(r.objective) << " "
                                                                   << r.names[i];
  }
}

TEST(CalibrateOvrv, RecoversKnownParametersWithBothObjectives) {
  const Trajectory d = ovrv_data();
  const auto a = target_acceleration(d, 1);
  const std::vector<double> truth{kTrueOvrv.k1, kTrueOvrv.k2, kTrueOvrv.eta, kTrueOvrv.tau};
  for (Objective obj : {Objective::kAccel, Objective::kTrajectory}) {
    const CalibrationResult r = calibrate("ovrv", obj, d, a, 1, 0, 4000);
    expect_within_1pct(r, truth);
    EXPECT_LT(r.rmse, 1e-6) << to_string(obj);
    EXPECT_EQ(r.names, (std::vector<std::string>{"k1", "k2", "eta", "tau"}));
    EXPECT_GT(r.iterations, 0);
    ASSERT_TRUE(r.model);
    EXPECT_EQ(r.model->kind(), "ovrv");
  }
}

TEST(CalibrateOvrv, TrajectoryObjectiveIsTheEvaluatorsSpacingError) {
  // Data from the SUMO integrator, calibrated with the paper's: the fit cannot be exact, and its
  // reported RMSE must equal what the evaluator measures for the returned model.
  const Trajectory d = ovrv_data(Integrator::kSumoEuler);
  const auto a = target_acceleration(d, 1);
  CalibrationOptions o;
  o.integrator = Integrator::kPaperEuler;
  const CalibrationResult r = calibrate("ovrv", Objective::kTrajectory, d, a, 1, 0, 3000, o);
  const ClosedLoopResult cl = closed_loop(*r.model, d, a, 0, 3000);
  EXPECT_NEAR(r.rmse, cl.spacing_rmse, 1e-9 + 1e-9 * cl.spacing_rmse);
  EXPECT_EQ(r.residuals, cl.steps);
  // ...and with the matching integrator the fit is exact again.
  o.integrator = Integrator::kSumoEuler;
  const CalibrationResult exact = calibrate("ovrv", Objective::kTrajectory, d, a, 1, 0, 3000, o);
  EXPECT_LT(exact.rmse, 1e-6);
  EXPECT_LT(exact.rmse, r.rmse);
}

TEST(CalibrateOvrv, RespectsTheBounds) {
  // A follower whose standstill gap is beyond the eta bound of 60 m: the fit must stop at it.
  const Trajectory d = testing::simulate_follower(
      [](double s, double v, double vl) { return ovrv_acceleration(0.08, 0.4, 70.0, 1.3, s, v, vl - v); }, 3000,
      90.0, 15.0);
  const auto a = target_acceleration(d, 1);
  const CalibrationResult r = calibrate("ovrv", Objective::kAccel, d, a, 1, 0, 3000);
  for (std::size_t i = 0; i < r.params.size(); ++i) {
    EXPECT_GE(r.params[i], OvrvLaw::kLower[i]);
    EXPECT_LE(r.params[i], OvrvLaw::kUpper[i]);
  }
  EXPECT_DOUBLE_EQ(r.params[2], 60.0);
}

TEST(CalibrateIdm, RecoversKnownParametersFromTheAccelObjective) {
  const IdmParams p{30.0, 1.2, 3.0, 1.2, 2.0, 4.0};
  const Trajectory d = testing::simulate_follower(
      [p](double s, double v, double vl) { return idm_acceleration(p.v0, p.T, p.s0, p.a, p.b, p.delta, s, v, vl - v); },
      5000, 25.0, 15.0);
  const auto a = target_acceleration(d, 1);
  const CalibrationResult r = calibrate("idm", Objective::kAccel, d, a, 1, 0, 4000);
  expect_within_1pct(r, {p.v0, p.T, p.s0, p.a, p.b});
  EXPECT_LT(r.rmse, 1e-6);
}

TEST(CalibrateGipps, FitsDataFromGippsExactly) {
  const GippsParams p{1.5, 3.0, 3.5, 30.0, 0.9, 4.0};
  const Trajectory d = testing::simulate_follower(
      [p](double s, double v, double vl) { return gipps_acceleration(p.a, p.b, p.b_hat, p.v0, p.tau, p.s0, s, v, vl); },
      5000, 25.0, 15.0);
  const auto a = target_acceleration(d, 1);
  const CalibrationResult r = calibrate("gipps", Objective::kAccel, d, a, 1, 0, 4000);
  // Gipps switches between its free-road and its safe speed; only the parameters of the branch
  // the data visits are identified, so the test asserts the fit, not every parameter.
  EXPECT_LT(r.rmse, 1e-3);
  const CalibrationResult traj = calibrate("gipps", Objective::kTrajectory, d, a, 1, 0, 4000);
  EXPECT_LT(traj.rmse, 0.05);
}

TEST(CalibrateAcc, RecoversTheGapLawFromItsOwnData) {
  AccParams truth;
  truth.T = 1.4;
  truth.s0 = 3.0;
  truth.k_s = 0.15;
  truth.k_v = 0.45;
  truth.k_ca_s = 0.2;
  truth.k_ca_v = 0.3;
  truth.v_set = 40.0;  // never reached behind this leader: the gap law drives throughout
  truth.a_max = 3.5;
  truth.b_max = 8.0;
  const Trajectory d = testing::simulate_follower(
      [truth](double s, double v, double vl) { return acc_acceleration(truth, s, v, vl - v); }, 6000, 20.0, 12.0);
  const auto a = target_acceleration(d, 1);
  const CalibrationResult r = calibrate("acc", Objective::kTrajectory, d, a, 1, 0, 5000);
  const AccParams got = AccLaw::params(r.params.data());
  EXPECT_NEAR(got.T, truth.T, 0.02 * truth.T);
  EXPECT_NEAR(got.s0, truth.s0, 0.05 * truth.s0);
  EXPECT_NEAR(got.k_s, truth.k_s, 0.05 * truth.k_s);
  EXPECT_NEAR(got.k_v, truth.k_v, 0.05 * truth.k_v);
  EXPECT_LT(r.rmse, 0.05);  // m: the fixed limits come from the data's percentiles, not the truth
  EXPECT_EQ(r.model->kind(), "acc");
  // The box is recorded with the fit, the data's own ranges in it.
  EXPECT_EQ(r.bounds.at("k_set").at("fixed"), 0.4);
  const double v_top = *std::max_element(d.v.begin(), d.v.begin() + 5000);
  EXPECT_GE(r.bounds.at("v_set").at(0).get<double>(), v_top - 1e-12);
  // The set speed is never reached here, so the data does not identify it: the fit starts at the
  // lowest one the data allows, the fastest speed seen, and raises it only as far as the speed law
  // would otherwise cut the data's accelerations near that speed (not to an invented margin above
  // it, which made ten copies of a car outrun their lead), never beyond that + 5 m/s.
  EXPECT_GE(got.v_set, v_top - 1e-9);
  EXPECT_LT(got.v_set, v_top + 2.5);
  EXPECT_LE(r.bounds.at("v_set").at(1).get<double>(), v_top + 5.0 + 1e-12);
}

TEST(CalibrateAcc, NoTimeGapCanComeOutEvenWhereOvrvFitsNone) {
  // A follower that keeps the same gap at every speed (OVRV with tau = 0, what OpenACC fits often
  // give): OVRV's calibration returns tau = 0; the ACC law's cannot go below its data-derived bound.
  const OvrvParams no_gap{0.1, 0.4, 15.0, 0.0};
  const Trajectory d = testing::simulate_follower(
      [no_gap](double s, double v, double vl) {
        return ovrv_acceleration(no_gap.k1, no_gap.k2, no_gap.eta, no_gap.tau, s, v, vl - v);
      },
      5000, 15.0, 15.0);
  const auto a = target_acceleration(d, 1);
  const CalibrationResult ovrv = calibrate("ovrv", Objective::kTrajectory, d, a, 1, 0, 4000);
  EXPECT_NEAR(ovrv.params[3], 0.0, 1e-6);
  const CalibrationResult acc = calibrate("acc", Objective::kTrajectory, d, a, 1, 0, 4000);
  const AccParams got = AccLaw::params(acc.params.data());
  EXPECT_GE(got.T, 0.5);
  EXPECT_GE(got.k_s, 0.02);
  EXPECT_GE(got.k_v, 0.05);
  EXPECT_GE(acc.bounds.at("T").at(0).get<double>(), 0.5);
}

TEST(SumoVtype, AccFitBecomesSumosAccModelWithItsGainsOnSumosModes) {
  AccParams p;
  p.T = 1.1;
  p.s0 = 7.0;
  p.k_s = 0.12;
  p.k_v = 0.3;
  p.k_ca_s = 0.2;
  p.k_ca_v = 0.25;
  const std::string xml = sumo_vtype_xml("acc", acc_params_to_json(p), "bmw");
  for (const char* want : {"id=\"bmw\"", "carFollowModel=\"ACC\"", "tau=\"1.1\"", "length=\"5\"",
                           "minGap=\"2\"",  // s0 - length: SUMO's ACC adds the car's length (measured)
                           "gapControlGainSpace=\"0.12\"", "gapClosingControlGainSpeed=\"0.3\"",
                           "collisionAvoidanceGainSpace=\"0.32\"", "collisionAvoidanceGainSpeed=\"0.55\"",
                           "speedControlGain=\"-0.4\""}) {
    EXPECT_NE(xml.find(want), std::string::npos) << want << " in " << xml;
  }
  p.s0 = 3.0;  // shorter than the car: minGap cannot go below 0
  EXPECT_NE(sumo_vtype_xml("acc", acc_params_to_json(p), "x").find("minGap=\"0\""), std::string::npos);
  EXPECT_THROW(sumo_vtype_xml("ovrv", nlohmann::json::object(), "x"), std::invalid_argument);
  const std::string file = sumo_additional_xml(xml, "a -- comment");
  EXPECT_EQ(file.find("a -- comment"), std::string::npos);  // "--" is not allowed inside an XML comment
  EXPECT_NE(file.find("<additional>"), std::string::npos);
}

TEST(Calibrate, MultiStartKeepsTheBestStart) {
  const Trajectory d = ovrv_data(Integrator::kSumoEuler);
  const auto a = target_acceleration(d, 1);
  const CalibrationResult r = calibrate("ovrv", Objective::kTrajectory, d, a, 1, 0, 3000);
  ASSERT_EQ(r.starts.size(), OvrvLaw::starts().size() + 1);  // + the accel fit
  for (const auto& s : r.starts) {
    if (s.usable) {
      EXPECT_LE(r.cost, s.cost);
    }
  }
}

TEST(Calibrate, RejectsBadRequests) {
  const Trajectory d = ovrv_data();
  const auto a = target_acceleration(d, 1);
  EXPECT_THROW(calibrate("lstm", Objective::kAccel, d, a, 1, 0, 1000), InputError);
  EXPECT_THROW(parse_objective("spacing"), InputError);
  EXPECT_EQ(parse_objective("trajectory"), Objective::kTrajectory);
  CalibrationOptions o;
  o.starts = {{0.1, 0.2}};
  EXPECT_THROW(calibrate("ovrv", Objective::kAccel, d, a, 1, 0, 1000, o), InputError);
  EXPECT_THROW(calibrate("ovrv", Objective::kTrajectory, d, a, 1, 0, 8), InputError);
}

// ---------------------------------------------------------------------------------------------
// Real data: the issue's acceptance on four OpenACC ZalaZone files.

struct Yardstick {
  const char* file;
  double scipy_traj_test_s;   // SciPy, test-split closed-loop spacing RMSE, m (issue 2 table)
  double scipy_accel_test_s;
};

// The file name, not the struct's bytes (a pointer), in gtest's parameter printout and ctest's names.
void PrintTo(const Yardstick& y, std::ostream* os) { *os << y.file; }

class RealOpenAcc : public ::testing::TestWithParam<Yardstick> {};

TEST_P(RealOpenAcc, TrajectoryFitBeatsAccelFitInClosedLoop) {
  const std::filesystem::path path = std::filesystem::path(RACER_SHARED_DATA) / "openacc_zalazone" / GetParam().file;
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "real data absent: " << path;
  const Trajectory d = read_trajectory(path);
  const int k = target_steps(d, 0.1);
  const auto a = target_acceleration(d, k);
  const SplitRows split = chronological_split(d.size());
  const CalibrationResult acc = calibrate("ovrv", Objective::kAccel, d, a, k, 0, split.train_end);
  const CalibrationResult traj = calibrate("ovrv", Objective::kTrajectory, d, a, k, 0, split.train_end);
  const ClosedLoopResult acc_train = closed_loop(*acc.model, d, a, 0, split.train_end);
  const ClosedLoopResult traj_train = closed_loop(*traj.model, d, a, 0, split.train_end);
  const ClosedLoopResult acc_test = closed_loop(*acc.model, d, a, split.val_end, d.size());
  const ClosedLoopResult traj_test = closed_loop(*traj.model, d, a, split.val_end, d.size());
  std::printf("%-34s train CL s RMSE: traj %.3f accel %.3f | test CL s RMSE: traj %.3f (SciPy %.2f) accel %.3f "
              "(SciPy %.2f)\n",
              GetParam().file, traj_train.spacing_rmse, acc_train.spacing_rmse, traj_test.spacing_rmse,
              GetParam().scipy_traj_test_s, acc_test.spacing_rmse, GetParam().scipy_accel_test_s);
  // What the trajectory objective minimises must come out lower than for the accel fit.
  EXPECT_LT(traj_train.spacing_rmse, acc_train.spacing_rmse);
  // Multi-start must not lose to SciPy's starting point x0 on its own.
  CalibrationOptions x0_only;
  x0_only.starts = {{0.1, 0.3, 5.0, 1.5}};
  x0_only.start_from_accel_fit = false;
  const CalibrationResult from_x0 = calibrate("ovrv", Objective::kTrajectory, d, a, k, 0, split.train_end, x0_only);
  EXPECT_LE(traj.cost, from_x0.cost * (1.0 + 1e-9));
  // The accel fit on the train rows is SciPy's problem with a unique optimum: the test-split
  // closed loop must land where SciPy's did (same protocol, same data).
  EXPECT_NEAR(acc_test.spacing_rmse, GetParam().scipy_accel_test_s, 0.03);
  // The trajectory fit is SciPy's trajectory problem (one rollout over the train split, the same
  // bounds): its test-split closed loop must land where SciPy's did too. That objective is not
  // convex, so this also says that multi-start found SciPy's basin. Same tolerance as above: the
  // yardstick is given to 0.01 m, and the largest gap measured here is 0.025 m (BMW L, both fits).
  EXPECT_NEAR(traj_test.spacing_rmse, GetParam().scipy_traj_test_s, 0.03);
  EXPECT_FALSE(traj_test.crash);
}

INSTANTIATE_TEST_SUITE_P(Issue2, RealOpenAcc,
                         ::testing::Values(Yardstick{"dyn_p01_S_pos2_BMW_I3.csv", 1.23, 1.24},
                                           Yardstick{"dyn_p02_L_pos2_BMW_I3.csv", 3.36, 2.63},
                                           Yardstick{"dyn_p01_S_pos5_TESLA_MODELX.csv", 1.02, 1.24},
                                           Yardstick{"dyn_p02_L_pos5_TESLA_MODELX.csv", 1.80, 1.88}),
                         [](const ::testing::TestParamInfo<Yardstick>& param) {
                           std::string name = param.param.file;
                           name = name.substr(0, name.size() - 4);  // drop ".csv"
                           for (char& c : name) {
                             if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
                           }
                           return name;
                         });

}  // namespace
}  // namespace racer
