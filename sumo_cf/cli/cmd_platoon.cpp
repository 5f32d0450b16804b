// racer-sumo platoon: N model-driven followers behind a scripted leader on a straight road.
#include <filesystem>
#include <string>
#include <vector>

#include "common/error.h"
#include "runtime/model_file.h"

#include "cli/common.h"
#include "study/leader_profile.h"

namespace racer::sumo::cli {
namespace {

struct PlatoonCliOptions {
  CommonOptions common;
  int vehicles = 10;
  bool vehicles_given = false;
  std::string models;  // comma-separated: one model file per follower
  std::string split = "all";
  std::string leader = "sinusoid";
  DisturbanceSpec disturbance;
  double warmup = 5.0;
  double initial_gap = 0.0;
};

std::vector<std::string> split_commas(const std::string& s) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : s + ",") {
    if (c != ',') {
      cur += c;
    } else if (!cur.empty()) {
      out.push_back(cur);
      cur.clear();
    }
  }
  return out;
}

int run_platoon_cmd(const PlatoonCliOptions& o) {
  if (!o.models.empty() && !o.common.model_path.empty()) throw InputError("give either --model (one for all) or --models (one per follower)");
  Prepared p = prepare(o.common);
  PlatoonOptions po;
  po.common = p.common;
  po.followers = o.vehicles;
  po.warmup_s = o.warmup;
  po.initial_gap_m = o.initial_gap;
  const double dt = o.common.step_length;
  // Every input is read and checked before anything runs or is written.
  if (o.leader == "sinusoid" || o.leader == "step" || o.leader == "dip") {
    if (o.split != "all") throw InputError("--split " + o.split + " needs a leader file (--leader FILE)");
    DisturbanceSpec d = o.disturbance;
    d.kind = parse_disturbance(o.leader);
    po.profile = builtin_profile(d, dt);
  } else {
    std::vector<std::filesystem::path> files;
    for (const auto& f : split_commas(o.leader)) files.emplace_back(f);
    if (files.empty()) throw InputError("--leader: give a built-in profile or one or more files");
    po.profile = profile_from_files(files, dt);
    if (o.split == "test") po.profile = slice_profile(po.profile, po.profile.test_from);
  }
  const Platoon* ref = po.profile.reference ? &*po.profile.reference : nullptr;
  std::vector<LoadedModel> loaded;
  if (!o.models.empty()) {
    const auto files = split_commas(o.models);
    const std::size_t followers = ref ? ref->followers() : static_cast<std::size_t>(o.vehicles);
    if (files.size() != followers) {
      throw InputError("--models", 0, "",
                       "has " + std::to_string(files.size()) + " model files but the platoon has " + std::to_string(followers) +
                           " followers (" + (ref ? "in the leader file " + po.profile.source : "--vehicles") +
                           "): give one model per follower, in platoon order");
    }
    if (o.vehicles_given && static_cast<std::size_t>(o.vehicles) != files.size()) {
      throw InputError("--vehicles " + std::to_string(o.vehicles) + " disagrees with the " + std::to_string(files.size()) +
                       " files of --models");
    }
    for (const auto& f : files) {
      if (!std::filesystem::is_regular_file(f)) throw InputError(f, 0, "", "--models: no such model file");
      loaded.push_back(load_model(f));
      check_model_step(loaded.back().meta, f, dt);
      po.follower_models.push_back({loaded.back().model.get(), Envelope::from_meta(loaded.back().meta, f), f});
    }
    po.followers = static_cast<int>(files.size());
  }
  const StudyResult r = run_platoon(p.model.get(), po);
  write_outputs(o.common, r);
  return 0;
}

const Subcommand kPlatoon{"platoon", "N followers behind a scripted leader on a straight road", [](CLI::App& app) {
  auto o = std::make_shared<PlatoonCliOptions>();
  o->common.safety = "off";  // model evaluation: the model's command exactly
  o->common.set_speed = "model";  // a replay of test-track runs: the setting they were driven with
  add_common_options(app, o->common);
  app.add_option("--vehicles", o->vehicles,
                 "Number of followers behind the leader (all driven by --model; with --models, one per model)")
      ->check(CLI::Range(1, 100000))
      ->capture_default_str()
      ->each([o](const std::string&) { o->vehicles_given = true; });
  app.add_option("--models", o->models,
                 "One model file per follower, comma-separated in platoon order (a heterogeneous platoon, e.g. each "
                 "real car of a replayed run driven by the model trained on its own link)");
  app.add_option("--leader", o->leader,
                 "The leader's speed: sinusoid, step or dip (built in), or a trajectory CSV (pair, platoon3 or "
                 "OpenACC) whose lead vehicle is replayed, or comma-separated pair files of one platoon's links in "
                 "platoon order (e.g. one OpenACC run's per-follower files; aligned in time by the shared vehicles). "
                 "Its followers start from their measured states and are the reference (metrics.json \"replay\": "
                 "speed and spacing RMSE, measured vs simulated amplification per link)")
      ->capture_default_str();
  app.add_option("--split", o->split,
                 "With a leader file: all rows, or test: only the rows in every link's test split (the last 10 %), "
                 "for models trained on the links' training splits")
      ->check(CLI::IsMember({"all", "test"}))
      ->capture_default_str();
  app.add_option("--base-speed", o->disturbance.base_speed, "Built-in leader: cruising speed, m/s")->capture_default_str();
  app.add_option("--amplitude", o->disturbance.amplitude,
                 "Built-in leader: sinusoid amplitude / step size / dip depth, m/s")->capture_default_str();
  app.add_option("--period", o->disturbance.period_s, "Sinusoid period, s")->capture_default_str();
  app.add_option("--rate", o->disturbance.rate, "Dip braking and recovery rate, m/s^2")->capture_default_str();
  app.add_option("--start", o->disturbance.start_s, "Built-in leader: when the disturbance starts, s")->capture_default_str();
  app.add_option("--duration", o->disturbance.duration_s, "Built-in leader: run length, s")->capture_default_str();
  app.add_option("--warmup", o->warmup,
                 "Seconds the followers are scripted (real speeds when replaying) before the model drives")
      ->check(CLI::Range(0.0, 1e6))
      ->capture_default_str();
  app.add_option("--initial-gap", o->initial_gap,
                 "Initial bumper-to-bumper gap of every follower, m (0: the file's gaps, else the model's equilibrium gap at the "
                 "leader's initial speed, else 2 m + 1.5 s x speed)")
      ->capture_default_str();
  return std::function<int()>([o] { return run_platoon_cmd(*o); });
}, 10};

}  // namespace
}  // namespace racer::sumo::cli
