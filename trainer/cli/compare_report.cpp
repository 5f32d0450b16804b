#include "cli/compare_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <sstream>
#include <utility>

#include "cli/cli_common.h"
#include "data/trajectory.h"

namespace racer::cli {

namespace fs = std::filesystem;
using nlohmann::json;

std::string crash_text(const CompareRun& r) {
  const ClosedLoopResult& cl = r.test.pooled.closed_loop;
  return cl.crash ? "YES t=" + fmt(cl.crash_time_s, 1) + "s" : "no";
}

namespace {

struct Column {
  std::string name;
  std::function<double(const CompareRun&)> get;
  int digits;
};

const std::vector<Column>& columns() {
  static const std::vector<Column> cols{
      {"1-step a", [](const CompareRun& r) { return r.test.pooled.one_step_accel_rmse; }, 4},
      {"CL a", [](const CompareRun& r) { return r.test.pooled.closed_loop.accel_rmse; }, 4},
      {"CL v", [](const CompareRun& r) { return r.test.pooled.closed_loop.speed_rmse; }, 4},
      {"CL s", [](const CompareRun& r) { return r.test.pooled.closed_loop.spacing_rmse; }, 3},
      {"phy dv>0", [](const CompareRun& r) { return r.rdc.phy.dv_pct; }, 1},
      {"phy ds<0", [](const CompareRun& r) { return r.rdc.phy.ds_pct; }, 1},
      {"phy dr<0", [](const CompareRun& r) { return r.rdc.phy.dr_pct; }, 1},
      {"tot dv>0", [](const CompareRun& r) { return r.rdc.total.dv_pct; }, 1},
      {"tot ds<0", [](const CompareRun& r) { return r.rdc.total.ds_pct; }, 1},
      {"tot dr<0", [](const CompareRun& r) { return r.rdc.total.dr_pct; }, 1},
      {"win dv>0", [](const CompareRun& r) { return r.rdc.window.dv_pct; }, 1},
      {"win ds<0", [](const CompareRun& r) { return r.rdc.window.ds_pct; }, 1},
      {"win dr<0", [](const CompareRun& r) { return r.rdc.window.dr_pct; }, 1},
      {"epochs", [](const CompareRun& r) { return r.learned ? r.training["epochs"].get<double>() : NAN; }, 0},
      {"best", [](const CompareRun& r) { return r.learned ? r.training["best_epoch"].get<double>() : NAN; }, 0},
      {"time s",
       [](const CompareRun& r) {
         return r.learned ? r.training["train_total_s"].get<double>() : r.training.value("seconds", NAN);
       },
       2},
  };
  return cols;
}

std::string cell(double x, int digits) { return std::isnan(x) ? "-" : fmt(x, digits); }


struct Stat {
  double mean = NAN, sd = NAN;
};
Stat stat(const std::vector<double>& x) {
  Stat s;
  if (x.empty()) return s;
  double sum = 0;
  for (double v : x) sum += v;
  s.mean = sum / static_cast<double>(x.size());
  if (x.size() > 1) {
    double ss = 0;
    for (double v : x) ss += (v - s.mean) * (v - s.mean);
    s.sd = std::sqrt(ss / static_cast<double>(x.size() - 1));
  }
  return s;
}

// Groups of rows summarised together: a learned model over its seeds; each OVRV objective alone.
std::vector<std::pair<std::string, std::vector<const CompareRun*>>> groups(const std::vector<CompareRun>& runs) {
  std::vector<std::pair<std::string, std::vector<const CompareRun*>>> g;
  for (const CompareRun& r : runs) {
    const std::string key = r.learned ? r.model : r.id;
    auto it = std::find_if(g.begin(), g.end(), [&](const auto& e) { return e.first == key; });
    if (it == g.end()) {
      g.push_back({key, {}});
      it = g.end() - 1;
    }
    it->second.push_back(&r);
  }
  return g;
}

// One letter per constraint (da/dv<=0, da/ds>=0, da/dr>=0) for one derivative: P proved over the
// whole box, R refuted by a counterexample, ? neither within the budget.
std::string verdict_letters(const CertifyReport& r, const std::string& derivative) {
  std::string out;
  for (const auto& v : r.verdicts) {
    if (v.derivative != derivative) continue;
    if (!out.empty()) out += " ";
    out += v.status == ConstraintVerdict::kProved ? "P" : v.status == ConstraintVerdict::kRefuted ? "R" : "?";
  }
  return out;
}

std::string certification_markdown(const std::vector<CompareRun>& runs, double budget_s) {
  if (budget_s <= 0) return "";
  std::ostringstream md;
  md << "\n## Certified over the operating envelope\n\n"
     << "`racer-train certify` on every model over the box the runtime feeds it (a network's envelope, in which\n"
     << "SUMO and evaluate clamp every state it reads; the wide default s 0.5..150, v 0..45, r -20..20 for a law),\n"
     << "any history, " << fmt(budget_s, 0) << " s each. Per constraint (da/dv<=0, da/ds>=0,\n"
     << "da/dr>=0): P proved over the whole box, R refuted by a counterexample (re-checked by autodiff), ? neither.\n"
     << "For racer-mi and racer-phys, whose LSTMs read the changes between rows, phy is also the derivative\n"
     << "w.r.t. a persistent change of state (every row moved alike); racer-phys's total is the same one again.\n\n"
     << "fp32: the network as it runs (certify's fp32 check): proved by construction (racer-m, racer-s,\n"
     << "racer-phys), refuted by a step against a sign, or not claimed (other networks; rounding only).\n\n"
     << "| run | box | total | phy | fp32 | all proved |\n|---|---|---|---|---|---|\n";
  for (const CompareRun& r : runs) {
    if (!r.cert) continue;
    const StateBox& b = r.cert->options.box;
    char box[128];
    std::snprintf(box, sizeof box, "s %.4g..%.4g, v %.4g..%.4g, r %.4g..%.4g", b.lo[0], b.hi[0], b.lo[1], b.hi[1],
                  b.lo[2], b.hi[2]);
    md << "| " << r.id << " | " << box << " | " << verdict_letters(*r.cert, "total") << " | "
       << verdict_letters(*r.cert, "phy") << " | " << (r.cert->fp32 ? to_string(r.cert->fp32->status) : "-") << " | "
       << (r.cert->all_proved() ? "**yes**" : "no") << " |\n";
  }
  return md.str();
}

// Which epoch each learned model kept: "auto" selection differs per model (train_run.h), so say so.
std::string selection_line(const std::vector<CompareRun>& runs) {
  std::vector<std::pair<std::string, std::vector<std::string>>> by_selection;  // in first-seen order
  for (const CompareRun& r : runs) {
    if (!r.learned || !r.training.contains("selection") || !r.training.at("selection").is_string()) continue;
    const std::string sel = r.training.at("selection").get<std::string>();
    auto it = std::find_if(by_selection.begin(), by_selection.end(), [&](const auto& e) { return e.first == sel; });
    if (it == by_selection.end()) it = by_selection.insert(by_selection.end(), {sel, {}});
    if (std::find(it->second.begin(), it->second.end(), r.model) == it->second.end()) it->second.push_back(r.model);
  }
  if (by_selection.empty()) return "";
  std::string line = "- epoch kept:";
  for (std::size_t i = 0; i < by_selection.size(); ++i) {
    const auto& [sel, models] = by_selection[i];
    line += i == 0 ? " " : "; ";
    line += sel == "val-loss" ? "lowest validation loss" : "lowest closed-loop validation spacing RMSE";
    line += " for";
    for (std::size_t m = 0; m < models.size(); ++m) line += (m == 0 ? " " : ", ") + models[m];
  }
  // racer-phys starts as its calibrated physics, and that untrained model competes as epoch 0.
  const bool phys = std::any_of(runs.begin(), runs.end(), [](const CompareRun& r) { return r.model == "racer-phys"; });
  if (phys) line += " (racer-phys: epoch 0, the calibrated OVRV alone, is a candidate too)";
  return line + "\n";
}

// The split in words, for the header.
std::string split_line(const Runs& d) {
  const DataSplit& sp = d.split;
  if (d.files.size() == 1 && sp.protocol == SplitProtocol::kPerFile) {
    return "- split: train rows [0, " + std::to_string(sp.train[0].hi) + "), validation [" +
           std::to_string(sp.val[0].lo) + ", " + std::to_string(sp.val[0].hi) + "), test [" +
           std::to_string(sp.test[0].lo) + ", " + std::to_string(sp.test[0].hi) + ")\n";
  }
  if (sp.protocol == SplitProtocol::kPerFile) {
    return "- split: every file 80/10/10 in time order (train / validation / test rows of each); one closed loop per "
           "file's test rows\n";
  }
  std::string line = "- split: leave runs out: every row of the test files";
  for (const RowSpan& t : sp.test) line += " `" + fs::path(d.file(t).source).filename().string() + "`";
  const bool val_runs = std::count(sp.val_file.begin(), sp.val_file.end(), true) > 0;
  if (val_runs) {
    line += "; every row of the validation files";
    for (const RowSpan& v : sp.val) line += " `" + fs::path(d.file(v).source).filename().string() + "`";
    line += " (model selection: one closed loop per validation file from its own true initial state); the " +
            std::to_string(sp.train.size()) +
            " other files train on all their rows (neither test nor validation files reach training or the "
            "normalisation)";
  } else {
    line += "; the " + std::to_string(sp.train.size()) +
            " other files train on their first 90 % and validate on the rest (the test files never reach training, "
            "validation or the normalisation)";
  }
  line += "; one closed loop per test file from its own true initial state\n";
  return line;
}

std::string data_line(const Runs& d, int accel_steps) {
  std::ostringstream md;
  if (d.files.size() == 1) {
    const Trajectory& f = d.files[0];
    md << "- data: `" << f.source << "` (fingerprint " << fingerprint(d) << ", " << f.size() << " rows, dt " << f.dt
       << " s), acceleration target over " << fmt(accel_steps * f.dt, 2) << " s\n";
    return md.str();
  }
  md << "- data: " << d.files.size() << " files, " << d.rows() << " rows (fingerprint " << fingerprint(d) << ", dt "
     << d.dt() << " s), acceleration target over " << fmt(accel_steps * d.dt(), 2) << " s:";
  for (std::size_t i = 0; i < d.files.size(); ++i) {
    md << (i ? ", " : " ") << "`" << fs::path(d.files[i].source).filename().string() << "`"
       << (file_role(d.split, i) == "train" ? "" : " (" + file_role(d.split, i) + ")") << " " << d.files[i].size();
  }
  md << " rows\n";
  return md.str();
}

// Closed-loop spacing RMSE per test file: mean ± sd over a model's seeds, crashes counted.
std::string per_file_markdown(const std::vector<CompareRun>& runs, const Runs& d) {
  if (d.split.test.size() < 2) return "";
  std::ostringstream md;
  md << "\n## Closed-loop spacing RMSE per test file\n\n"
     << "Mean ± sd over seeds (m); each file's closed loop runs over all its test rows from its own true initial\n"
     << "state. A crash count c/n means c of the model's n runs crashed on that file. pooled: over the simulated\n"
     << "rows of every test file together.\n\n| model |";
  for (const RowSpan& t : d.split.test) md << " " << fs::path(d.file(t).source).stem().string() << " |";
  md << " pooled |\n|---|";
  for (std::size_t i = 0; i <= d.split.test.size(); ++i) md << "---:|";
  md << "\n";
  for (const auto& [name, members] : groups(runs)) {
    md << "| " << name << " |";
    for (std::size_t f = 0; f <= d.split.test.size(); ++f) {
      std::vector<double> x;
      int crashes = 0;
      for (const CompareRun* r : members) {
        const SplitMetrics& m = f < d.split.test.size() ? r->test.per_span[f] : r->test.pooled;
        if (!std::isnan(m.closed_loop.spacing_rmse)) x.push_back(m.closed_loop.spacing_rmse);
        crashes += m.closed_loop.crash ? 1 : 0;
      }
      const Stat s = stat(x);
      md << " " << cell(s.mean, 3) << (std::isnan(s.sd) ? "" : " ± " + fmt(s.sd, 3));
      if (crashes > 0) md << " (" << crashes << "/" << members.size() << " crashed)";
      md << " |";
    }
    md << "\n";
  }
  return md.str();
}

}  // namespace

std::string compare_markdown(const std::vector<CompareRun>& runs, const CompareHeader& h) {
  std::ostringstream md;
  const auto& cols = columns();
  md << "# racer-train compare\n\n" << data_line(h.runs, h.runs.k) << split_line(h.runs)
     << "- nets: " << h.arch.layers << "x" << h.arch.hidden << " LSTM, seq " << h.arch.seq_len << ", dense "
     << h.arch.dense << ", merge " << h.arch.merge << "; up to " << h.train.max_epochs << " epochs, patience "
     << h.train.patience << ", batch " << h.train.batch << ", lr " << h.train.adam.lr << ", "
     << h.train.threads << " thread(s)\n"
     << selection_line(runs)
     << "- closed loop and one-step error: every model's start after the same " << h.warmup_rows
     << " rows of true history (the longest window in this comparison, at least 10), so all are judged on the same\n"
     << "  rows (the RDC rates are each model's own test windows)\n\n"
     << "All numbers are on the test rows" << (h.runs.split.test.size() > 1 ? " (pooled over the test files)" : "")
     << ". RMSE: one-step (true history) acceleration m/s^2, closed-loop (CL)\n"
     << "acceleration m/s^2, speed m/s, spacing m; a crash is a simulated spacing <= 0 (the run carries on,\n"
     << "so its RMSEs still count). RDC: % of test points violating da/dv<=0, da/ds>=0, da/dr>=0 for the\n"
     << "derivative w.r.t. X_phy (phy), the current state (tot) and the whole window (win). time: training\n"
     << "wall time (nets; summed over sessions) or Ceres calibration time (OVRV).\n\n## Every run\n\n";
  md << "| run | seed | crash |";
  for (const auto& col : cols) md << " " << col.name << " |";
  md << "\n|---|---|---|";
  for (std::size_t i = 0; i < cols.size(); ++i) md << "---:|";
  md << "\n";
  for (const CompareRun& r : runs) {
    md << "| " << r.id << " | " << (r.learned ? std::to_string(r.seed) : "-") << " | " << crash_text(r) << " |";
    for (const auto& col : cols) md << " " << cell(col.get(r), col.digits) << " |";
    md << "\n";
  }
  md << per_file_markdown(runs, h.runs);
  md << certification_markdown(runs, h.certify_budget_s);
  md << "\n## Mean ± sd over seeds\n\n(sd: sample standard deviation; '-' with a single seed)\n\n";
  md << "| model | runs | crashes |";
  for (const auto& col : cols) md << " " << col.name << " |";
  md << "\n|---|---|---|";
  for (std::size_t i = 0; i < cols.size(); ++i) md << "---:|";
  md << "\n";
  for (const auto& [name, members] : groups(runs)) {
    int crashes = 0;
    for (const CompareRun* r : members) crashes += r->test.pooled.closed_loop.crash ? 1 : 0;
    md << "| " << name << " | " << members.size() << " | " << crashes << "/" << members.size() << " |";
    for (const auto& col : cols) {
      std::vector<double> x;
      for (const CompareRun* r : members) {
        const double v = col.get(*r);
        if (!std::isnan(v)) x.push_back(v);
      }
      const Stat s = stat(x);
      md << " " << cell(s.mean, col.digits) << (std::isnan(s.sd) ? "" : " ± " + fmt(s.sd, col.digits)) << " |";
    }
    md << "\n";
  }
  return md.str();
}

json compare_run_json(const CompareRun& r, const fs::path& dir) {
  auto rel = [&](const fs::path& p) { return fs::relative(p, dir).string(); };
  json j{{"id", r.id},
         {"model", r.model},
         {"seed", r.learned ? json(r.seed) : json(nullptr)},
         {"objective", r.learned ? json(nullptr) : json(to_string(r.objective))},
         {"model_file", rel(r.model_file)},
         {"trace_file", rel(r.trace_files.front())},
         {"rdc_file", rel(r.rdc_file)},
         {"reused", r.reused},
         {"test", to_json(r.test.pooled)},
         {"rdc_test", to_json(r.rdc)},
         {(r.learned ? "training" : "calibration"), r.training}};
  if (r.test.per_span.size() > 1) {
    json per = json::array();
    for (std::size_t i = 0; i < r.test.per_span.size(); ++i) {
      json m = to_json(r.test.per_span[i]);
      m["trace_file"] = rel(r.trace_files[i]);
      per.push_back(std::move(m));
    }
    j["test_per_file"] = std::move(per);
  }
  if (r.cert) j["certify"] = r.cert->to_json();
  return j;
}

json compare_split_json(const Runs& data) {
  auto spans = [&](const std::vector<RowSpan>& v) {
    json out = json::array();
    for (const RowSpan& sp : v) out.push_back({{"source", data.file(sp).source}, {"rows", {sp.lo, sp.hi}}});
    return out;
  };
  return {{"protocol", to_string(data.split.protocol)},
          {"train", spans(data.split.train)},
          {"val", spans(data.split.val)},
          {"test", spans(data.split.test)}};
}

json compare_summary_json(const std::vector<CompareRun>& runs, const Runs& data) {
  json out = json::array();
  for (const auto& [name, members] : groups(runs)) {
    json mean, sd;
    int crashes = 0;
    for (const CompareRun* r : members) crashes += r->test.pooled.closed_loop.crash ? 1 : 0;
    for (const auto& col : columns()) {
      std::vector<double> x;
      for (const CompareRun* r : members) {
        const double v = col.get(*r);
        if (!std::isnan(v)) x.push_back(v);
      }
      const Stat s = stat(x);
      mean[col.name] = std::isnan(s.mean) ? json(nullptr) : json(s.mean);
      sd[col.name] = std::isnan(s.sd) ? json(nullptr) : json(s.sd);
    }
    int certified = 0, certify_runs = 0;
    for (const CompareRun* r : members) {
      if (!r->cert) continue;
      ++certify_runs;
      certified += r->cert->all_proved() ? 1 : 0;
    }
    json entry = {{"model", name}, {"runs", members.size()}, {"crashes", crashes}, {"mean", mean}, {"sd", sd},
                  {"certified_runs", certify_runs > 0 ? json(certified) : json(nullptr)}};
    if (data.split.test.size() > 1) {
      json per = json::array();
      for (std::size_t f = 0; f < data.split.test.size(); ++f) {
        std::vector<double> x;
        int file_crashes = 0;
        for (const CompareRun* r : members) {
          const ClosedLoopResult& cl = r->test.per_span[f].closed_loop;
          if (!std::isnan(cl.spacing_rmse)) x.push_back(cl.spacing_rmse);
          file_crashes += cl.crash ? 1 : 0;
        }
        const Stat st = stat(x);
        per.push_back({{"source", data.file(data.split.test[f]).source},
                       {"cl_spacing_rmse_mean", std::isnan(st.mean) ? json(nullptr) : json(st.mean)},
                       {"cl_spacing_rmse_sd", std::isnan(st.sd) ? json(nullptr) : json(st.sd)},
                       {"crashes", file_crashes}});
      }
      entry["per_file"] = std::move(per);
    }
    out.push_back(std::move(entry));
  }
  return out;
}

}  // namespace racer::cli
