// `racer-train compare` as a user runs it, on a short synthetic trajectory with tiny networks: every
// file it promises is written, the table has every run, the numbers are finite, a second run reuses
// the models, outputs are never replaced by a different comparison without --force, and the plot
// script accepts the folder.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "common/atomic_file.h"
#include "data/readers.h"
#include "data/synth.h"
#include "common/run_program.h"

namespace racer {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const std::string kBinary = std::string(RACER_BINARY_DIR) + "/bin/racer-train";
const std::string kPython = "/usr/bin/python3";

using Outcome = test::ProgramOutcome;
using test::run_program;
using test::slurp;

std::size_t count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

class CompareTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(kBinary)) GTEST_SKIP() << "racer-train not built at " << kBinary;
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("racer_compare_" + std::string(info->name()) + "_" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    SynthOptions so;
    so.duration_s = 150;  // 1500 rows: 150 test rows, enough for a closed loop and some windows
    csv_ = dir_ / "synth.csv";
    write_file_atomically(csv_, format_pair_csv(generate_synth(so).trajectory), Overwrite::kNo);
  }
  void TearDown() override {
    if (!dir_.empty()) fs::remove_all(dir_);
  }

  // compare with tiny nets; an option in `extra` replaces the default of the same name (CLI11
  // refuses an option given twice), a flag without a value (--force) is appended.
  Outcome compare(const fs::path& out, const std::string& models, const std::string& seeds,
                  const std::vector<std::string>& extra = {}) {
    std::vector<std::pair<std::string, std::string>> opts{
        {"--out", out.string()}, {"--models", models}, {"--seeds", seeds}, {"--layers", "1"}, {"--hidden", "8"},
        {"--dense", "8"},        {"--merge", "8"},     {"--epochs", "2"},  {"--patience", "5"}, {"--threads", "1"},
        {"--certify-budget", "0.5"}};
    std::vector<std::string> flags;
    for (std::size_t i = 0; i < extra.size(); ++i) {
      const bool has_value = i + 1 < extra.size() && extra[i + 1].rfind("--", 0) != 0;
      if (!has_value) {
        flags.push_back(extra[i]);
        continue;
      }
      auto it = std::find_if(opts.begin(), opts.end(), [&](const auto& kv) { return kv.first == extra[i]; });
      if (it != opts.end()) {
        it->second = extra[i + 1];
      } else {
        opts.emplace_back(extra[i], extra[i + 1]);
      }
      ++i;
    }
    std::vector<std::string> a{"compare", csv_.string()};
    for (const auto& [k, v] : opts) {
      a.push_back(k);
      a.push_back(v);
    }
    a.insert(a.end(), flags.begin(), flags.end());
    return run_program(kBinary, a, dir_);
  }

  fs::path dir_, csv_;
};

json read_json(const fs::path& p) { return json::parse(slurp(p)); }

std::size_t csv_rows(const fs::path& p) {
  const std::string text = slurp(p);
  return count(text, "\n") - 1;  // minus the header
}

TEST_F(CompareTest, WritesEveryRunFiniteAndResumesByReusingModels) {
  const fs::path out = dir_ / "cmp";
  const Outcome first = compare(out, "ovrv,nn,pinn,racer,racer-past,racer-m", "0,1");
  ASSERT_EQ(first.exit_code, 0) << first.err;

  const std::vector<std::string> ids{"ovrv_accel",  "ovrv_trajectory", "nn_seed0",         "nn_seed1",
                                     "pinn_seed0",  "pinn_seed1",      "racer_seed0",      "racer_seed1",
                                     "racer-past_seed0", "racer-past_seed1", "racer-m_seed0",   "racer-m_seed1"};
  const std::string md = slurp(out / "compare.md");
  EXPECT_EQ(first.out, md) << "the table printed is the one written";
  for (const auto& id : ids) {
    EXPECT_TRUE(fs::exists(out / "models" / (id + ".json"))) << id;
    EXPECT_TRUE(fs::exists(out / "traces" / (id + ".csv"))) << id;
    EXPECT_TRUE(fs::exists(out / "rdc" / (id + ".csv"))) << id;
    const std::string seed = id.rfind("ovrv", 0) == 0 ? "-" : id.substr(id.size() - 1);
    EXPECT_EQ(count(md, "| " + id + " | " + seed + " |"), 1u) << "one table row for " << id;
  }
  for (const char* group :
       {"| nn | 2 |", "| pinn | 2 |", "| racer | 2 |", "| racer-past | 2 |", "| racer-m | 2 |", "| ovrv_accel | 1 |"}) {
    EXPECT_EQ(count(md, group), 1u) << "summary row " << group;
  }
  EXPECT_EQ(count(md, "nan"), 0u);
  EXPECT_EQ(count(md, "- epoch kept: lowest closed-loop validation spacing RMSE for nn, pinn, racer, racer-past; "
                      "lowest validation loss for racer-m\n"),
            1u);

  const json doc = read_json(out / "compare.json");
  ASSERT_EQ(doc["runs"].size(), ids.size());
  for (std::size_t i = 0; i < ids.size(); ++i) {
    const json& r = doc["runs"][i];
    EXPECT_EQ(r["id"], ids[i]);
    EXPECT_FALSE(r["reused"].get<bool>());
    const json& cl = r["test"];
    for (const char* key : {"cl_accel_rmse", "cl_speed_rmse", "cl_spacing_rmse", "onestep_accel_rmse"}) {
      ASSERT_TRUE(cl[key].is_number()) << ids[i] << " " << key;
      EXPECT_TRUE(std::isfinite(cl[key].get<double>())) << ids[i] << " " << key;
      EXPECT_GE(cl[key].get<double>(), 0.0);
    }
    EXPECT_EQ(cl["crash"].get<bool>(), cl["crash_time_s"].is_number()) << ids[i];
    for (const char* how : {"phy", "total", "window"}) {
      const json& rd = r["rdc_test"][how];
      for (const char* key : {"viol_dv_pct", "viol_ds_pct", "viol_dr_pct"}) {
        EXPECT_GE(rd[key].get<double>(), 0.0) << ids[i] << " " << how << " " << key;
        EXPECT_LE(rd[key].get<double>(), 100.0) << ids[i] << " " << how << " " << key;
      }
      EXPECT_EQ(rd["points"].get<std::size_t>(), csv_rows(out / "rdc" / (ids[i] + ".csv"))) << ids[i];
    }
    if (r["seed"].is_null()) {
      EXPECT_TRUE(r["calibration"]["params"].contains("k1")) << ids[i];
    } else {
      EXPECT_EQ(r["training"]["epochs"].get<int>(), 2) << ids[i];
      EXPECT_GE(r["training"]["best_epoch"].get<int>(), 1) << ids[i];
      EXPECT_LE(r["training"]["best_epoch"].get<int>(), 2) << ids[i];
      const json model = read_json(out / r["model_file"].get<std::string>());
      EXPECT_EQ(model["meta"]["history"].size(), 2u) << ids[i] << ": the loss history the plots use";
    }
    // The closed-loop trace covers the test split (minus nothing: every row is in it).
    EXPECT_EQ(csv_rows(out / "traces" / (ids[i] + ".csv")), doc["split"]["n"].get<std::size_t>() -
                                                                 doc["split"]["val_end"].get<std::size_t>())
        << ids[i];
  }
  // Past-only RACER: its total derivative is the X_phy one by construction.
  for (const char* id : {"racer-past_seed0", "racer-past_seed1"}) {
    const json& r = *std::find_if(doc["runs"].begin(), doc["runs"].end(), [&](const json& x) { return x["id"] == id; });
    EXPECT_EQ(r["rdc_test"]["phy"], r["rdc_test"]["total"]) << id;
  }
  // racer-m is rational by construction: certify proves all six (total, phy) x (v, s, r) at once
  // and its fp32 path, over its envelope's box, and its test-point rates are 0 for both derivatives.
  EXPECT_NE(md.find("## Certified over the operating envelope"), std::string::npos);
  for (const char* id : {"racer-m_seed0", "racer-m_seed1"}) {
    const auto row = md.find(std::string("\n| ") + id + " | s ");
    ASSERT_NE(row, std::string::npos) << id;
    const std::string line = md.substr(row + 1, md.find('\n', row + 1) - row - 1);
    EXPECT_NE(line.find(" | P P P | P P P | proved | **yes** |"), std::string::npos) << line;
    const json& r = *std::find_if(doc["runs"].begin(), doc["runs"].end(), [&](const json& x) { return x["id"] == id; });
    for (const char* how : {"phy", "total"})
      for (const char* key : {"viol_dv_pct", "viol_ds_pct", "viol_dr_pct"}) EXPECT_EQ(r["rdc_test"][how][key], 0.0) << id;
  }
  for (const json& r : doc["runs"]) {
    ASSERT_TRUE(r.contains("certify")) << r["id"];
    EXPECT_EQ(r["certify"]["verdicts"].size(), 6u) << r["id"];
  }
  const json& m_summary = *std::find_if(doc["summary"].begin(), doc["summary"].end(),
                                        [](const json& x) { return x["model"] == "racer-m"; });
  EXPECT_EQ(m_summary["certified_runs"], 2);
  ASSERT_EQ(doc["summary"].size(), 7u);

  // The same command again: nothing retrained, the same numbers.
  const std::string model_before = slurp(out / "models" / "racer_seed1.json");
  const Outcome again = compare(out, "ovrv,nn,pinn,racer,racer-past,racer-m", "0,1");
  ASSERT_EQ(again.exit_code, 0) << again.err;
  EXPECT_EQ(count(again.err, ": reusing "), ids.size()) << again.err;
  EXPECT_EQ(slurp(out / "models" / "racer_seed1.json"), model_before);
  const json doc2 = read_json(out / "compare.json");
  for (std::size_t i = 0; i < ids.size(); ++i) {
    EXPECT_TRUE(doc2["runs"][i]["reused"].get<bool>());
    EXPECT_EQ(doc2["runs"][i]["test"], doc["runs"][i]["test"]) << ids[i];
    EXPECT_EQ(doc2["runs"][i]["rdc_test"], doc["runs"][i]["rdc_test"]) << ids[i];
  }

  // Selection is per model ("auto"): racer-m one-step keeps its lowest-val-loss epoch, the others
  // the lowest closed-loop validation error; a model file selected otherwise is not this run's.
  for (std::size_t i = 0; i < ids.size(); ++i) {
    if (ids[i].rfind("ovrv", 0) == 0) continue;
    EXPECT_EQ(doc["runs"][i]["training"]["selection"], doc["runs"][i]["model"] == "racer-m" ? "val-loss" : "closed-loop")
        << ids[i];
  }
  {
    const fs::path m0 = out / "models" / "racer-m_seed0.json";
    const std::string kept = slurp(m0);
    json edited = json::parse(kept);
    edited["meta"]["training"]["selection"] = "closed-loop";
    write_file_atomically(m0, edited.dump(), Overwrite::kYes);
    const Outcome refused = compare(out, "ovrv,nn,pinn,racer,racer-past,racer-m", "0,1");
    EXPECT_EQ(refused.exit_code, 2) << refused.err;
    EXPECT_NE(refused.err.find("racer-m_seed0.json"), std::string::npos) << refused.err;
    EXPECT_NE(refused.err.find("selection"), std::string::npos) << refused.err;
    write_file_atomically(m0, kept, Overwrite::kYes);
  }

  // A model lost (as if the run had stopped before it): only that one is trained, and the same
  // seed and thread count give the same network.
  fs::remove(out / "models" / "racer_seed1.json");
  const Outcome resumed = compare(out, "ovrv,nn,pinn,racer,racer-past,racer-m", "0,1");
  ASSERT_EQ(resumed.exit_code, 0) << resumed.err;
  EXPECT_EQ(count(resumed.err, ": reusing "), ids.size() - 1) << resumed.err;
  EXPECT_EQ(count(resumed.err, "racer_seed1: training"), 1u) << resumed.err;
  EXPECT_EQ(read_json(out / "models" / "racer_seed1.json")["params"], json::parse(model_before)["params"]);
}

TEST_F(CompareTest, RefusesToReplaceADifferentComparisonWithoutForce) {
  const fs::path out = dir_ / "cmp";
  const fs::path copy = dir_ / "copy.json", other = dir_ / "other.json";
  ASSERT_EQ(compare(out, "ovrv,racer", "0", {"--ovrv-objective", "accel", "--json", copy.string()}).exit_code, 0);
  EXPECT_EQ(slurp(copy), slurp(out / "compare.json"));
  // The --json copy is replaced by the same comparison (a resumed command), not over another file.
  Outcome o = compare(out, "ovrv,racer", "0", {"--ovrv-objective", "accel", "--json", copy.string()});
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_EQ(slurp(copy), slurp(out / "compare.json"));
  write_file_atomically(other, "{}\n", Overwrite::kNo);
  o = compare(out, "ovrv,racer", "0", {"--ovrv-objective", "accel", "--json", other.string()});
  EXPECT_EQ(o.exit_code, 2) << o.err;
  EXPECT_NE(o.err.find("other.json"), std::string::npos) << o.err;
  EXPECT_EQ(slurp(other), "{}\n");
  const std::string md = slurp(out / "compare.md"), js = slurp(out / "compare.json");

  // Other settings: refused before any work, nothing changed.
  o = compare(out, "ovrv,racer", "0", {"--ovrv-objective", "accel", "--epochs", "3"});
  EXPECT_EQ(o.exit_code, 2) << o.err;
  EXPECT_NE(o.err.find("--force"), std::string::npos) << o.err;
  // Dropping a run the table reports: refused as well.
  o = compare(out, "racer", "0", {"--ovrv-objective", "accel"});
  EXPECT_EQ(o.exit_code, 2) << o.err;
  EXPECT_NE(o.err.find("ovrv_accel"), std::string::npos) << o.err;
  EXPECT_EQ(slurp(out / "compare.md"), md);
  EXPECT_EQ(slurp(out / "compare.json"), js);

  // A stopped run leaves models but no compare.*: a model file of other settings is still never
  // silently replaced, and the refusal comes before any work.
  fs::remove(out / "compare.json");
  fs::remove(out / "compare.md");
  o = compare(out, "ovrv,racer", "0", {"--ovrv-objective", "accel", "--epochs", "3"});
  EXPECT_EQ(o.exit_code, 2) << o.err;
  EXPECT_NE(o.err.find("racer_seed0.json"), std::string::npos) << o.err;
  EXPECT_NE(o.err.find("--epochs"), std::string::npos) << o.err;
  EXPECT_EQ(o.err.find("calibrating"), std::string::npos) << o.err;
  // A compare.md without its JSON is not ours to replace either.
  write_file_atomically(out / "compare.md", md, Overwrite::kNo);
  o = compare(out, "ovrv,racer", "0", {"--ovrv-objective", "accel"});
  EXPECT_EQ(o.exit_code, 2) << o.err;
  EXPECT_NE(o.err.find("compare.md"), std::string::npos) << o.err;
  fs::remove(out / "compare.md");
  o = compare(out, "ovrv,racer", "0", {"--ovrv-objective", "accel"});
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_EQ(count(o.err, ": reusing "), 2u) << o.err;

  // Adding a seed continues the comparison: seed 0 reused, seed 1 trained.
  o = compare(out, "ovrv,racer", "0,1", {"--ovrv-objective", "accel"});
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_EQ(count(o.err, ": reusing "), 2u) << o.err;
  EXPECT_EQ(read_json(out / "compare.json")["runs"].size(), 3u);

  // --force redoes everything with the new settings.
  o = compare(out, "ovrv,racer", "0,1", {"--ovrv-objective", "accel", "--epochs", "3", "--force"});
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_EQ(count(o.err, ": reusing "), 0u) << o.err;
  const json doc = read_json(out / "compare.json");
  EXPECT_EQ(doc["runs"][1]["training"]["epochs"].get<int>(), 3);
  EXPECT_EQ(doc["settings"]["max_epochs"].get<int>(), 3);
}

// racer-phys's equilibrium anchor is part of what a model file must match: a file trained without it
// (every racer-phys file from before the anchor) is never passed off as the default run's.
TEST_F(CompareTest, RacerPhysFileWithoutTheEquilibriumAnchorIsNotReused) {
  const fs::path out = dir_ / "cmp";
  Outcome o = compare(out, "racer-phys", "0");
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_EQ(read_json(out / "compare.json")["settings"]["closed_loop_warmup_rows"], 12);  // seq 10: 12 rows
  const fs::path m0 = out / "models" / "racer-phys_seed0.json";
  const std::string kept = slurp(m0);
  EXPECT_EQ(json::parse(kept)["meta"]["training"]["loss"]["equilibrium_weight"], 1.0);
  o = compare(out, "racer-phys", "0");
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_EQ(count(o.err, ": reusing "), 1u) << o.err;
  json older = json::parse(kept);
  older["meta"]["training"]["loss"].erase("equilibrium_weight");
  write_file_atomically(m0, older.dump(), Overwrite::kYes);
  fs::remove(out / "compare.json");
  fs::remove(out / "compare.md");
  o = compare(out, "racer-phys", "0");
  EXPECT_EQ(o.exit_code, 2) << o.err;
  EXPECT_NE(o.err.find("racer-phys_seed0.json"), std::string::npos) << o.err;
  EXPECT_NE(o.err.find("--equilibrium-weight"), std::string::npos) << o.err;
  // Nor is a weight that is not a number.
  o = compare(dir_ / "nan", "racer-phys", "0", {"--equilibrium-weight", "nan"});
  EXPECT_EQ(o.exit_code, 2) << o.err;
  EXPECT_NE(o.err.find("--equilibrium-weight"), std::string::npos) << o.err;
  // Asking for no anchor is a different comparison: its own folder, and the file says 0.
  const fs::path off = dir_ / "off";
  o = compare(off, "racer-phys", "0", {"--equilibrium-weight", "0"});
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_FALSE(read_json(off / "models" / "racer-phys_seed0.json")["meta"]["training"]["loss"].contains("equilibrium_weight"));
}

// Every model of a comparison is judged on the same rows: the closed loop starts after the longest
// window in the comparison for all of them (racer-phys's 12 rows at seq 10), not after each one's own.
TEST_F(CompareTest, EveryModelIsJudgedOnTheSameRows) {
  const fs::path out = dir_ / "cmp";
  Outcome o = compare(out, "ovrv,nn,racer-phys", "0");
  ASSERT_EQ(o.exit_code, 0) << o.err;
  const json doc = read_json(out / "compare.json");
  EXPECT_EQ(doc["settings"]["closed_loop_warmup_rows"], 12);
  ASSERT_EQ(doc["runs"].size(), 4u);
  for (const json& r : doc["runs"]) EXPECT_EQ(r["test"]["warmup_rows"], 12) << r["id"];
  EXPECT_NE(slurp(out / "compare.md").find("start after the same 12 rows of true history"), std::string::npos);
  // Without a longer window the evaluator's 10 rows stand, for OVRV as for a 10-row net.
  const fs::path short_out = dir_ / "short";
  o = compare(short_out, "ovrv,nn", "0");
  ASSERT_EQ(o.exit_code, 0) << o.err;
  const json short_doc = read_json(short_out / "compare.json");
  for (const json& r : short_doc["runs"]) EXPECT_EQ(r["test"]["warmup_rows"], 10) << r["id"];
  // The calibrated OVRV alone is the same model in both folders, judged on other rows.
  const json& ovrv12 = doc["runs"][1];
  const json& ovrv10 = short_doc["runs"][1];
  ASSERT_EQ(ovrv12["id"], "ovrv_trajectory");
  EXPECT_NE(ovrv12["test"]["cl_spacing_rmse"], ovrv10["test"]["cl_spacing_rmse"]);
}

TEST_F(CompareTest, BadOptionsAreInputErrors) {
  const fs::path out = dir_ / "cmp";
  for (const auto& [models, seeds] : std::vector<std::pair<std::string, std::string>>{
           {"racer,gpt", "0"}, {"racer,racer", "0"}, {"racer", "0,x"}, {"racer", "1,1"}, {"racer", "0,,1"}}) {
    const Outcome o = compare(out, models, seeds);
    EXPECT_EQ(o.exit_code, 2) << models << " / " << seeds << ": " << o.err;
    EXPECT_NE(o.err.find("racer-train: error:"), std::string::npos) << o.err;
  }
  EXPECT_FALSE(fs::exists(out / "compare.json"));
}

TEST_F(CompareTest, PlotScriptDrawsTheFolder) {
  const std::string script = std::string(RACER_SOURCE_DIR) + "/scripts/plot_compare.py";
  if (!fs::exists(kPython)) GTEST_SKIP() << kPython << " is missing";
  if (run_program(kPython, {"-c", "import matplotlib"}, dir_).exit_code != 0) {
    GTEST_SKIP() << kPython << " has no matplotlib (apt-get install python3-matplotlib): plot script not tested";
  }
  // A folder that is not a compare result is a clear error.
  Outcome o = run_program(kPython, {script, dir_.string()}, dir_);
  EXPECT_EQ(o.exit_code, 2);
  EXPECT_NE(o.err.find("compare.json not found"), std::string::npos) << o.err;

  const fs::path out = dir_ / "cmp";
  ASSERT_EQ(compare(out, "ovrv,nn,racer", "0", {"--ovrv-objective", "accel"}).exit_code, 0);
  o = run_program(kPython, {script, out.string()}, dir_);
  ASSERT_EQ(o.exit_code, 0) << o.err;
  for (const char* png : {"closed_loop_seed0.png", "rdc_phy_seed0.png", "rdc_total_seed0.png", "rdc_window_seed0.png",
                          "loss_seed0.png", "spacing_all_seeds.png"}) {
    const fs::path p = out / "plots" / png;
    ASSERT_TRUE(fs::exists(p)) << p;
    EXPECT_EQ(slurp(p).substr(1, 3), "PNG") << p;
  }
  o = run_program(kPython, {script, out.string(), "--seed", "7"}, dir_);
  EXPECT_EQ(o.exit_code, 2);
  EXPECT_NE(o.err.find("no learned run with seed 7"), std::string::npos) << o.err;

  const std::string eval_script = std::string(RACER_SOURCE_DIR) + "/scripts/plot_evaluate.py";
  const fs::path png = dir_ / "trace.png";
  o = run_program(kPython, {eval_script, (out / "traces" / "racer_seed0.csv").string(), "--out", png.string()}, dir_);
  ASSERT_EQ(o.exit_code, 0) << o.err;
  EXPECT_EQ(slurp(png).substr(1, 3), "PNG");
}

}  // namespace
}  // namespace racer
