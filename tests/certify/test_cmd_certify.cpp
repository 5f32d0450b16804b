// racer-train certify as a user runs it: exit codes, the JSON document (to a file and as pure
// stdout), no silent overwrite, and bad input named.
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "common/run_program.h"
#include "models/idm.h"
#include "models/ovrv.h"
#include "runtime/model_file.h"
#include "runtime/net_model.h"
#include "runtime/net_test_util.h"
#include "certify_test_nets.h"

namespace racer {
namespace {

using nlohmann::json;
const std::string kBinary = std::string(RACER_BINARY_DIR) + "/bin/racer-train";

NetWeights sign_projected(const NetSpec& spec) {
  NetWeights w = test::random_weights(spec, 21, 2.0);
  w.phy_W.col(0) = w.phy_W.col(0).cwiseMin(0.0);
  w.phy_W.rightCols(2) = w.phy_W.rightCols(2).cwiseMax(0.0);
  w.merge_W.rightCols(spec.dense) = w.merge_W.rightCols(spec.dense).cwiseMax(0.0);
  w.out_W = w.out_W.cwiseMax(0.0);
  return w;
}

TEST(CmdCertify, ProvedRefutedAndBadInput) {
  const test::TempDir dir;
  const auto p = [&](const std::string& name) { return (dir.path() / name).string(); };
  const NetSpec past = test::small_spec(2, 8, 5, 6, 5, false), cur = test::small_spec(2, 8, 5, 6, 5, true);
  save_model(p("mono.json"), NetModel("racer-past", past, sign_projected(past)), {}, Overwrite::kNo);
  save_model(p("nn.json"), NetModel("nn", cur, test::random_weights(cur, 5, 2.0)), {}, Overwrite::kNo);
  save_model(p("idm.json"), IdmModel(IdmParams{}), {}, Overwrite::kNo);

  // Proved: exit 0, the JSON names every verdict.
  auto r = test::run_program(kBinary, {"certify", p("mono.json"), "--budget", "10", "--json", p("mono_cert.json")},
                             dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("proved"), std::string::npos);
  const json doc = json::parse(test::slurp(p("mono_cert.json")));
  EXPECT_EQ(doc["command"], "certify");
  EXPECT_EQ(doc["kind"], "racer-past");
  EXPECT_EQ(doc["history"], "any");
  EXPECT_TRUE(doc["all_proved"].get<bool>());
  ASSERT_EQ(doc["verdicts"].size(), 6u);
  for (const auto& v : doc["verdicts"]) {
    EXPECT_EQ(v["status"], "proved");
    EXPECT_EQ(v["proved_fraction"], 1.0);
    EXPECT_TRUE(v["counterexample"].is_null());
  }
  EXPECT_NE(doc["claim"].get<std::string>().find("EVERY history"), std::string::npos);

  // The existing JSON is not replaced without --force.
  r = test::run_program(kBinary, {"certify", p("mono.json"), "--json", p("mono_cert.json")}, dir.path());
  EXPECT_EQ(r.exit_code, 2) << r.err;
  r = test::run_program(kBinary, {"certify", p("mono.json"), "--json", p("mono_cert.json"), "--force"}, dir.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;

  // Refuted: exit 3; with --json - stdout is the JSON document alone.
  r = test::run_program(kBinary, {"certify", p("nn.json"), "--budget", "5", "--derivative", "total", "--history",
                                  "box", "--json", "-"},
                        dir.path());
  ASSERT_EQ(r.exit_code, 3) << r.err;
  const json ref = json::parse(r.out);
  EXPECT_EQ(ref["history"], "box");
  EXPECT_EQ(ref["derivatives"], "total");
  ASSERT_EQ(ref["verdicts"].size(), 3u);
  bool some = false;
  for (const auto& v : ref["verdicts"]) {
    EXPECT_EQ(v["derivative"], "total");
    if (v["status"] != "refuted") continue;
    some = true;
    const json& c = v["counterexample"];
    ASSERT_TRUE(c.is_object());
    EXPECT_EQ(c["window"].size(), 5u);
    EXPECT_TRUE(c["fd_agrees"].get<bool>());
    EXPECT_TRUE(c.contains("derivative") && c.contains("fd_derivative") && c.contains("s"));
  }
  EXPECT_TRUE(some);
  EXPECT_NE(r.err.find("counterexample"), std::string::npos);  // the table went to stderr

  // Bad input: exit 2, naming what is wrong.
  r = test::run_program(kBinary, {"certify", p("mono.json"), "--box", "s=5:1"}, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--box"), std::string::npos) << r.err;
  r = test::run_program(kBinary, {"certify", p("idm.json")}, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("certify supports ovrv, acc and network models"), std::string::npos) << r.err;
}

// Exit 4 (unknown) when the box limit or the budget stops a proof that needs splitting, 0 when it
// may split; for a net whose proof needs the in-box history claim, 0 with it and 4 without.
TEST(CmdCertify, UnknownIsExitFourAndSplittingOrTheHistoryClaimProves) {
  const test::TempDir dir;
  const auto p = [&](const std::string& name) { return (dir.path() / name).string(); };
  save_model(p("split.json"), test::split_needing_net(), {}, Overwrite::kNo);
  save_model(p("history.json"), test::history_sign_net(), {}, Overwrite::kNo);
  const auto run = [&](std::vector<std::string> args) {
    args.insert(args.begin(), "certify");
    args.insert(args.end(), {"--samples", "256", "--json", "-"});
    return test::run_program(kBinary, args, dir.path());
  };

  auto r = run({p("split.json")});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  json doc = json::parse(r.out);
  EXPECT_TRUE(doc["all_proved"].get<bool>());
  EXPECT_GT(doc["boxes"].get<int>(), 1);

  for (const std::vector<std::string>& limit : {std::vector<std::string>{"--max-boxes", "3"}, {"--budget", "1e-6"}}) {
    std::vector<std::string> args{p("split.json")};
    args.insert(args.end(), limit.begin(), limit.end());
    r = run(args);
    EXPECT_EQ(r.exit_code, 4) << limit[0] << "\n" << r.err;
    doc = json::parse(r.out);
    EXPECT_FALSE(doc["all_proved"].get<bool>());
    for (const auto& v : doc["verdicts"])
      EXPECT_EQ(v["status"], v["constraint"] == "da/ds>=0" ? "unknown" : "proved") << limit[0] << v.dump();
  }

  const std::vector<std::string> small_box{"--box", "s=10:40,v=5:25,r=-2:2", "--derivative", "total"};
  std::vector<std::string> args{p("history.json"), "--history", "box"};
  args.insert(args.end(), small_box.begin(), small_box.end());
  r = run(args);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  args = {p("history.json"), "--history", "any", "--max-boxes", "200"};
  args.insert(args.end(), small_box.begin(), small_box.end());
  r = run(args);
  EXPECT_EQ(r.exit_code, 4) << r.err;
  // The table (on stderr with --json -) says why splitting cannot help and what to try.
  EXPECT_NE(r.err.find("the history bound is the limit (try --history box"), std::string::npos) << r.err;
}

TEST(CmdCertify, OvrvRefutedWithNegativeRelativeSpeedGain) {
  const test::TempDir dir;
  OvrvParams p;
  p.k2 = -0.1;
  const auto path = (dir.path() / "ovrv.json").string();
  save_model(path, OvrvModel(p), {}, Overwrite::kNo);
  const auto r = test::run_program(kBinary, {"certify", path, "--json", "-"}, dir.path());
  ASSERT_EQ(r.exit_code, 3) << r.err;
  const json doc = json::parse(r.out);
  EXPECT_EQ(doc["kind"], "ovrv");
  EXPECT_EQ(doc["verdicts"][2]["status"], "refuted");
  EXPECT_EQ(doc["verdicts"][0]["status"], "proved");
}

// A past-only net whose only violation lies at s near 135 m: da/ds < 0 there (one X_phy unit
// tanh(30 z_s - 366.7) read with a negative weight), flat to 1e-40 below 120 m. SUMO and evaluate
// feed such a network s up to its envelope's 150 m (the wide default here, the file has none), so
// that is the box certify must speak about by default; the old default, s 2..120, missed it.
TEST(CmdCertify, TheDefaultBoxIsTheOneTheRuntimeFeedsTheModel) {
  const test::TempDir dir;
  const auto p = [&](const std::string& name) { return (dir.path() / name).string(); };
  const NetSpec spec = test::small_spec(1, 2, 3, 2, 1, false);
  NetWeights w = test::random_weights(spec, 4, 1.0);
  w.phy_W.setZero();
  w.phy_b.setZero();
  w.phy_W(0, 1) = 30.0;  // z_s = (s - 25) / 9: zero pre-activation at s = 135 m
  w.phy_b(0) = -30.0 * (135.0 - 25.0) / 9.0;
  w.merge_W.setZero();
  w.merge_W(0, spec.dense) = -1.0;  // a falls as that unit rises with s
  w.merge_b.setZero();
  w.out_W.setConstant(1.0);
  save_model(p("far.json"), NetModel("racer-past", spec, w), {}, Overwrite::kNo);

  auto r = test::run_program(kBinary, {"certify", p("far.json"), "--budget", "5", "--derivative", "total", "--json", "-"},
                             dir.path());
  ASSERT_EQ(r.exit_code, 3) << r.out << r.err;
  const json doc = json::parse(r.out);
  EXPECT_EQ(doc["box"]["s"], json({0.5, 150.0}));
  EXPECT_EQ(doc["box"]["v"], json({0.0, 45.0}));
  EXPECT_EQ(doc["box"]["r"], json({-20.0, 20.0}));
  bool refuted_ds = false;
  for (const auto& v : doc["verdicts"])
    if (v["constraint"] == "da/ds>=0" && v["status"] == "refuted") {
      refuted_ds = true;
      EXPECT_GT(v["counterexample"]["s"].get<double>(), 120.0);
    }
  EXPECT_TRUE(refuted_ds) << r.out;

  // A coordinate given keeps the others at the runtime's box; the old box finds nothing to refute.
  r = test::run_program(kBinary, {"certify", p("far.json"), "--budget", "5", "--derivative", "total", "--box", "s=2:120",
                                  "--json", "-"},
                        dir.path());
  EXPECT_NE(r.exit_code, 3) << r.out << r.err;
  const json old_box = json::parse(r.out);
  EXPECT_EQ(old_box["box"]["s"], json({2.0, 120.0}));
  EXPECT_EQ(old_box["box"]["v"], json({0.0, 45.0}));
}

}  // namespace
}  // namespace racer
