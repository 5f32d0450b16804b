#include "study/sweep_job.h"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <sstream>
#include <tuple>

#include "common/atomic_file.h"
#include "common/error.h"
#include "common/text.h"
#include "sim/user_scenario.h"
#include "study/fleet_catalog.h"

namespace racer::sumo {

const SweepModel* find_model(const SweepConfig& c, const std::string& name) {
  for (const auto& m : c.models) {
    if (m.name == name) return &m;
  }
  return nullptr;
}

bool is_valid_sweep_name(const std::string& name) {
  if (name.empty()) return false;
  return std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-' || c == '.';
  });
}

bool parse_job_number(const std::string& s, int& out) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(s.c_str(), &end, 10);
  if (errno || *end != '\0' || v < 0 || v > 1000000000) return false;
  out = static_cast<int>(v);
  return true;
}

std::string exact_number(double x) {
  if (std::isnan(x)) return "nan";
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.17g", x);
  return buf;
}

namespace {

// FNV-1a over the bytes of every file the scenario reader parses (the configuration, the network,
// route and additional files with their includes: UserScenario::read_files), read by the one
// reader `run` uses, so the hash sees what the run sees; a missing file is the reader's
// InputError, not a silent skip. Once per configuration and process (it starts sumo once for its
// option table), in a scratch folder it removes again.
struct ScenarioHash {
  // Each file's time of last change and size when it was hashed: unchanged, the hash stands.
  std::vector<std::tuple<std::filesystem::path, std::filesystem::file_time_type, std::uintmax_t>> stamps;
  std::uint64_t hash = 0;
  bool current() const {
    for (const auto& [f, t, n] : stamps) {
      std::error_code ec;
      if (std::filesystem::last_write_time(f, ec) != t || ec || std::filesystem::file_size(f, ec) != n || ec) return false;
    }
    return true;
  }
};

std::uint64_t user_scenario_hash(const std::filesystem::path& sumocfg, const std::string& sumo_binary) {
  static std::map<std::filesystem::path, ScenarioHash> known;
  const auto key = std::filesystem::absolute(sumocfg).lexically_normal();
  if (const auto it = known.find(key); it != known.end() && it->second.current()) return it->second.hash;
  struct Scratch {  // the reader's derived files, removed however the reading ends
    std::filesystem::path dir;
    ~Scratch() {
      std::error_code ec;
      std::filesystem::remove_all(dir, ec);
    }
  } scratch{std::filesystem::temp_directory_path() / ("racer_scenario_hash_" + std::to_string(::getpid()))};
  UserScenarioOptions o;
  o.sumo_binary = sumo_binary;
  o.work_dir = scratch.dir;
  ScenarioHash entry;
  entry.hash = kFnvOffset;
  for (const auto& f : read_user_scenario(key, o).read_files) {
    entry.stamps.emplace_back(f, std::filesystem::last_write_time(f), std::filesystem::file_size(f));
    entry.hash = fnv1a(f.string() + "\n" + read_file(f), entry.hash);
  }
  return (known[key] = std::move(entry)).hash;
}

// What changes a run of `scenario` besides the model: the shared settings and that scenario's own.
std::string run_parameters(const SweepConfig& c, const std::string& scenario) {
  std::ostringstream os;
  os << "metrics-v5|" << c.human_model << "|" << exact_number(c.sigma) << "|" << c.backend << "|" << exact_number(c.step_length) << "|"
     << to_string(c.safety.mode) << " " << exact_number(c.safety.headway_s) << " " << exact_number(c.safety.decel) << " "
     << exact_number(c.safety.accel) << " " << exact_number(c.safety.handover.take_back_margin_v) << " "
     << exact_number(c.safety.handover.take_back_margin_s) << " " << c.safety.handover.hold_steps << "|set-speed "
     << (c.set_speed_from_road ? "road" : "model") << "|" << scenario;
  if (scenario == "ring") {
    os << " " << c.ring_vehicles << " " << exact_number(c.ring_length_m) << " " << exact_number(c.ring_duration_s) << " "
       << exact_number(c.ring_perturb_at_s) << " " << exact_number(c.ring_perturb_decel) << " " << exact_number(c.ring_perturb_s);
  } else if (scenario == "bottleneck") {
    os << " " << exact_number(c.bottleneck_length_m) << " " << exact_number(c.bottleneck_neck_start_m) << " "
       << exact_number(c.bottleneck_neck_end_m) << " " << exact_number(c.bottleneck_demand) << " " << exact_number(c.bottleneck_duration_s) << " "
       << exact_number(c.bottleneck_warmup_s) << " " << exact_number(c.bottleneck_perturb_decel) << " " << exact_number(c.bottleneck_perturb_s);
  } else if (scenario == "onramp") {
    os << " " << c.onramp_lanes << " " << exact_number(c.onramp_demand) << " " << exact_number(c.onramp_ramp_demand) << " "
       << exact_number(c.onramp_duration_s) << " " << exact_number(c.onramp_warmup_s);
  } else if (scenario == "platoon") {
    os << " " << c.platoon_followers << " " << exact_number(c.platoon_duration_s);
  } else {
    // A user's scenario: its files' contents (a changed route file must not reuse old rows).
    os << " " << c.from_type << " " << exact_number(c.scenario_end_s) << " " << exact_number(c.scenario_warmup_s) << " "
       << std::hex << user_scenario_hash(c.sumocfg, UserScenarioOptions{}.sumo_binary) << std::dec;
  }
  return os.str();
}

}  // namespace

std::string SweepJob::key() const {
  return scenario + ":" + model + ":" + std::to_string(penetration) + ":" + std::to_string(seed);
}

bool is_builtin_scenario(const std::string& name) {
  return name == "ring" || name == "bottleneck" || name == "platoon" || name == "onramp";
}

std::string SweepConfig::user_scenario_name() const {
  if (sumocfg.empty()) return "";
  std::string name = sumocfg.stem().string();
  for (char& ch : name) {
    if (!is_valid_sweep_name(std::string(1, ch))) ch = '_';
  }
  return is_builtin_scenario(name) ? name + "_user" : name;
}

SweepJob parse_job(const std::string& key, const SweepConfig* config) {
  const auto parts = split(key, ':');
  SweepJob j;
  const bool known = parts.size() == 4 && (is_builtin_scenario(parts[0]) || (config && !config->sumocfg.empty() &&
                                                                             parts[0] == config->user_scenario_name()));
  if (!known || !is_valid_sweep_name(parts[1]) || !parse_job_number(parts[2], j.penetration) || j.penetration > 100 || !parse_job_number(parts[3], j.seed)) {
    throw InputError("malformed job '" + key + "' (scenario:model:penetration:seed, e.g. ring:ovrv:40:3)");
  }
  j.scenario = parts[0];
  j.model = parts[1];
  return j;
}

std::vector<SweepJob> sweep_jobs(const SweepConfig& c) {
  for (const auto& m : c.models) {
    if (!is_valid_sweep_name(m.name) || m.name == kHumanModel) {
      throw InputError("model name '" + m.name + "': use letters, digits, '_', '-', '.' (and not '" + kHumanModel + "')");
    }
  }
  std::vector<SweepJob> jobs;
  for (const auto& sc : c.scenarios) {
    for (int seed : c.seeds) {
      for (int p : c.penetrations) {
        if (p == 0) {
          jobs.push_back({sc, kHumanModel, 0, seed});
          continue;
        }
        for (const auto& m : c.models) jobs.push_back({sc, m.name, p, seed});
      }
    }
  }
  return jobs;
}

std::string config_fingerprint(const SweepConfig& c, const std::string& scenario, const std::string& model) {
  std::uint64_t h = fnv1a(run_parameters(c, scenario));
  const SweepModel* m = find_model(c, model);
  if (m && !m->path.empty()) h = fnv1a(read_file(m->path), h);
  if (m && m->is_fleet()) {
    // The makes, their weights and every make's model file: a retrained make is a changed run. Not
    // the catalog's own bytes: a catalogue continued with --resume rewrites its wall time and
    // command line, which change no run.
    for (const auto& make : read_fleet_catalog(m->catalog, m->weights).makes) {
      h = fnv1a(make.id + "=" + exact_number(make.weight) + "\n" + read_file(make.model_file), h);
    }
  }
  h = fnv1a(model == kHumanModel ? "|human" : model == kSumoAccModel ? "|sumo-acc" : m && m->is_fleet() ? "|fleet" : "|file", h);
  char buf[20];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

}  // namespace racer::sumo
