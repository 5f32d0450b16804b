#include "cli/catalog_report.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include "cli/cli_common.h"
#include "common/atomic_file.h"
#include "common/error.h"

namespace racer::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double num(const json& j, const char* key) {
  if (!j.is_object() || !j.contains(key) || !j[key].is_number()) return kNaN;
  return j[key].get<double>();
}

json number_or_null(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }

// The held-out figures of one compare run: pooled, and per held-out run file.
json heldout_json(const json& run) {
  const json& pooled = run.at("test");
  json per = json::array();
  const json files = run.contains("test_per_file") ? run["test_per_file"] : json::array({pooled});
  for (const json& f : files) {
    per.push_back({{"file", fs::path(f.value("source", "")).filename().string()},
                   {"cl_spacing_rmse", f.value("cl_spacing_rmse", json(nullptr))},
                   {"cl_speed_rmse", f.value("cl_speed_rmse", json(nullptr))},
                   {"crash", f.value("crash", false)},
                   {"cl_min_spacing", f.value("cl_min_spacing", json(nullptr))}});
  }
  return {{"cl_spacing_rmse", pooled.value("cl_spacing_rmse", json(nullptr))},
          {"cl_speed_rmse", pooled.value("cl_speed_rmse", json(nullptr))},
          {"cl_accel_rmse", pooled.value("cl_accel_rmse", json(nullptr))},
          {"onestep_accel_rmse", pooled.value("onestep_accel_rmse", json(nullptr))},
          {"crashes", std::count_if(per.begin(), per.end(), [](const json& f) { return f.value("crash", false); })},
          {"per_run", per}};
}

// "proved" (every constraint, and the fp32 path where checked), "refuted", "unknown", or "not_run".
json certificate_json(const json& run) {
  if (!run.contains("certify") || !run["certify"].is_object()) return {{"verdict", "not_run"}};
  const json& c = run["certify"];
  std::string verdict = c.value("all_proved", false) ? "proved" : "unknown";
  json constraints = json::object();
  for (const json& v : c.value("verdicts", json::array())) {
    const std::string status = v.value("status", "unknown");
    constraints[v.value("constraint", "?") + std::string(" ") + v.value("derivative", "")] = status;
    if (status == "refuted") verdict = "refuted";
  }
  json fp32 = c.contains("fp32_path") && c["fp32_path"].is_object() ? json(c["fp32_path"].value("status", "?")) : json(nullptr);
  if (fp32 == "refuted") verdict = "refuted";
  return {{"verdict", verdict}, {"constraints", constraints}, {"fp32_path", fp32}, {"box", c.value("box", json())},
          {"history", c.value("history", "")}, {"seconds", c.value("seconds", 0.0)}};
}

std::size_t rows_of(const json& spans) {
  std::size_t n = 0;
  for (const json& sp : spans) n += sp.at("rows").at(1).get<std::size_t>() - sp.at("rows").at(0).get<std::size_t>();
  return n;
}

const json* find_run(const json& doc, const std::string& id) {
  for (const json& r : doc.at("runs")) {
    if (r.value("id", "") == id) return &r;
  }
  return nullptr;
}

// What the blend recorded of the training support (runtime/support_blend.h), without its physics
// (which "physics" reports).
json support_json(const fs::path& model_file) {
  try {
    const json doc = json::parse(read_file(model_file));
    const json& t = doc.at("meta").at("training");
    json out = json::object();
    if (doc.at("meta").contains("envelope")) out["envelope"] = doc["meta"]["envelope"];
    if (t.contains("blend")) {
      for (const char* k : {"band", "support_rows", "occupied_cells", "ramp_v", "ramp_z"}) {
        if (t["blend"].contains(k)) out["support"][k] = t["blend"][k];
      }
    }
    return out;
  } catch (const std::exception&) {
    return json::object();  // the model file was judged by compare; its meta is optional here
  }
}

std::string rel(const fs::path& p, const fs::path& base) { return fs::relative(p, base).generic_string(); }

}  // namespace

double string_stability_lambda2(double k, double b, double T) { return k * T * T + 2 * b * T - 2; }

json catalog_entry(const RunGroup& g, const json& doc, const fs::path& group_dir, const fs::path& catalog_dir,
                   const std::string& recommend) {
  auto names = [](const std::vector<std::string>& files) {
    json out = json::array();
    for (const auto& f : files) out.push_back(fs::path(f).filename().string());
    return out;
  };
  json entry{{"id", g.id},
             {"car", g.car},
             {"setting", g.setting},
             {"folder", rel(group_dir, catalog_dir)},
             {"runs", {{"train", g.train_runs}, {"validation", g.validation_runs}, {"test", g.test_runs}}},
             {"files", {{"train", names(g.train)}, {"validation", names(g.validation)}, {"test", names(g.test)}}}};
  const json& split = doc.at("split");
  entry["rows"] = {{"train", rows_of(split.at("train"))}, {"validation", rows_of(split.at("val"))},
                   {"test", rows_of(split.at("test"))}};
  entry["validation_protocol"] = g.validation_runs.empty() ? "the last 10 % of every training run" : "whole validation runs";

  // The calibrated laws, trajectory objective (what the blends and the fleet's fallback use).
  json physics = json::object();
  for (const auto& [name, id] : std::vector<std::pair<std::string, std::string>>{{"acc", "acc_trajectory"},
                                                                                 {"ovrv", "ovrv_trajectory"}}) {
    const json* r = find_run(doc, id);
    if (!r) continue;
    const json params = r->at("calibration").value("params", json::object());
    double lambda2 = kNaN;
    if (name == "acc") lambda2 = string_stability_lambda2(num(params, "k_s"), num(params, "k_v"), num(params, "T"));
    if (name == "ovrv") lambda2 = string_stability_lambda2(num(params, "k1"), num(params, "k2"), num(params, "tau"));
    physics[name] = {{"file", rel(group_dir / r->at("model_file").get<std::string>(), catalog_dir)},
                     {"params", params},
                     {"lambda2", number_or_null(lambda2)},
                     {"string_stable", std::isfinite(lambda2) ? json(lambda2 >= 0) : json(nullptr)},
                     {"heldout", heldout_json(*r)}};
  }
  entry["physics"] = physics;

  // Every learned model; per kind the seed with the lowest validation score is selected (the score
  // is what training selected its epoch by, the same measure for every seed of a kind).
  json models = json::array();
  std::map<std::string, std::pair<double, std::size_t>> best_of_kind;
  for (const json& r : doc.at("runs")) {
    if (r.at("seed").is_null()) continue;
    const json& t = r.at("training");
    const double score = num(t, "best_score");
    json m{{"kind", r.at("model")},
           {"seed", r.at("seed")},
           {"file", rel(group_dir / r.at("model_file").get<std::string>(), catalog_dir)},
           {"selection", t.value("selection", "")},
           {"validation_score", number_or_null(score)},
           {"epochs", t.value("epochs", json(nullptr))},
           {"best_epoch", t.value("best_epoch", json(nullptr))},
           {"train_total_s", t.value("train_total_s", json(nullptr))},
           {"heldout", heldout_json(r)},
           {"certificate", certificate_json(r)},
           {"selected", false}};
    const std::string kind = r.at("model").get<std::string>();
    const double key = std::isfinite(score) ? score : std::numeric_limits<double>::infinity();
    auto it = best_of_kind.find(kind);
    if (it == best_of_kind.end() || key < it->second.first) best_of_kind[kind] = {key, models.size()};
    models.push_back(std::move(m));
  }
  for (const auto& [kind, best] : best_of_kind) models[best.second]["selected"] = true;

  // The recommendation: the recommended kind's selected seed if it is certified, else its certified
  // seed with the best validation score, else the car's ACC law (rational by construction).
  std::optional<std::size_t> pick;
  double pick_score = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < models.size(); ++i) {
    const json& m = models[i];
    if (m["kind"] != recommend || m["certificate"]["verdict"] != "proved") continue;
    const double s = m["validation_score"].is_number() ? m["validation_score"].get<double>() : std::numeric_limits<double>::infinity();
    if (m["selected"].get<bool>()) {
      pick = i;
      break;
    }
    if (!pick || s < pick_score) {
      pick = i;
      pick_score = s;
    }
  }
  if (pick) {
    const json& m = models[*pick];
    entry["recommended"] = {{"kind", m["kind"]}, {"seed", m["seed"]}, {"file", m["file"]}, {"certified", true},
                            {"reason", m["selected"].get<bool>() ? "the selected seed of " + recommend + ", certified"
                                                                 : "the certified seed of " + recommend +
                                                                       " with the best validation score (the selected seed is not certified)"}};
    json sup = support_json(catalog_dir / m["file"].get<std::string>());
    for (auto it = sup.begin(); it != sup.end(); ++it) entry[it.key()] = it.value();
  } else if (physics.contains("acc")) {
    // The law is rational by construction (models/acc.h); the catalogue did not certify it.
    const bool certify_ran = std::any_of(models.begin(), models.end(), [](const json& m) {
      return m["certificate"]["verdict"] != "not_run";
    });
    entry["recommended"] = {{"kind", "acc"},
                            {"seed", nullptr},
                            {"file", physics["acc"]["file"]},
                            {"certified", false},
                            {"rational_by_construction", true},
                            {"reason", certify_ran ? "no certified " + recommend + " model: the car's ACC law, rational by construction"
                                                   : "certification was not run (--certify-budget 0): the car's ACC law, "
                                                     "rational by construction"}};
  } else {
    entry["recommended"] = nullptr;
  }
  entry["models"] = models;
  return entry;
}

namespace {

std::string cell(const json& x, int digits = 2) {
  if (!x.is_number()) return "–";
  return fmt(x.get<double>(), digits);
}

// The selected model of `kind` in an entry, or null.
const json* selected(const json& entry, const std::string& kind) {
  for (const json& m : entry.at("models")) {
    if (m["kind"] == kind && m["selected"].get<bool>()) return &m;
  }
  return nullptr;
}

std::string heldout_cell(const json& h) {
  std::string s = cell(h.at("cl_spacing_rmse"));
  const int crashes = h.value("crashes", 0);
  if (crashes > 0) s += " (" + std::to_string(crashes) + " crash" + (crashes > 1 ? "es" : "") + ")";
  return s;
}

}  // namespace

std::string catalog_markdown(const json& catalog) {
  const json& settings = catalog.at("settings");
  const std::vector<std::string> kinds = settings.at("kinds").get<std::vector<std::string>>();
  const std::string recommend = settings.at("recommend").get<std::string>();
  std::ostringstream md;
  md << "# Catalogue: one model per car\n\n";
  md << "Made by `" << catalog.value("command", std::string("racer-train catalog")) << "`.\n\n";
  md << "Rule `--group " << settings.at("group").get<std::string>() << "`; hold-out rule: " << settings.at("holdout_rule").get<std::string>()
     << ". Kinds " << [&] {
          std::string s;
          for (const auto& k : kinds) s += (s.empty() ? "" : ", ") + k;
          return s;
        }()
     << ", seeds " << settings.at("seeds").dump() << ", recommended kind " << recommend << ".\n\n";
  md << "Held-out closed-loop spacing RMSE (m, pooled over the car's test runs; crashes in brackets); the learned kinds "
        "at their selected seed (lowest validation score). λ₂ ≥ 0: the ACC law is string stable.\n\n";
  md << "| car | setting | runs train / val / test | ACC law T (s), λ₂ | ACC law | OVRV (trajectory)";
  for (const auto& k : kinds) md << " | " << k;
  md << " | certified | recommended |\n|---|---|---|---|---|---";
  for (std::size_t i = 0; i < kinds.size(); ++i) md << "|---";
  md << "|---|---|\n";
  int certified = 0, models = 0, heldout_crashes = 0, heldout_crashes_physics_clean = 0;
  int runs_at_or_below = 0, runs_compared = 0;
  std::map<std::string, std::vector<double>> kind_means;
  std::map<std::string, std::pair<int, int>> certified_by_kind;  // kind -> (proved, models)
  std::vector<double> recommended_rmse, acc_rmse;
  for (const json& e : catalog.at("cars")) {
    const json& ph = e.at("physics");
    md << "| " << e.at("car").get<std::string>() << " | " << (e.at("setting").get<std::string>().empty() ? "–" : e.at("setting").get<std::string>())
       << " | " << e.at("runs").at("train").size() << " / " << e.at("runs").at("validation").size() << " / "
       << e.at("runs").at("test").size() << " | ";
    if (ph.contains("acc")) {
      md << cell(ph["acc"]["params"].value("T", json(nullptr))) << ", " << cell(ph["acc"]["lambda2"]) << " | "
         << heldout_cell(ph["acc"]["heldout"]);
    } else {
      md << "– | –";
    }
    md << " | " << (ph.contains("ovrv") ? heldout_cell(ph["ovrv"]["heldout"]) : "–");
    for (const auto& k : kinds) {
      const json* m = selected(e, k);
      md << " | " << (m ? heldout_cell(m->at("heldout")) : "–");
      if (m && m->at("heldout").at("cl_spacing_rmse").is_number()) kind_means[k].push_back(m->at("heldout")["cl_spacing_rmse"].get<double>());
    }
    int car_certified = 0, car_models = 0;
    for (const json& m : e.at("models")) {
      ++car_models;
      const bool proved = m["certificate"]["verdict"] == "proved";
      car_certified += proved ? 1 : 0;
      auto& [k_proved, k_models] = certified_by_kind[m["kind"].get<std::string>()];
      k_proved += proved ? 1 : 0;
      ++k_models;
      // A crash counts against the acceptance where the car's physics drives that run without one.
      for (std::size_t i = 0; i < m["heldout"]["per_run"].size(); ++i) {
        if (!m["heldout"]["per_run"][i]["crash"].get<bool>()) continue;
        ++heldout_crashes;
        const bool physics_crashed = ph.contains("acc") && i < ph["acc"]["heldout"]["per_run"].size() &&
                                     ph["acc"]["heldout"]["per_run"][i]["crash"].get<bool>();
        heldout_crashes_physics_clean += physics_crashed ? 0 : 1;
      }
    }
    certified += car_certified;
    models += car_models;
    md << " | " << car_certified << " of " << car_models << " | ";
    const json& rec = e.at("recommended");
    if (rec.is_null()) {
      md << "none";
    } else {
      md << rec["kind"].get<std::string>() << (rec["seed"].is_null() ? "" : " seed " + rec["seed"].dump());
    }
    md << " |\n";
    // The recommended kind's selected model against the car's ACC law, run by run.
    const json* r = selected(e, recommend);
    if (r && ph.contains("acc")) {
      const json& mine = r->at("heldout").at("per_run");
      const json& law = ph["acc"]["heldout"]["per_run"];
      for (std::size_t i = 0; i < mine.size() && i < law.size(); ++i) {
        if (!mine[i]["cl_spacing_rmse"].is_number() || !law[i]["cl_spacing_rmse"].is_number()) continue;
        ++runs_compared;
        runs_at_or_below += mine[i]["cl_spacing_rmse"].get<double>() <= law[i]["cl_spacing_rmse"].get<double>() ? 1 : 0;
      }
      if (r->at("heldout")["cl_spacing_rmse"].is_number() && ph["acc"]["heldout"]["cl_spacing_rmse"].is_number()) {
        recommended_rmse.push_back(r->at("heldout")["cl_spacing_rmse"].get<double>());
        acc_rmse.push_back(ph["acc"]["heldout"]["cl_spacing_rmse"].get<double>());
      }
    }
  }
  auto mean = [](const std::vector<double>& x) {
    if (x.empty()) return kNaN;
    double s = 0;
    for (double v : x) s += v;
    return s / static_cast<double>(x.size());
  };
  md << "\n## Totals\n\n";
  md << "- Cars: " << catalog.at("cars").size();
  if (!catalog.value("left_out", json::array()).empty()) md << " (left out, too few runs: " << catalog["left_out"].size() << ")";
  md << ".\n";
  for (const json& f : catalog.value("failed", json::array())) {
    md << "- **Failed:** " << f.value("id", "?") << ": " << f.value("error", "") << " (not in the table; --resume retries it).\n";
  }
  md << "- Learned models certified: " << certified << " of " << models;
  if (!certified_by_kind.empty()) {
    md << " (";
    bool first = true;
    for (const auto& [k, n] : certified_by_kind) {
      md << (first ? "" : ", ") << k << " " << n.first << " of " << n.second;
      first = false;
    }
    md << ")";
  }
  md << ".\n";
  md << "- Held-out crashes of learned models: " << heldout_crashes << " (" << heldout_crashes_physics_clean
     << " on runs the car's ACC law drives without one).\n";
  md << "- " << recommend << " (selected seed) at or below the car's ACC law on " << runs_at_or_below << " of "
     << runs_compared << " held-out test files";
  if (runs_compared > 0) md << " (" << fmt(100.0 * runs_at_or_below / runs_compared, 0) << " %)";
  md << "; mean held-out spacing RMSE over the cars " << fmt(mean(recommended_rmse), 2) << " m against "
     << fmt(mean(acc_rmse), 2) << " m for the ACC law.\n";
  for (const auto& [k, x] : kind_means) {
    md << "- " << k << ": mean held-out spacing RMSE " << fmt(mean(x), 2) << " m over " << x.size() << " cars.\n";
  }
  if (catalog.contains("wall_s")) md << "- Wall time of the build: " << fmt(catalog["wall_s"].get<double>() / 60.0, 1) << " min (every session's sum).\n";
  return md.str();
}

}  // namespace racer::cli
