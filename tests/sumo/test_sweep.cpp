// racer-sumo sweep: mixed-traffic assignment, the results CSV (resume after a kill, a truncated
// last line), the analytic string stability against OVRV's closed form, and a tiny real sweep
// through the executable (2 penetrations x 2 seeds): determinism, resume, dry-run, report.
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>

#include <gtest/gtest.h>

#include "common/atomic_file.h"
#include "common/error.h"
#include "measure/run_metrics.h"
#include "measure/string_stability.h"
#include "models/ovrv.h"
#include "sim/process.h"
#include "study/mixed.h"
#include "study/sweep.h"
#include "sumo_test_util.h"

namespace racer::sumo {
namespace {

using test::ScratchDir;

std::size_t count_lines(const std::string& text) { return static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n')); }

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> out;
  std::istringstream in(line);
  for (std::string f; std::getline(in, f, ',');) out.push_back(f);
  return out;
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

// The resume key of a user's scenario covers the bytes of every file the scenario reader (the one
// `run` uses) parses: a change in a file only an <include> names is a new key, so resumed rows are
// never reused for another scenario; a missing route file is an error naming it, not a skip.
TEST(SweepResumeKey, CoversIncludedFilesAndAMissingFileIsAnError) {
  ScratchDir dir;
  const auto scen = dir.path() / "s";
  std::filesystem::create_directories(scen / "parts");
  ensure_sumo_home();
  const auto game = std::filesystem::path(std::getenv("SUMO_HOME")) / "tools" / "game";
  std::filesystem::copy_file(game / "ramp" / "ramp.net.xml", scen / "ramp.net.xml");
  std::ofstream(scen / "parts" / "types.rou.xml") << R"(<routes><vType id="passenger" speedDev="0.1"/></routes>)";
  std::ofstream(scen / "r.rou.xml") << R"(<routes><include href="parts/types.rou.xml"/></routes>)";
  std::ofstream(scen / "s.sumocfg") << R"(<configuration><input><net-file value="ramp.net.xml"/>
<route-files value=" r.rou.xml "/></input></configuration>)";
  SweepConfig c;
  c.sumocfg = scen / "s.sumocfg";
  c.from_type = "passenger";
  const std::string name = c.user_scenario_name();
  const std::string before = config_fingerprint(c, name, kHumanModel);
  EXPECT_EQ(config_fingerprint(c, name, kHumanModel), before) << "the same files, the same key";
  std::ofstream(scen / "parts" / "types.rou.xml") << R"(<routes><vType id="passenger" speedDev="0.2"/></routes>)";
  EXPECT_NE(config_fingerprint(c, name, kHumanModel), before) << "the included file changed";
  std::ofstream(scen / "s.sumocfg") << R"(<configuration><input><net-file value="ramp.net.xml"/>
<route-files value="r.rou.xml,gone.rou.xml"/></input></configuration>)";
  try {
    config_fingerprint(c, name, kHumanModel);
    FAIL() << "a missing route file must be an error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("gone.rou.xml"), std::string::npos) << e.what();
  }
}

TEST(SweepMixed, AssignmentHasExactShareAndDependsOnlyOnTheSeed) {
  const auto a = mixed_assignment(22, 0.4, 3);
  EXPECT_EQ(std::count(a.begin(), a.end(), true), 9);  // round(8.8)
  EXPECT_EQ(a, mixed_assignment(22, 0.4, 3));
  EXPECT_NE(a, mixed_assignment(22, 0.4, 4));
  const auto none = mixed_assignment(10, 0.0, 1), all = mixed_assignment(10, 1.0, 1);
  EXPECT_EQ(std::count(none.begin(), none.end(), true), 0);
  EXPECT_EQ(std::count(all.begin(), all.end(), true), 10);
  EXPECT_THROW(mixed_assignment(10, 1.5, 1), InputError);
  MixedTraffic off;
  EXPECT_EQ(off.assignment(4), std::vector<bool>(4, true));
  EXPECT_EQ(flow_index("flow.17"), 17u);
  EXPECT_EQ(flow_index("flow."), std::string::npos);
  EXPECT_EQ(flow_index("v03"), std::string::npos);
}

TEST(SweepMixed, RingAtHalfPenetrationDrivesOnlyTheEquippedAndTypesTheHumans) {
  ScratchDir dir;
  auto model = test::ovrv_through_file(dir.path());
  RingOptions o;
  o.common = test::common_options(dir.path());
  o.common.mixed.enabled = true;
  o.common.mixed.share = 0.5;
  o.common.mixed.seed = 7;
  o.vehicles = 10;
  o.ring.circumference_m = 150.0;
  o.duration_s = 30.0;
  o.perturb_at_s = 5.0;
  const StudyResult r = run_ring(model.get(), o);
  const auto expected = mixed_assignment(10, 0.5, 7);
  ASSERT_EQ(r.traces.size(), 10u);
  for (std::size_t i = 0; i < 10; ++i) {
    EXPECT_EQ(r.traces[i].role, expected[i] ? "controlled" : "human") << i;
    // Controlled vehicles are model-driven (mode 1) after the warm-up; humans are SUMO's (3).
    EXPECT_EQ(r.traces[i].mode.back(), expected[i] ? 1 : 3) << i;
  }
  const std::string routes = read_file(dir.path() / "sumo" / "scenario" / "road.rou.xml");
  EXPECT_NE(routes.find("<vType id=\"human\""), std::string::npos);
  EXPECT_NE(routes.find("sigma=\"0.5\" speedFactor=\"1\" carFollowModel=\"Krauss\""), std::string::npos);
  EXPECT_EQ(r.metrics["equipped"], 5);
}

TEST(SweepStringStability, MatchesOvrvClosedForm) {
  for (const OvrvParams p : {OvrvParams{0.1, 0.8, 5.0, 1.2}, OvrvParams{0.08, 0.4, 4.0, 1.0}}) {
    const OvrvModel m(p);
    for (double v : {5.0, 15.0, 25.0}) {
      const auto pt = string_stability_at(m, v);
      EXPECT_NEAR(pt.s, p.eta + p.tau * v, 1e-6);
      EXPECT_NEAR(pt.f_s, p.k1, 1e-6);
      EXPECT_NEAR(pt.f_v, -p.k1 * p.tau, 1e-6);
      EXPECT_NEAR(pt.f_dv, p.k2, 1e-6);
      const double closed = -(p.k2 * p.tau + p.k1 * p.tau * p.tau / 2.0 - 1.0) / (p.k1 * p.tau * p.tau * p.tau);
      EXPECT_NEAR(pt.lambda2, closed, 1e-5 * std::max(1.0, std::abs(closed)));
      EXPECT_EQ(pt.stable(), p.k2 * p.tau + p.k1 * p.tau * p.tau / 2.0 >= 1.0);
    }
  }
}

TEST(SweepResults, TruncatedLastLineIsIgnoredAndRepaired) {
  ScratchDir dir;
  SweepConfig c;
  c.models = {{kSumoAccModel, ""}};
  const auto csv = dir.path() / "runs.csv";
  EXPECT_TRUE(read_results(csv, c).empty());
  const std::vector<double> values(run_metric_names().size(), 1.5);
  append_result(csv, config_fingerprint(c, "ring", kHumanModel), {{"ring", kHumanModel, 0, 0}, values});
  append_result(csv, config_fingerprint(c, "ring", kSumoAccModel), {{"ring", kSumoAccModel, 50, 0}, values});
  // Another configuration's row stays in the file but is not a result of this sweep.
  append_result(csv, "0000000000000000", {{"ring", kSumoAccModel, 50, 1}, values});
  {
    std::ofstream out(csv, std::ios::app);
    out << config_fingerprint(c, "ring", kSumoAccModel) << ",ring,sumo-acc,50,2,1.5,1.";  // killed mid-write
  }
  auto rows = read_results(csv, c);
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[1].job.key(), "ring:sumo-acc:50:0");
  EXPECT_EQ(rows[1].values, values);
  repair_results(csv);
  const std::string text = read_file(csv);
  EXPECT_EQ(text.back(), '\n');
  EXPECT_EQ(count_lines(text), 4u);  // header + 3 complete rows
  SweepConfig other_ring = c;
  other_ring.ring_duration_s += 1.0;  // a ring setting: the ring rows are not this sweep's
  EXPECT_TRUE(read_results(csv, other_ring).empty());
  SweepConfig other_bottleneck = c;
  other_bottleneck.bottleneck_demand += 1.0;  // another scenario's setting keeps them
  EXPECT_EQ(read_results(csv, other_bottleneck).size(), 2u);
  c.sigma = 0.3;  // a shared setting reuses nothing
  EXPECT_TRUE(read_results(csv, c).empty());
  EXPECT_THROW(parse_job("ring:ovrv:140:0"), InputError);
  EXPECT_THROW(parse_job("highway:ovrv:40:0"), InputError);
  EXPECT_EQ(parse_job("platoon:racer:40:3").key(), "platoon:racer:40:3");
  EXPECT_DOUBLE_EQ(t975(4), 2.776);
}

// The tiny sweep through the executable.
class SweepCli : public ::testing::Test {
 protected:
  std::string base_cmd(const std::filesystem::path& out) const {
    return std::string(RACER_SUMO_CLI) + " sweep --model ovrv=" + model_.string() +
           " --scenarios ring,platoon --penetrations 0,50 --seeds 2 --ring-vehicles 10 --ring-length 150"
           " --ring-duration 30 --platoon-followers 6 --platoon-duration 40 --plot-script none --jobs 2 --out " +
           out.string();
  }
  int run(const std::string& cmd, const std::filesystem::path& log) const {
    const int rc = std::system((cmd + " > " + log.string() + " 2>&1").c_str());
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  }
  void SetUp() override {
    model_ = dir_.path() / "ovrv.json";
    save_model(model_, OvrvModel(test::stable_ovrv()), nlohmann::json::object(), Overwrite::kYes);
  }
  ScratchDir dir_;
  std::filesystem::path model_;
};

TEST_F(SweepCli, RunsResumesAndIsReproducible) {
  const auto a = dir_.path() / "a";
  // 2 scenarios x 2 seeds x (the shared 0 % run + ovrv and sumo-acc at 50 %) = 12 runs.
  const auto dry = dir_.path() / "dry.txt";
  ASSERT_EQ(run(base_cmd(a) + " --dry-run", dry), 0) << read_file(dry);
  const auto commands = lines_of(read_file(dry));
  ASSERT_EQ(commands.size(), 12u) << read_file(dry);
  std::set<std::string> keys;
  for (const auto& cmd : commands) {
    EXPECT_EQ(cmd.find("--dry-run"), std::string::npos);
    const auto at = cmd.find(" --job ");
    ASSERT_NE(at, std::string::npos) << cmd;
    keys.insert(cmd.substr(at + 7));
  }
  EXPECT_EQ(keys.size(), 12u);
  EXPECT_TRUE(keys.count("ring:human:0:0") && keys.count("platoon:sumo-acc:50:1") && keys.count("ring:ovrv:50:1"));

  const auto log = dir_.path() / "log";
  ASSERT_EQ(run(base_cmd(a), log), 0) << read_file(log);
  const std::string full = read_file(a / "runs.csv");
  ASSERT_EQ(count_lines(full), 13u) << full;
  for (const char* f : {"report.md", "aggregate.csv", "string_stability.csv"}) EXPECT_TRUE(std::filesystem::exists(a / f)) << f;
  EXPECT_NE(read_file(a / "report.md").find("## String stability"), std::string::npos);
  EXPECT_NE(read_file(a / "report.md").find("Who drove (learned / own physics / free road / bounded / handed to SUMO)"),
            std::string::npos);
  EXPECT_TRUE(std::filesystem::exists(a / "trajectories" / "ring_ovrv_50_0.csv"));
  {
    // Who drove, per model and road: the five shares of every model run sum to 1; OVRV is a law
    // (own physics, never learned); without a model there is nothing to share out.
    const auto rows_now = lines_of(full);
    const auto header = split_csv(rows_now[0]);
    const auto col = [&](const std::string& name) {
      return static_cast<std::size_t>(std::find(header.begin(), header.end(), name) - header.begin());
    };
    const std::vector<std::string> shares{"learned_share", "own_physics_share", "free_road_share", "safe_speed_bounded_share",
                                          "handed_to_sumo_share"};
    for (const auto& n : shares) ASSERT_LT(col(n), header.size()) << n;
    std::size_t model_rows = 0;
    for (std::size_t r = 1; r < rows_now.size(); ++r) {
      const auto f = split_csv(rows_now[r]);
      double sum = 0.0;
      for (const auto& n : shares) sum += std::stod(f[col(n)]);
      if (f[col("model")] == "ovrv") {
        ++model_rows;
        EXPECT_NEAR(sum, 1.0, 1e-12) << rows_now[r];
        EXPECT_EQ(std::stod(f[col("learned_share")]), 0.0) << rows_now[r];
        EXPECT_GT(std::stod(f[col("own_physics_share")]), 0.5) << rows_now[r];
      } else {
        EXPECT_TRUE(std::isnan(sum)) << rows_now[r];
      }
    }
    EXPECT_EQ(model_rows, 4u);
  }

  // Nothing left to do: the dry run lists nothing, a rerun adds no row.
  ASSERT_EQ(run(base_cmd(a) + " --dry-run", dry), 0);
  EXPECT_EQ(read_file(dry), "");

  // Interrupted: the last three rows never made it and the one before was cut mid-write.
  auto rows = lines_of(full);
  std::string cut = rows[0] + "\n";
  for (std::size_t i = 1; i + 4 < rows.size(); ++i) cut += rows[i] + "\n";
  cut += rows[rows.size() - 4].substr(0, rows[rows.size() - 4].size() / 2);
  write_file_atomically(a / "runs.csv", cut, Overwrite::kYes);
  ASSERT_EQ(run(base_cmd(a), log), 0) << read_file(log);
  EXPECT_NE(read_file(log).find("12 runs, 8 already in"), std::string::npos) << read_file(log);
  const std::string resumed = read_file(a / "runs.csv");
  EXPECT_EQ(count_lines(resumed), 13u) << resumed;
  // Bit for bit the same rows (the order of finishing workers may differ).
  auto sorted = [](std::vector<std::string> v) {
    std::sort(v.begin(), v.end());
    return v;
  };
  EXPECT_EQ(sorted(lines_of(resumed)), sorted(rows));

  // A separate single run of one job reproduces its row exactly.
  const auto b = dir_.path() / "b";
  ASSERT_EQ(run(base_cmd(b) + " --job platoon:ovrv:50:1", log), 0) << read_file(log);
  const auto single = lines_of(read_file(b / "runs.csv"));
  ASSERT_EQ(single.size(), 2u);
  EXPECT_NE(std::find(rows.begin(), rows.end(), single[1]), rows.end()) << single[1];
}

}  // namespace
}  // namespace racer::sumo
