// Replaying a real platoon (racer-sumo platoon --leader <the links' pair files> --models <one per
// follower>): the leader is replayed, the followers start from their measured states, each is driven
// by its own model, and per follower the error against the measured one and the measured vs
// simulated amplification are reported; the first follower (behind the exact leader) agrees with
// the offline closed loop of its link to 1e-6 m. Bad input (a --models list of the wrong length, a
// model trained at another step, a leader file without the needed columns) exits 2 and writes nothing.
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>

#include <gtest/gtest.h>

#include "common/atomic_file.h"
#include "data/readers.h"
#include "eval/closed_loop.h"
#include "eval/sim_data.h"
#include "models/ovrv.h"
#include "runtime/model_file.h"
#include "study/study.h"
#include "sumo_test_util.h"

namespace racer::sumo {
namespace {

using test::ScratchDir;

const racer::testing::Law kLaw = [](double s, double v, double vl) { return 0.1 * (s - 5.0 - 1.2 * v) + 0.8 * (vl - v); };

// Two links of a simulated 3-car platoon as pair files, the second cut 3 rows later (as the OpenACC
// per-follower files are).
std::vector<std::filesystem::path> write_chain(const std::filesystem::path& dir) {
  const Trajectory a = racer::testing::simulate_follower(kLaw, 1400, 25.0, 15.0);
  const Trajectory b = racer::testing::simulate_behind(kLaw, a.v, 22.0, 14.0);
  std::vector<std::filesystem::path> out;
  for (int i = 0; i < 2; ++i) {
    const Trajectory& d = i == 0 ? a : b;
    const std::size_t from = i == 0 ? 0 : 3;
    Trajectory cut;
    cut.dt = 0.1;
    for (std::size_t k = 0; k + from < 1400; ++k) {
      cut.t.push_back(0.1 * static_cast<double>(k));
      cut.vl.push_back(d.vl[k + from]);
      cut.v.push_back(d.v[k + from]);
      cut.s.push_back(d.s[k + from]);
    }
    out.push_back(dir / ("link" + std::to_string(i) + ".csv"));
    write_file_atomically(out.back(), format_pair_csv(cut), Overwrite::kYes);
  }
  return out;
}

std::filesystem::path ovrv_file(const std::filesystem::path& dir, const std::string& name, OvrvParams p,
                                nlohmann::json meta = nlohmann::json::object()) {
  const auto file = dir / name;
  save_model(file, OvrvModel(p), meta, Overwrite::kYes);
  return file;
}

TEST(SumoReplay, FollowersStartMeasuredEachWithItsModelAndTheFirstMatchesTheOfflineLoop) {
  ScratchDir dir;
  const auto files = write_chain(dir.path());
  const LoadedModel m1 = load_model(ovrv_file(dir.path(), "m1.json", {0.1, 0.8, 5.0, 1.2}));
  const LoadedModel m2 = load_model(ovrv_file(dir.path(), "m2.json", {0.15, 0.6, 4.0, 1.0}));
  const LeaderProfile whole = profile_from_files(files, 0.1);
  const LeaderProfile test_part = slice_profile(whole, whole.test_from);
  // Link 0's file has 1400 rows, link 1's 1397 starting 3 rows later, so chain row 0 is row 3 of
  // link 0's file; the test splits (the last 10 %) start at its row 1260 and at link 1's row 1257:
  // chain row max(1260 - 3, 1257 - 0) = 1257.
  EXPECT_EQ(whole.test_from, 1257u);
  PlatoonOptions o;
  o.common = test::common_options(dir.path());
  o.profile = test_part;
  o.followers = 2;
  o.warmup_s = 1.0;
  o.follower_models = {{m1.model.get(), {}, "m1.json"}, {m2.model.get(), {}, "m2.json"}};
  const StudyResult r = run_platoon(nullptr, o);
  const Platoon& ref = *test_part.reference;
  ASSERT_EQ(r.traces.size(), 3u);
  for (std::size_t i = 1; i <= 2; ++i) {  // measured initial states
    EXPECT_NEAR(r.traces[i].v[0], ref.speed[i][0], 1e-9);
    EXPECT_NEAR(r.traces[i].s[0], ref.gap[i - 1][0], 1e-6);
  }
  EXPECT_EQ(r.metrics["collisions"], 0);
  EXPECT_EQ(r.metrics["model"], "per follower");
  const auto& replay = r.metrics["replay"];
  ASSERT_EQ(replay.size(), 2u);
  EXPECT_EQ(r.metrics["follower_models"][1]["file"], "m2.json");
  // The first follower against its link's offline closed loop over the same rows, with as true
  // history the warm-up SUMO drove (scripted to the measured speeds, its positions integrated by
  // SUMO's update rather than the data's).
  Trajectory link = ref.pair(0);
  for (std::size_t k = 0; k < 10; ++k) {
    link.v[k] = r.traces[1].v[k];
    link.s[k] = r.traces[1].s[k];
  }
  ClosedLoopOptions co;
  co.integrator = Integrator::kSumoEuler;
  co.min_warmup = 10;
  co.keep_trace = true;
  const std::vector<double> a_target(link.size(), std::numeric_limits<double>::quiet_NaN());
  const ClosedLoopResult off = closed_loop(*m1.model, link, a_target, 0, link.size(), co);
  for (std::size_t k = 10; k < off.trace.size(); ++k) ASSERT_NEAR(off.trace[k].s, r.traces[1].s[k], 1e-6) << k;
  EXPECT_NEAR(replay[0]["gap_rmse_m"].get<double>(), off.spacing_rmse, 1e-6);
  EXPECT_NEAR(replay[0]["speed_rmse_mps"].get<double>(), off.speed_rmse, 1e-6);
  // Measured amplification: the real follower's speed spread over its real leader's, same rows.
  const auto sd = [](const std::vector<double>& x) {
    double m = 0.0, q = 0.0;
    for (std::size_t k = 10; k < x.size(); ++k) m += x[k];
    m /= static_cast<double>(x.size() - 10);
    for (std::size_t k = 10; k < x.size(); ++k) q += (x[k] - m) * (x[k] - m);
    return std::sqrt(q / static_cast<double>(x.size() - 10));
  };
  EXPECT_NEAR(replay[1]["amplification_measured"].get<double>(), sd(ref.speed[2]) / sd(ref.speed[1]), 1e-9);
  EXPECT_GT(replay[1]["amplification_simulated"].get<double>(), 0.0);
}

int run(const std::string& args, const std::filesystem::path& log) {
  const int rc = std::system((std::string(RACER_SUMO_CLI) + " platoon " + args + " > " + log.string() + " 2>&1").c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

std::string text(const std::filesystem::path& p) {
  std::ifstream in(p);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

TEST(SumoReplay, CliRunsAndRefusesBadInputWritingNothing) {
  ScratchDir dir;
  const auto files = write_chain(dir.path());
  const std::string leader = files[0].string() + "," + files[1].string();
  const auto m = ovrv_file(dir.path(), "m.json", test::stable_ovrv());
  const auto other_step = ovrv_file(dir.path(), "m5hz.json", test::stable_ovrv(), {{"data", {{"dt", 0.2}}}});
  const auto log = dir.path() / "log";
  EXPECT_EQ(run("--leader " + leader + " --models " + m.string() + "," + m.string() + " --split test --warmup 1 --out " +
                    (dir.path() / "ok").string(),
                log),
            0)
      << text(log);
  EXPECT_TRUE(std::filesystem::exists(dir.path() / "ok" / "metrics.json"));

  // Three models for two followers.
  const auto out = dir.path() / "bad";
  EXPECT_EQ(run("--leader " + leader + " --models " + m.string() + "," + m.string() + "," + m.string() + " --out " + out.string(),
                log),
            2);
  EXPECT_NE(text(log).find("3 model files but the platoon has 2 followers"), std::string::npos) << text(log);
  EXPECT_FALSE(std::filesystem::exists(out));
  // A model trained at 5 Hz in a 10 Hz simulation.
  EXPECT_EQ(run("--leader " + leader + " --models " + m.string() + "," + other_step.string() + " --out " + out.string(), log), 2);
  EXPECT_NE(text(log).find("meta.data.dt"), std::string::npos) << text(log);
  EXPECT_NE(text(log).find("0.2 s step"), std::string::npos) << text(log);
  EXPECT_FALSE(std::filesystem::exists(out));
  // A leader file without the spacing column.
  const auto no_gap = dir.path() / "no_gap.csv";
  write_file_atomically(no_gap, "time_s,lead_speed_mps,follower_speed_mps\n0,10,10\n0.1,10,10\n0.2,10,10\n0.3,10,10\n",
                        Overwrite::kYes);
  EXPECT_EQ(run("--leader " + no_gap.string() + " --models " + m.string() + " --out " + out.string(), log), 2);
  EXPECT_NE(text(log).find(no_gap.string()), std::string::npos) << text(log);
  EXPECT_NE(text(log).find("spacing_m"), std::string::npos) << text(log);
  EXPECT_FALSE(std::filesystem::exists(out));
}

TEST(SumoReplay, RealOpenAccRunReplaysItsTestPartWithOneModelPerFollower) {
  const std::filesystem::path d = std::filesystem::path(RACER_SHARED_DATA) / "openacc_zalazone";
  const std::vector<std::string> names{"dyn_p01_S_pos2_BMW_I3", "dyn_p01_S_pos3_MERCEDES_GLE450", "dyn_p01_S_pos4_JAGUAR_I_PACE",
                                       "dyn_p01_S_pos5_TESLA_MODELX", "dyn_p01_S_pos6_TESLA_MODEL3"};
  std::vector<std::filesystem::path> files;
  for (const auto& n : names) files.push_back(d / (n + ".csv"));
  for (const auto& f : files) {
    if (!std::filesystem::exists(f)) GTEST_SKIP() << "real data not found at " << f;
  }
  ScratchDir dir;
  const LeaderProfile whole = profile_from_files(files, 0.1);
  // The files start 0.2-0.4 s apart in the source (index.csv src_t0_s): the chain found it.
  EXPECT_EQ(whole.reference->followers(), 5u);
  EXPECT_GT(whole.reference->size(), 5480u);
  const auto m = test::ovrv_through_file(dir.path());
  PlatoonOptions o;
  o.common = test::common_options(dir.path());
  o.profile = slice_profile(whole, whole.test_from);
  o.followers = 5;
  o.warmup_s = 1.0;
  for (int i = 0; i < 5; ++i) o.follower_models.push_back({m.get(), {}, "ovrv"});
  const StudyResult r = run_platoon(nullptr, o);
  EXPECT_EQ(r.metrics["collisions"], 0);
  ASSERT_EQ(r.metrics["replay"].size(), 5u);
  for (const auto& f : r.metrics["replay"]) {
    EXPECT_LT(f["gap_rmse_m"].get<double>(), 15.0);
    EXPECT_TRUE(f["amplification_measured"].is_number());
  }
}

}  // namespace
}  // namespace racer::sumo
