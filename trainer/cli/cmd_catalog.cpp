// racer-train catalog: one certified model per car from all its runs. The data is grouped per car
// and gap setting (data/run_groups.h: the grouping and the hold-out rule), every car gets the
// comparison of compare_run.h in its own folder (the ACC law and OVRV calibrated, the learned kinds
// trained over several seeds and selected on validation runs, every model judged on held-out runs
// and certified), and catalog.json / catalog.md collect them (catalog_report.h). The command is
// three steps: plan (group, check the folder), run (cars on --jobs threads, resumable), report.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include "cli/catalog_report.h"
#include "cli/cli_common.h"
#include "cli/compare_run.h"
#include "cli/subcommand.h"
#include "common/atomic_file.h"
#include "common/error.h"
#include "common/text.h"
#include "data/run_groups.h"
#include "train/progress.h"  // duration_text
#include "runtime/net_model.h"  // NetLimits: what a model file may hold

namespace racer::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr const char* kPlanFormat = "racer-catalog-plan";
constexpr const char* kHoldoutRule =
    "runs in natural order; the last is the test run (the last two with 10 or more runs); of the rest the last "
    "validates when 3 or more remain (else the last 10 % of every training run); the others train";

struct CatalogOptions {
  std::vector<std::string> paths;
  std::string group = "openacc";
  std::string index;
  std::string out_dir;
  std::string kinds = "racer-s";
  std::string recommend = "racer-s";
  std::string seeds = "0,1,2";
  std::size_t min_runs = 2;
  int jobs = 1;
  int threads = 0;  // 0: the machine's cores shared by the jobs
  std::vector<std::string> only;
  bool dry_run = false;
  bool resume = false;
  bool force = false;
  CompareOptions compare;  // the training and certification settings every car shares
  std::string command_line;
};

std::string join(const std::vector<std::string>& parts, const std::string& sep) {
  std::string out;
  for (const auto& x : parts) out += (out.empty() ? "" : sep) + x;
  return out;
}

// ---- plan -------------------------------------------------------------------------------------

// The data arguments as files: a folder stands for the .csv files directly in it, except index.csv
// and OpenACC's stats*.csv; anything else is a path or glob as for every other command.
std::vector<std::string> data_files(const std::vector<std::string>& args) {
  std::vector<std::string> patterns;
  for (const std::string& a : args) {
    if (!fs::is_directory(a)) {
      patterns.push_back(a);
      continue;
    }
    std::vector<std::string> in_dir;
    for (const auto& e : fs::directory_iterator(a)) {
      const std::string name = e.path().filename().string();
      if (!e.is_regular_file() || e.path().extension() != ".csv" || name == "index.csv" || name.rfind("stats", 0) == 0) continue;
      in_dir.push_back(e.path().string());
    }
    if (in_dir.empty()) throw InputError(a, 0, "data", "the folder holds no .csv file");
    std::sort(in_dir.begin(), in_dir.end());
    patterns.insert(patterns.end(), in_dir.begin(), in_dir.end());
  }
  return expand_data_paths(patterns, "data");
}

// What every car's comparison is made with, as the plan and the --dry-run commands record it.
json settings_json(const CatalogOptions& o, const std::vector<std::string>& kinds,
                   const std::vector<std::uint64_t>& seeds) {
  const CompareOptions& c = o.compare;
  return {{"group", o.group},
          {"index", o.index},
          {"min_runs", o.min_runs},
          {"holdout_rule", kHoldoutRule},
          {"kinds", kinds},
          {"seeds", seeds},
          {"recommend", o.recommend},
          {"physics", {"acc", "ovrv"}},
          {"accel_interval_s", c.data.accel_interval_s},
          {"arch", arch_json(c.arch)},
          {"max_epochs", c.train.max_epochs},
          {"patience", c.train.patience},
          {"batch", c.train.batch},
          {"lr", c.train.adam.lr},
          {"threads", c.train.threads},
          {"certify_budget_s", c.certify_budget_s}};
}

json group_json(const RunGroup& g) {
  return {{"id", g.id},
          {"car", g.car},
          {"setting", g.setting},
          {"runs", {{"train", g.train_runs}, {"validation", g.validation_runs}, {"test", g.test_runs}}},
          {"files", {{"train", g.train}, {"validation", g.validation}, {"test", g.test}}}};
}

struct Plan {
  Grouping grouping;
  std::vector<std::string> kinds;
  std::vector<std::uint64_t> seeds;
  json doc;  // plan.json
};

// The settings every car's training shares, checked before any folder is touched (a bad one would
// otherwise be written into plan.json and fail every car).
void check_settings(const CatalogOptions& o) {
  const CompareOptions& c = o.compare;
  auto need = [](bool ok, const char* field, const std::string& msg) {
    if (!ok) throw InputError("", 0, field, msg);
  };
  need(o.jobs >= 1 && o.jobs <= 256, "--jobs", "must be 1..256");
  need(c.train.threads >= 1 && c.train.threads <= 256, "--threads", "must be 0 (the cores divided by --jobs) or 1..256");
  need(c.train.max_epochs >= 1, "--epochs", "must be >= 1");
  need(c.train.patience >= 1, "--patience", "must be >= 1");
  need(c.train.batch >= 1, "--batch", "must be >= 1");
  need(std::isfinite(c.train.adam.lr) && c.train.adam.lr > 0, "--lr", "must be a positive number");
  need(std::isfinite(c.certify_budget_s) && c.certify_budget_s >= 0, "--certify-budget", "must be a number of seconds >= 0");
  need(std::isfinite(c.data.accel_interval_s) && c.data.accel_interval_s > 0, "--accel-interval", "must be a positive number");
  need(c.arch.layers >= 1 && c.arch.layers <= NetLimits::kMaxLayers, "--layers", "must be 1.." + std::to_string(NetLimits::kMaxLayers));
  need(c.arch.hidden >= 1 && c.arch.hidden <= NetLimits::kMaxHidden, "--hidden", "must be 1.." + std::to_string(NetLimits::kMaxHidden));
  need(c.arch.seq_len >= 1 && c.arch.seq_len <= NetLimits::kMaxSeqLen, "--seq", "must be 1.." + std::to_string(NetLimits::kMaxSeqLen));
  need(c.arch.dense >= 1 && c.arch.dense <= NetLimits::kMaxDense, "--dense", "must be 1.." + std::to_string(NetLimits::kMaxDense));
  need(c.arch.merge >= 1 && c.arch.merge <= NetLimits::kMaxDense, "--merge", "must be 1.." + std::to_string(NetLimits::kMaxDense));
}

Plan make_plan(const CatalogOptions& o) {
  check_settings(o);
  Plan p;
  p.kinds = parse_models(o.kinds);
  for (const auto& k : p.kinds) {
    if (k == "acc" || k == "ovrv") {
      throw InputError("", 0, "--kinds", "'" + k + "' is calibrated for every car anyway; list learned kinds only");
    }
  }
  if (std::find(p.kinds.begin(), p.kinds.end(), o.recommend) == p.kinds.end()) {
    throw InputError("", 0, "--recommend", "'" + o.recommend + "' is not among --kinds");
  }
  p.seeds = parse_seeds(o.seeds);
  GroupingOptions go;
  go.rule = parse_group_rule(o.group);
  go.index = o.index;
  go.min_runs = o.min_runs;
  if (go.rule != GroupRule::kIndex && !o.index.empty()) throw InputError("", 0, "--index", "only --group index reads an index");
  p.grouping = group_runs(data_files(o.paths), go);
  if (p.grouping.groups.empty()) {
    throw InputError("", 0, "data", "no car has " + std::to_string(std::max<std::size_t>(o.min_runs, 2)) +
                                        " or more runs (--min-runs); left out: " + join(p.grouping.left_out, ", "));
  }
  json groups = json::array();
  for (const RunGroup& g : p.grouping.groups) groups.push_back(group_json(g));
  p.doc = {{"format", kPlanFormat}, {"version", kCatalogVersion}, {"settings", settings_json(o, p.kinds, p.seeds)},
           {"groups", groups}, {"left_out", p.grouping.left_out}};
  for (const std::string& id : o.only) {
    if (std::none_of(p.grouping.groups.begin(), p.grouping.groups.end(), [&](const RunGroup& g) { return g.id == id; })) {
      throw InputError("", 0, "--only", "no car '" + id + "' in this catalogue");
    }
  }
  return p;
}

// The first key where two JSON values differ, as a path ("settings.max_epochs"), or "".
std::string first_difference(const json& a, const json& b, const std::string& at = "") {
  if (a.is_object() && b.is_object()) {
    for (auto it = a.begin(); it != a.end(); ++it) {
      const std::string here = at.empty() ? it.key() : at + "." + it.key();
      if (!b.contains(it.key())) return here;
      const std::string d = first_difference(it.value(), b[it.key()], here);
      if (!d.empty()) return d;
    }
    for (auto it = b.begin(); it != b.end(); ++it) {
      if (!a.contains(it.key())) return at.empty() ? it.key() : at + "." + it.key();
    }
    return "";
  }
  if (a.is_array() && b.is_array() && a.size() == b.size()) {
    for (std::size_t i = 0; i < a.size(); ++i) {
      const std::string d = first_difference(a[i], b[i], at + "[" + std::to_string(i) + "]");
      if (!d.empty()) return d;
    }
    return "";
  }
  return a == b ? "" : (at.empty() ? "(the whole plan)" : at);
}

// The output folder: new (the plan is written), or this plan's (--resume, --only), or --force.
void prepare_folder(const CatalogOptions& o, const Plan& p) {
  const fs::path dir = o.out_dir, plan = dir / "plan.json";
  if (fs::exists(dir) && !fs::is_directory(dir)) throw InputError(dir.string(), 0, "--out", "is not a folder");
  const bool exists = fs::exists(plan);
  if (exists && !o.force) {
    json old;
    try {
      old = json::parse(read_file(plan));
    } catch (const json::exception& e) {
      throw InputError(plan.string(), 0, "", std::string("is not a catalogue plan (") + e.what() + "); use another --out or --force");
    }
    // Kinds and seeds may grow: a catalogue continued with more of them keeps every finished model
    // (compare reuses them) and trains the new ones. Anything else must be as it was.
    json old_cmp = old, new_cmp = p.doc;
    if (old_cmp.contains("settings") && old_cmp["settings"].is_object()) {
      for (const char* grow : {"kinds", "seeds"}) {
        const json was = old_cmp["settings"].value(grow, json::array());
        const json now = new_cmp["settings"][grow];
        const bool superset = was.is_array() && std::all_of(was.begin(), was.end(), [&](const json& x) {
          return std::find(now.begin(), now.end(), x) != now.end();
        });
        if (superset) old_cmp["settings"][grow] = now;
      }
    }
    const std::string d = first_difference(old_cmp, new_cmp);
    if (!d.empty()) {
      throw InputError(plan.string(), 0, d,
                       "this folder holds a catalogue made with other data or settings (they differ at '" + d +
                           "'); use another --out folder, or --force to redo it");
    }
    if (!o.resume && o.only.empty()) {
      throw InputError(plan.string(), 0, "",
                       "a catalogue is already here; --resume continues it (finished cars are kept), --force redoes it");
    }
    if (old != p.doc) write_file_atomically(plan, p.doc.dump(1) + "\n", Overwrite::kYes);  // grown kinds or seeds
    return;
  }
  // Several --only processes may start at once on a new folder: what another one has begun (its
  // groups/ folder, plan.json's temporary) is not someone else's data.
  auto only_ours = [&] {
    for (const auto& e : fs::directory_iterator(dir)) {
      const std::string name = e.path().filename().string();
      if (name != "groups" && name != "plan.json" && name.rfind(".plan.json.tmp.", 0) != 0) return false;
    }
    return true;
  };
  if (!exists && fs::exists(dir) && !fs::is_empty(dir) && !o.force && !only_ours()) {
    throw InputError(dir.string(), 0, "--out", "exists and is not a catalogue folder; use another --out, or --force");
  }
  std::error_code ec;
  fs::create_directories(dir / "groups", ec);
  if (ec) throw InputError(dir.string(), 0, "--out", "cannot create the folder: " + ec.message());
  // Several --only processes may start at once: each writes the same plan, atomically.
  write_file_atomically(plan, p.doc.dump(1) + "\n", Overwrite::kYes);
}

// ---- run ---------------------------------------------------------------------------------------

CompareOptions car_options(const CatalogOptions& o, const Plan& p, const RunGroup& g) {
  CompareOptions c = o.compare;
  c.data.paths = g.train;
  c.data.test_paths = g.test;
  c.data.val_paths = g.validation;
  c.out_dir = (fs::path(o.out_dir) / "groups" / g.id).string();
  std::string models = "acc,ovrv";
  for (const auto& k : p.kinds) models += "," + k;
  c.models = models;
  c.seeds = o.seeds;
  c.ovrv_objective = "trajectory";
  c.output = OutputOptions{};
  c.output.force = o.force;
  return c;
}

// A car is finished when its compare.json is this comparison's and lists every run asked for.
bool car_finished(const CompareOptions& c, const Plan& p) {
  const fs::path js = fs::path(c.out_dir) / "compare.json";
  if (c.output.force || !fs::exists(js)) return false;
  json doc;
  try {
    doc = json::parse(read_file(js));
  } catch (const json::exception&) {
    return false;  // compare_run refuses it with its own message
  }
  const Runs runs = load_runs(c.data);
  if (!same_comparison(doc, compare_identity(runs, c))) return false;
  std::vector<std::string> want{"acc_trajectory", "ovrv_trajectory"};
  for (const auto& k : p.kinds)
    for (auto s : p.seeds) want.push_back(k + "_seed" + std::to_string(s));
  for (const auto& id : want) {
    const json& rs = doc.value("runs", json::array());
    if (std::none_of(rs.begin(), rs.end(), [&](const json& r) { return r.value("id", "") == id; })) return false;
  }
  return true;
}

struct CarOutcome {
  bool done = false, reused = false, interrupted = false;
  std::string error;
  double seconds = 0;
};

// What a car's training costs grows with its training and validation rows; their files' bytes
// stand for them (the cars of one catalogue differ tenfold), so the ETA is not a count of cars.
double training_bytes(const RunGroup& g) {
  double b = 0;
  std::error_code ec;
  for (const auto* files : {&g.train, &g.validation}) {
    for (const auto& f : *files) {
      const auto n = fs::file_size(f, ec);
      if (!ec) b += static_cast<double>(n);
    }
  }
  return std::max(b, 1.0);
}

// The cars of `todo` on o.jobs threads, each with its log in its folder; progress and an ETA on
// stderr as each finishes.
std::vector<CarOutcome> run_cars(const CatalogOptions& o, const Plan& p, const std::vector<std::size_t>& todo) {
  std::vector<CarOutcome> out(p.grouping.groups.size());
  std::atomic<std::size_t> next{0};
  std::mutex print;
  std::size_t finished = 0, ran = 0;
  double ran_seconds = 0, ran_bytes = 0, left_bytes = 0;
  for (std::size_t gi : todo) left_bytes += training_bytes(p.grouping.groups[gi]);
  const auto t0 = std::chrono::steady_clock::now();
  auto worker = [&] {
    for (std::size_t k = next++; k < todo.size() && !interrupt_requested(); k = next++) {
      const std::size_t gi = todo[k];
      const RunGroup& g = p.grouping.groups[gi];
      CarOutcome& r = out[gi];
      const auto t_car = std::chrono::steady_clock::now();
      try {
        CompareOptions c = car_options(o, p, g);
        if (car_finished(c, p)) {
          r.done = r.reused = true;
        } else {
          fs::create_directories(c.out_dir);
          std::ofstream log(fs::path(c.out_dir) / "compare.log", std::ios::app);
          c.log = &log;
          c.log_is_tty = false;
          const CompareOutcome res = run_comparison(c);
          r.interrupted = res.interrupted;
          r.done = !res.interrupted;
        }
      } catch (const std::exception& e) {
        r.error = e.what();
      }
      r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_car).count();
      std::lock_guard<std::mutex> lock(print);
      ++finished;
      const double bytes = training_bytes(g);
      left_bytes -= bytes;
      if (!r.reused && r.done) {
        ++ran;
        ran_seconds += r.seconds;
        ran_bytes += bytes;
      }
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const std::size_t left = todo.size() - finished;
      std::cerr << "catalog: [" << finished << "/" << todo.size() << "] " << g.id << ": "
                << (r.reused ? "already finished" : r.done ? "done in " + duration_text(r.seconds)
                                                  : r.interrupted ? std::string("interrupted")
                                                                  : "FAILED: " + r.error)
                << ", " << duration_text(wall) << " so far";
      if (left > 0 && ran > 0) {
        // The seconds per byte of the cars trained so far, over what is left (the cars under way
        // included), shared by the jobs: a rough figure, since epochs to convergence vary.
        const double eta = ran_seconds / ran_bytes * std::max(0.0, left_bytes) /
                           std::max(1, std::min<int>(o.jobs, static_cast<int>(left)));
        std::cerr << ", ETA " << duration_text(eta);
      }
      std::cerr << "\n";
    }
  };
  std::vector<std::thread> threads;
  const int n = std::max(1, std::min<int>(o.jobs, static_cast<int>(todo.size())));
  for (int i = 0; i < n; ++i) threads.emplace_back(worker);
  for (auto& t : threads) t.join();
  return out;
}

// ---- report ------------------------------------------------------------------------------------

// failed: "ID: message" of the cars that failed this session (left out of "cars", listed under
// "failed"; the catalogue is then marked incomplete).
void write_catalog(const CatalogOptions& o, const Plan& p, double session_wall_s, const std::vector<std::pair<std::string, std::string>>& failed) {
  const fs::path dir = o.out_dir;
  if (!failed.empty() && fs::exists(dir / "catalog.json")) {
    // A catalogue that had every car is not replaced by one that lost some (a retry that failed).
    try {
      if (json::parse(read_file(dir / "catalog.json")).value("complete", false)) {
        std::cerr << "catalog: kept the complete " << (dir / "catalog.json").string() << " (this session's cars failed)\n";
        return;
      }
    } catch (const json::exception&) {
    }
  }
  if (failed.size() == p.grouping.groups.size()) return;  // no car to report
  // Wall time over every session that worked on this folder (a resumed build adds its own).
  json time = json::object();
  const fs::path time_file = dir / "time.json";
  if (fs::exists(time_file)) {
    try {
      time = json::parse(read_file(time_file));
    } catch (const json::exception&) {
      time = json::object();
    }
  }
  if (!time.is_object() || !time.contains("sessions") || !time["sessions"].is_array()) time = {{"sessions", json::array()}};
  time["sessions"].push_back({{"wall_s", session_wall_s}, {"jobs", o.jobs}, {"threads", o.compare.train.threads}});
  double total = 0;
  for (const json& s : time["sessions"]) total += s.value("wall_s", 0.0);
  write_file_atomically(time_file, time.dump(1) + "\n", Overwrite::kYes);

  json cars = json::array();
  json failed_json = json::array();
  for (const auto& [id, why] : failed) failed_json.push_back({{"id", id}, {"error", why}});
  for (const RunGroup& g : p.grouping.groups) {
    if (std::any_of(failed.begin(), failed.end(), [&](const auto& f) { return f.first == g.id; })) continue;
    const fs::path gdir = dir / "groups" / g.id;
    const json doc = json::parse(read_file(gdir / "compare.json"));
    cars.push_back(catalog_entry(g, doc, gdir, dir, o.recommend));
  }
  json catalog{{"format", kCatalogFormat},
               {"version", kCatalogVersion},
               {"command", o.command_line},
               {"settings", p.doc["settings"]},
               {"left_out", p.grouping.left_out},
               {"complete", failed.empty()},
               {"failed", failed_json},
               {"wall_s", total},
               {"cars", cars}};
  // The fleet's view (racer-sumo run --fleet): id and recommended file per car.
  json groups = json::array();
  for (const json& c : cars) {
    groups.push_back({{"id", c["id"]}, {"car", c["car"]}, {"setting", c["setting"]}, {"recommended", c["recommended"]}});
  }
  catalog["groups"] = groups;
  const std::string md = catalog_markdown(catalog);
  // catalog.md first: catalog.json is what marks a finished catalogue.
  write_file_atomically(dir / "catalog.md", md, Overwrite::kYes);
  write_file_atomically(dir / "catalog.json", catalog.dump(1) + "\n", Overwrite::kYes);
  std::cout << md;
  std::cerr << "catalog: wrote " << (dir / "catalog.md").string() << " and " << (dir / "catalog.json").string() << "\n";
}

// ---- the command -------------------------------------------------------------------------------

std::string quoted(const std::string& s) {
  if (!s.empty() && s.find_first_of(" \t'\"\\$`*?[]{}()<>|&;!#~") == std::string::npos) return s;
  std::string q = "'";
  for (char ch : s) q += ch == '\'' ? std::string("'\\''") : std::string(1, ch);
  return q + "'";
}

// The command line that makes this catalogue, every setting explicit (so a --dry-run command run
// elsewhere, with other cores or defaults, makes the same plan), plus `extra`.
std::string command_line(const CatalogOptions& o, const std::string& extra = "") {
  const CompareOptions& c = o.compare;
  std::ostringstream cmd;
  cmd << "racer-train catalog";
  for (const auto& p : o.paths) cmd << " " << quoted(p);
  cmd << " --group " << o.group;
  if (!o.index.empty()) cmd << " --index " << quoted(o.index);
  cmd << " --out " << quoted(o.out_dir) << " --kinds " << o.kinds << " --recommend " << o.recommend << " --seeds "
      << o.seeds << " --min-runs " << o.min_runs << " --threads " << c.train.threads << " --accel-interval "
      << c.data.accel_interval_s << " --layers " << c.arch.layers << " --hidden " << c.arch.hidden << " --seq "
      << c.arch.seq_len << " --dense " << c.arch.dense << " --merge " << c.arch.merge << " --epochs " << c.train.max_epochs << " --patience " << c.train.patience << " --batch "
      << c.train.batch << " --lr " << c.train.adam.lr << " --certify-budget " << c.certify_budget_s << extra;
  return cmd.str();
}

int print_dry_run(const CatalogOptions& o, const Plan& p) {
  for (const RunGroup& g : p.grouping.groups) {
    if (!o.only.empty() && std::find(o.only.begin(), o.only.end(), g.id) == o.only.end()) continue;
    std::cout << command_line(o, " --only " + quoted(g.id)) << "\n";
  }
  std::cerr << "catalog: " << p.grouping.groups.size() << " cars; after every --only command has finished,\n  "
            << command_line(o, " --resume") << "\nwrites catalog.json and catalog.md\n";
  return 0;
}

int run_catalog(CatalogOptions& o) {
  if (o.jobs < 1) throw InputError("", 0, "--jobs", "must be >= 1");
  if (o.threads < 0) throw InputError("", 0, "--threads", "must be 0 (the cores divided by --jobs) or 1..256");
  if (o.threads == 0) {
    // A continued catalogue keeps the thread count it was made with (results depend on it), also
    // when it is continued with another --jobs.
    const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
    o.compare.train.threads = std::max(1, static_cast<int>(cores) / std::max(1, o.jobs));
    const fs::path plan = fs::path(o.out_dir) / "plan.json";
    if (!o.force && fs::exists(plan)) {
      try {
        const json old = json::parse(read_file(plan));
        if (old.at("settings").at("threads").is_number_integer()) o.compare.train.threads = old["settings"]["threads"].get<int>();
      } catch (const std::exception&) {
        // prepare_folder reports what is wrong with the file
      }
    }
  } else {
    o.compare.train.threads = o.threads;
  }
  const Plan p = make_plan(o);
  o.command_line = command_line(o);
  if (o.dry_run) return print_dry_run(o, p);
  prepare_folder(o, p);
  std::cerr << "catalog: " << p.grouping.groups.size() << " cars";
  if (!p.grouping.left_out.empty()) std::cerr << " (left out, too few runs: " << join(p.grouping.left_out, ", ") << ")";
  std::cerr << "; per car acc, ovrv and " << o.kinds << " x seeds " << o.seeds << "; " << o.jobs << " at a time, "
            << o.compare.train.threads << " training thread(s) each; logs in " << o.out_dir << "/groups/<car>/compare.log\n";
  std::vector<std::size_t> todo;
  for (std::size_t i = 0; i < p.grouping.groups.size(); ++i) {
    if (o.only.empty() || std::find(o.only.begin(), o.only.end(), p.grouping.groups[i].id) != o.only.end()) todo.push_back(i);
  }
  const auto t0 = std::chrono::steady_clock::now();
  arm_interrupt();
  const std::vector<CarOutcome> outcomes = run_cars(o, p, todo);
  disarm_interrupt();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::vector<std::pair<std::string, std::string>> failed;
  std::vector<std::string> unfinished;
  for (std::size_t i : todo) {
    if (!outcomes[i].error.empty()) failed.emplace_back(p.grouping.groups[i].id, outcomes[i].error);
    if (!outcomes[i].done && outcomes[i].error.empty()) unfinished.push_back(p.grouping.groups[i].id);
  }
  if (!unfinished.empty()) {
    std::cerr << "racer-train: catalog interrupted; finished cars and checkpoints are kept; continue with --resume\n";
    return 130;
  }
  if (!o.only.empty() && failed.empty()) {
    std::cerr << "catalog: finished " << join(o.only, ", ") << "; once every car is, the command with --resume and "
              << "without --only writes catalog.json\n";
    return 0;
  }
  for (const auto& [id, why] : failed) std::cerr << "racer-train: catalog: " << id << " failed: " << why << "\n";
  if (!o.only.empty()) return 1;
  // A car that fails does not hold the others back: the catalogue of the rest is written, marked
  // incomplete, and the exit status says so; --resume retries the failed cars.
  write_catalog(o, p, wall, failed);
  if (!failed.empty()) {
    std::cerr << "racer-train: catalog: " << failed.size() << " car(s) failed (logs: " << o.out_dir
              << "/groups/<car>/compare.log); catalog.json lists them under \"failed\"; --resume retries them\n";
    return 1;
  }
  return 0;
}

const Subcommand kCatalog{
    "catalog",
    "One certified model per car from all its runs: group, hold out, calibrate, train, select, certify",
    [](CLI::App& app) {
      auto o = std::make_shared<CatalogOptions>();
      app.add_option("data", o->paths,
                     "Trajectory CSVs of many cars (paths, quoted globs, or folders: their .csv files), e.g.\n"
                     "../shared/data/real/openacc_zalazone ../shared/data/real/openacc_astazero")
          ->required();
      app.add_option("--group", o->group,
                     "How files form cars and runs: openacc (OpenACC file names), index (an index.csv's\n"
                     "follower, setting and run columns; --index), folder (the parent folder is the car, each\n"
                     "file a run); see docs/guide.md, 'A catalogue of cars'")
          ->check(CLI::IsMember({"openacc", "index", "folder"}))
          ->capture_default_str();
      app.add_option("--index", o->index, "--group index: the index.csv (file paths relative to its folder)");
      app.add_option("--out", o->out_dir, "Output folder: plan.json, groups/<car>/ (a compare folder each), catalog.json, catalog.md")
          ->required();
      app.add_option("--kinds", o->kinds, "Learned kinds trained per car, comma separated (compare's --models)")
          ->capture_default_str();
      app.add_option("--recommend", o->recommend, "The kind recommended to drive each car (one of --kinds)")
          ->capture_default_str();
      app.add_option("--seeds", o->seeds, "Seeds per learned kind; the one with the best validation score is selected")
          ->capture_default_str();
      app.add_option("--min-runs", o->min_runs, "Cars with fewer runs are left out (at least 2: a training and a test run)")
          ->capture_default_str();
      app.add_option("--jobs", o->jobs, "Cars trained at once")->capture_default_str();
      app.add_option("--threads", o->threads, "Training threads per car (0: the cores divided by --jobs)")
          ->capture_default_str();
      app.add_option("--only", o->only, "Only these cars (ids as in plan.json; for one process per car, see --dry-run)")
          ->delimiter(',');
      app.add_flag("--dry-run", o->dry_run,
                   "Print one command per car (for GNU parallel or Slurm) and exit; then the command with --resume\n"
                   "writes the catalogue");
      app.add_flag("--resume", o->resume, "Continue the catalogue in --out: finished cars are kept, an interrupted\n"
                                          "training continues from its checkpoint");
      app.add_flag("--force", o->force, "Redo every car and replace every output in --out");
      app.add_option("--accel-interval", o->compare.data.accel_interval_s, "Target acceleration interval, s (train's)")
          ->check(CLI::PositiveNumber)
          ->capture_default_str();
      app.add_option("--layers", o->compare.arch.layers, "Stacked LSTM layers")->capture_default_str();
      app.add_option("--hidden", o->compare.arch.hidden, "LSTM hidden size")->capture_default_str();
      app.add_option("--seq", o->compare.arch.seq_len, "History window length in steps")->capture_default_str();
      app.add_option("--dense", o->compare.arch.dense, "Width of the sequence and X_phy dense branches")->capture_default_str();
      app.add_option("--merge", o->compare.arch.merge, "Width of the merge layer")->capture_default_str();
      app.add_option("--epochs", o->compare.train.max_epochs, "Maximum epochs")->capture_default_str();
      app.add_option("--patience", o->compare.train.patience, "Early stopping patience (epochs)")->capture_default_str();
      app.add_option("--batch", o->compare.train.batch, "Mini-batch size")->capture_default_str();
      app.add_option("--lr", o->compare.train.adam.lr, "Adam learning rate")->capture_default_str();
      app.add_option("--certify-budget", o->compare.certify_budget_s, "Seconds of 'certify' per model (0 = skip)")
          ->check(CLI::NonNegativeNumber)
          ->capture_default_str();
      app.footer(
          "Per car, groups/<car>/ is a 'racer-train compare' folder over its training, validation and test\n"
          "runs (compare.md, compare.json, models/, traces/, rdc/, compare.log): the ACC law and OVRV\n"
          "(trajectory objective), every kind x seed. catalog.json lists per car its runs and rows,\n"
          "its laws and their string stability, every model with its validation score, held-out\n"
          "metrics and certificate, the selected seed per kind, and the recommended model (what\n"
          "'racer-sumo run --fleet catalog.json' drives); catalog.md is the table.\n"
          "Hold-out rule: runs in natural order; the last is the test run (the last two with 10 or more);\n"
          "of the rest the last validates when 3 or more remain, else the last 10 % of every training run.");
      return std::function<int()>([o] { return run_catalog(*o); });
    },
    /*order=*/55};

}  // namespace
}  // namespace racer::cli
