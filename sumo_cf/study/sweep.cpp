#include "study/sweep.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <tuple>

#include "common/atomic_file.h"
#include "common/error.h"
#include "common/text.h"
#include "measure/envelope_check.h"
#include "measure/run_metrics.h"
#include "measure/string_stability.h"
#include "runtime/model_file.h"
#include "sim/user_scenario.h"
#include "sim/xml.h"
#include "study/scenario_run.h"

namespace racer::sumo {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string exact(double x) {
  if (std::isnan(x)) return "nan";
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.17g", x);
  return buf;
}

std::string fixed(double x, int digits) {
  if (!std::isfinite(x)) return "n/a";
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, x);
  return buf;
}

bool parse_int(const std::string& s, int& out) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(s.c_str(), &end, 10);
  if (errno || *end != '\0' || v < 0 || v > 1000000000) return false;
  out = static_cast<int>(v);
  return true;
}

bool parse_double(const std::string& s, double& out) {
  if (s.empty()) return false;
  char* end = nullptr;
  out = std::strtod(s.c_str(), &end);
  return *end == '\0';
}

bool valid_name(const std::string& name) {
  if (name.empty()) return false;
  return std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-' || c == '.';
  });
}

const SweepModel* find_model(const SweepConfig& c, const std::string& name) {
  for (const auto& m : c.models) {
    if (m.name == name) return &m;
  }
  return nullptr;
}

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
  os << "metrics-v5|" << c.human_model << "|" << exact(c.sigma) << "|" << c.backend << "|" << exact(c.step_length) << "|"
     << to_string(c.safety.mode) << " " << exact(c.safety.headway_s) << " " << exact(c.safety.decel) << " "
     << exact(c.safety.accel) << " " << exact(c.safety.handover.take_back_margin_v) << " "
     << exact(c.safety.handover.take_back_margin_s) << " " << c.safety.handover.hold_steps << "|set-speed "
     << (c.set_speed_from_road ? "road" : "model") << "|" << scenario;
  if (scenario == "ring") {
    os << " " << c.ring_vehicles << " " << exact(c.ring_length_m) << " " << exact(c.ring_duration_s) << " "
       << exact(c.ring_perturb_at_s) << " " << exact(c.ring_perturb_decel) << " " << exact(c.ring_perturb_s);
  } else if (scenario == "bottleneck") {
    os << " " << exact(c.bottleneck_length_m) << " " << exact(c.bottleneck_neck_start_m) << " "
       << exact(c.bottleneck_neck_end_m) << " " << exact(c.bottleneck_demand) << " " << exact(c.bottleneck_duration_s) << " "
       << exact(c.bottleneck_warmup_s) << " " << exact(c.bottleneck_perturb_decel) << " " << exact(c.bottleneck_perturb_s);
  } else if (scenario == "onramp") {
    os << " " << c.onramp_lanes << " " << exact(c.onramp_demand) << " " << exact(c.onramp_ramp_demand) << " "
       << exact(c.onramp_duration_s) << " " << exact(c.onramp_warmup_s);
  } else if (scenario == "platoon") {
    os << " " << c.platoon_followers << " " << exact(c.platoon_duration_s);
  } else {
    // A user's scenario: its files' contents (a changed route file must not reuse old rows).
    os << " " << c.from_type << " " << exact(c.scenario_end_s) << " " << exact(c.scenario_warmup_s) << " "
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
    if (!valid_name(std::string(1, ch))) ch = '_';
  }
  return is_builtin_scenario(name) ? name + "_user" : name;
}

SweepJob parse_job(const std::string& key, const SweepConfig* config) {
  const auto parts = split(key, ':');
  SweepJob j;
  const bool known = parts.size() == 4 && (is_builtin_scenario(parts[0]) || (config && !config->sumocfg.empty() &&
                                                                             parts[0] == config->user_scenario_name()));
  if (!known || !valid_name(parts[1]) || !parse_int(parts[2], j.penetration) || j.penetration > 100 || !parse_int(parts[3], j.seed)) {
    throw InputError("malformed job '" + key + "' (scenario:model:penetration:seed, e.g. ring:ovrv:40:3)");
  }
  j.scenario = parts[0];
  j.model = parts[1];
  return j;
}

std::vector<SweepJob> sweep_jobs(const SweepConfig& c) {
  for (const auto& m : c.models) {
    if (!valid_name(m.name) || m.name == kHumanModel) {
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
  if (const SweepModel* m = find_model(c, model); m && !m->path.empty()) h = fnv1a(read_file(m->path), h);
  h = fnv1a(model == kHumanModel ? "|human" : model == kSumoAccModel ? "|sumo-acc" : "|file", h);
  char buf[20];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

std::string results_header() {
  std::string h = "config,scenario,model,penetration,seed";
  for (const auto& n : run_metric_names()) h += "," + n;
  return h + "\n";
}

std::string format_row(const std::string& fingerprint, const ResultRow& row) {
  std::string line = fingerprint + "," + row.job.scenario + "," + row.job.model + "," + std::to_string(row.job.penetration) +
                     "," + std::to_string(row.job.seed);
  for (double v : row.values) line += "," + exact(v);
  return line + "\n";
}

std::vector<ResultRow> read_results(const std::filesystem::path& csv, const SweepConfig& config) {
  std::vector<ResultRow> rows;
  if (!std::filesystem::exists(csv)) return rows;
  const std::string text = read_file(csv);
  const std::size_t columns = 5 + run_metric_names().size();
  std::map<std::string, std::string> fingerprints;
  std::set<std::string> seen;
  std::size_t pos = 0, line_no = 0;
  while (pos < text.size()) {
    const auto nl = text.find('\n', pos);
    if (nl == std::string::npos) break;  // truncated last line: the run that wrote it did not finish
    const std::string line = text.substr(pos, nl - pos);
    pos = nl + 1;
    ++line_no;
    if (line_no == 1) {
      if (line + "\n" != results_header()) {
        throw InputError(csv.string(), 1, "", "not a racer-sumo sweep results file (or one with other columns)");
      }
      continue;
    }
    const auto f = split(line, ',');
    if (f.size() != columns) continue;
    ResultRow r;
    double v = 0.0;
    bool ok = valid_name(f[2]) && parse_int(f[3], r.job.penetration) && parse_int(f[4], r.job.seed);
    for (std::size_t i = 5; ok && i < f.size(); ++i) {
      ok = parse_double(f[i], v);
      r.values.push_back(v);
    }
    if (!ok) continue;
    r.job.scenario = f[1];
    r.job.model = f[2];
    const std::string which = r.job.scenario + ":" + r.job.model;
    auto it = fingerprints.find(which);
    if (it == fingerprints.end()) {
      const bool known = (r.job.model == kHumanModel || find_model(config, r.job.model)) &&
                         (is_builtin_scenario(r.job.scenario) ||
                          (!config.sumocfg.empty() && r.job.scenario == config.user_scenario_name()));
      it = fingerprints.emplace(which, known ? config_fingerprint(config, r.job.scenario, r.job.model) : "").first;
    }
    if (it->second.empty() || f[0] != it->second) continue;
    if (!seen.insert(r.job.key()).second) continue;  // a run done twice (two workers): the first counts
    rows.push_back(std::move(r));
  }
  return rows;
}

void repair_results(const std::filesystem::path& csv) {
  if (!std::filesystem::exists(csv)) return;
  const std::string text = read_file(csv);
  if (text.empty() || text.back() == '\n') return;
  const auto nl = text.rfind('\n');
  std::filesystem::resize_file(csv, nl == std::string::npos ? 0 : nl + 1);
}

void append_result(const std::filesystem::path& csv, const std::string& fingerprint, const ResultRow& row) {
  const int fd = ::open(csv.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) throw InputError(csv.string(), 0, "", std::string("cannot open the results file: ") + std::strerror(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  if (::flock(fd, LOCK_EX) != 0) throw InputError(csv.string(), 0, "", "cannot lock the results file");
  std::string text = format_row(fingerprint, row);
  const off_t size = ::lseek(fd, 0, SEEK_END);
  if (size == 0) text = results_header() + text;
  const char* p = text.data();
  std::size_t left = text.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw InputError(csv.string(), 0, "", std::string("cannot append to the results file: ") + std::strerror(errno));
    p += n;
    left -= static_cast<std::size_t>(n);
  }
  ::fdatasync(fd);
}

std::vector<double> run_sweep_job(const SweepConfig& c, const SweepJob& job) {
  std::unique_ptr<CarFollowingModel> model;
  StudyCommon common;
  if (job.model != kHumanModel) {
    const SweepModel* m = find_model(c, job.model);
    if (!m) throw InputError("job '" + job.key() + "': no model of that name in this sweep");
    if (!m->path.empty()) {
      LoadedModel loaded = load_model(m->path);
      check_model_step(loaded.meta, m->path, c.step_length);
      model = std::move(loaded.model);
      common.envelope = Envelope::from_meta(loaded.meta, m->path);
    }
  }
  common.session.backend = parse_backend(c.backend);
  common.session.seed = job.seed;
  common.session.step_length_s = c.step_length;
  common.netconvert = c.netconvert;
  common.type.car_follow_model = "ACC";  // the equipped vehicles' own type: SUMO's ACC
  std::string dir_name = job.key();
  std::replace(dir_name.begin(), dir_name.end(), ':', '_');
  const std::filesystem::path work = std::filesystem::absolute(c.out_dir) / "work" / dir_name;
  std::error_code ec;
  std::filesystem::remove_all(work, ec);  // a killed earlier attempt may have left files
  common.work_dir = work;
  common.record = true;
  common.mixed.enabled = true;
  common.mixed.share = job.penetration / 100.0;
  common.mixed.seed = static_cast<std::uint64_t>(job.seed);
  common.mixed.human_model = c.human_model;
  common.mixed.sigma = c.sigma;
  common.warn = [](const std::string& msg) { std::fprintf(stderr, "racer-sumo: warning: %s\n", msg.c_str()); };
  common.safety = c.safety;
  common.set_speed_from_road = c.set_speed_from_road;

  StudyResult r;
  RunMetricsOptions mo;
  if (job.scenario == "ring") {
    RingOptions o;
    o.common = common;
    o.vehicles = c.ring_vehicles;
    o.ring.circumference_m = c.ring_length_m;
    o.duration_s = c.ring_duration_s;
    o.perturb_at_s = c.ring_perturb_at_s;
    o.perturb_decel = c.ring_perturb_decel;
    o.perturb_s = c.ring_perturb_s;
    r = run_ring(model.get(), o);
    mo.from_s = o.perturb_at_s;
    mo.loop_x_m = 1.0;  // the ring's induction loop: 1 m into q0, where positions start
    mo.ring_length_m = r.metrics.value("ring_length_m", c.ring_length_m);
    mo.amplification = RunMetricsOptions::Amplification::kRingGrowth;
    mo.growth_from_s = o.perturb_at_s + o.perturb_s + 10.0;  // once the pulse has spread to its followers
  } else if (job.scenario == "bottleneck") {
    BottleneckOptions o;
    o.common = common;
    o.road.length_m = c.bottleneck_length_m;
    o.road.neck_start_m = c.bottleneck_neck_start_m;
    o.road.neck_end_m = c.bottleneck_neck_end_m;
    o.road.vehicles_per_hour = c.bottleneck_demand;
    o.road.duration_s = c.bottleneck_duration_s;
    o.warmup_s = c.bottleneck_warmup_s;
    o.perturb_decel = c.bottleneck_perturb_decel;
    o.perturb_s = c.bottleneck_perturb_s;
    r = run_bottleneck(model.get(), o);
    mo.from_s = o.warmup_s;
    // Traces start at 0 with the front one vehicle length into the road ("base" departures).
    mo.loop_x_m = o.road.neck_end_m + o.road.detector_pos_m - common.type.length_m;
    mo.amplification = RunMetricsOptions::Amplification::kPulseFollowers;
    mo.pulsed_vehicle = r.metrics["perturbation"].value("vehicle", "");
    mo.section_x0 = o.road.neck_start_m - common.type.length_m;
    mo.section_x1 = o.road.neck_end_m - common.type.length_m;
  } else if (job.scenario == "onramp") {
    OnRampOptions o;
    o.common = common;
    o.road.lanes = c.onramp_lanes;
    o.road.main_vehicles_per_hour = c.onramp_demand;
    o.road.ramp_vehicles_per_hour = c.onramp_ramp_demand;
    o.road.duration_s = c.onramp_duration_s;
    o.warmup_s = c.onramp_warmup_s;
    r = run_onramp(model.get(), o);
    mo.from_s = o.warmup_s;
  } else if (job.scenario != "platoon") {
    // The user's scenario: its own vehicles are the humans; a share of from_type's is switched.
    ScenarioRunOptions o;
    o.sumocfg = c.sumocfg;
    o.session = common.session;
    o.safety = common.safety;
    o.set_speed_from_road = common.set_speed_from_road;
    o.sumo_seed_set = true;
    o.seed = static_cast<std::uint64_t>(job.seed);
    o.step_length_s = c.step_length;
    o.end_s = c.scenario_end_s > 0.0 ? c.scenario_end_s : -1.0;
    o.warmup_s = c.scenario_warmup_s;
    o.work_dir = work / "run";
    o.warn = common.warn;
    o.note = [](const std::string&) {};
    if (job.model != kHumanModel && job.penetration > 0) {
      FleetEntry e;
      e.type = "racer_" + job.model;
      if (model) {
        e.model = std::shared_ptr<const CarFollowingModel>(std::move(model));
        e.source = find_model(c, job.model)->path;
        e.envelope = common.envelope;
      }
      e.data_step_s = c.step_length;
      e.data_step_known = true;
      o.fleet.push_back(e);
      o.share = job.penetration / 100.0;
      o.from_type = c.from_type;
    }
    ScenarioRunResult sr = run_scenario(o);
    r.metrics = std::move(sr.metrics);
    r.steps = sr.steps;
    r.wall_s = sr.wall_s;
    mo.from_s = c.scenario_warmup_s;
  } else {
    PlatoonOptions o;
    o.common = common;
    o.followers = c.platoon_followers;
    DisturbanceSpec d;
    d.kind = Disturbance::kDip;
    d.start_s = 20.0;
    d.duration_s = c.platoon_duration_s;
    o.profile = builtin_profile(d, c.step_length);
    o.warmup_s = 5.0;
    r = run_platoon(model.get(), o);
    mo.from_s = d.start_s;
    // Half-way along the leader's drive, where the road's induction loop is.
    mo.loop_x_m = r.traces.empty() || r.traces[0].x.empty() ? 0.0 : 0.5 * (r.traces[0].x.front() + r.traces[0].x.back());
  }
  if (c.trajectories && !r.traces.empty() && !c.seeds.empty() && job.seed == c.seeds.front() && !c.penetrations.empty() &&
      (job.penetration == *std::min_element(c.penetrations.begin(), c.penetrations.end()) ||
       job.penetration == *std::max_element(c.penetrations.begin(), c.penetrations.end()))) {
    write_file_atomically(std::filesystem::path(c.out_dir) / "trajectories" / (dir_name + ".csv"), traces_csv(r.traces),
                          Overwrite::kYes);
  }
  std::filesystem::remove_all(work, ec);
  return run_metrics(r, mo);
}

double t975(std::size_t dof) {
  static const double table[] = {12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
                                 2.201,  2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
                                 2.080,  2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042};
  if (dof == 0) return kNaN;
  if (dof <= 30) return table[dof - 1];
  return 1.96 + 2.4 / static_cast<double>(dof);  // within 0.005 of the exact quantile beyond 30
}

std::vector<Aggregate> aggregate(const SweepConfig& c, const std::vector<ResultRow>& rows) {
  const std::size_t nm = run_metric_names().size();
  const std::set<int> seeds(c.seeds.begin(), c.seeds.end());
  std::vector<Aggregate> out;
  for (const auto& sc : c.scenarios) {
    for (const auto& m : c.models) {
      for (int p : c.penetrations) {
        Aggregate a;
        a.scenario = sc;
        a.model = m.name;
        a.penetration = p;
        const std::string row_model = p == 0 ? kHumanModel : m.name;
        std::vector<std::vector<double>> values(nm);
        for (const auto& r : rows) {
          if (r.job.scenario != sc || r.job.model != row_model || r.job.penetration != p || !seeds.count(r.job.seed)) continue;
          ++a.runs;
          for (std::size_t i = 0; i < nm && i < r.values.size(); ++i) {
            if (std::isfinite(r.values[i])) values[i].push_back(r.values[i]);
          }
        }
        for (std::size_t i = 0; i < nm; ++i) {
          const auto& v = values[i];
          double mean = kNaN, ci = kNaN;
          if (!v.empty()) {
            double s = 0.0;
            for (double x : v) s += x;
            mean = s / static_cast<double>(v.size());
            if (v.size() >= 2) {
              double ss = 0.0;
              for (double x : v) ss += (x - mean) * (x - mean);
              ci = t975(v.size() - 1) * std::sqrt(ss / static_cast<double>(v.size() - 1)) / std::sqrt(static_cast<double>(v.size()));
            }
          }
          a.mean.push_back(mean);
          a.ci95.push_back(ci);
        }
        out.push_back(std::move(a));
      }
    }
  }
  return out;
}

std::string aggregates_csv(const std::vector<Aggregate>& aggregates) {
  std::string out = "scenario,model,penetration,runs";
  for (const auto& n : run_metric_names()) out += "," + n + "_mean," + n + "_ci95";
  out += "\n";
  for (const auto& a : aggregates) {
    out += a.scenario + "," + a.model + "," + std::to_string(a.penetration) + "," + std::to_string(a.runs);
    for (std::size_t i = 0; i < a.mean.size(); ++i) out += "," + exact(a.mean[i]) + "," + exact(a.ci95[i]);
    out += "\n";
  }
  return out;
}

namespace {

std::size_t metric_index(const std::string& name) {
  const auto& names = run_metric_names();
  return static_cast<std::size_t>(std::find(names.begin(), names.end(), name) - names.begin());
}

// A Markdown table of one scenario: a row per penetration, a column per model, cell(aggregate) in
// each cell ("—" where no run has that combination).
template <class Cell>
std::string penetration_table(const SweepConfig& c, const std::string& scenario, const std::vector<Aggregate>& aggs,
                              Cell&& cell) {
  std::ostringstream md;
  md << "| penetration |";
  for (const auto& m : c.models) md << " " << m.name << " |";
  md << "\n|---|";
  for (std::size_t i = 0; i < c.models.size(); ++i) md << "---|";
  md << "\n";
  for (int p : c.penetrations) {
    md << "| " << p << " % |";
    for (const auto& m : c.models) {
      const Aggregate* a = nullptr;
      for (const auto& x : aggs) {
        if (x.scenario == scenario && x.model == m.name && x.penetration == p) a = &x;
      }
      md << " " << (a && a->runs ? cell(*a, m, p) : std::string("—")) << " |";
    }
    md << "\n";
  }
  return md.str();
}

std::string mean_ci(const Aggregate& a, std::size_t i) {
  return fixed(a.mean[i], 3) + (std::isfinite(a.ci95[i]) ? " ± " + fixed(a.ci95[i], 3) : "");
}

// The driver layer's numbers per run, and every run where it acted (or where a car collided).
std::string driver_layer_section(const SweepConfig& c, const std::vector<ResultRow>& rows,
                                 const std::vector<Aggregate>& aggs) {
  const std::size_t ci = metric_index("collisions"), ii = metric_index("safety_interventions"),
                    hi = metric_index("handover_share"), oi = metric_index("own_command_share");
  std::ostringstream md;
  md << "## Driver layer: collisions, interventions, hand-overs\n\n"
     << "Safety layer `" << to_string(c.safety.mode) << "`"
     << (c.safety.on() ? " (SUMO's safe speed bounds every model command; outside a model's training envelope SUMO's "
                         "model of the vehicle type drives)."
                       : " (the models' commands are applied exactly).")
     << " Per model and penetration: collisions / interventions per 1000 model vehicle-steps / share of those "
        "steps handed to SUMO / own command: of the steps with a leader, the share the car's own model drove as it "
        "commanded (free road left out: there the set-speed rule drives, whatever the model) (means over seeds). "
        "Then who drove every one of those steps: learned (the model's learned part in authority) / own physics "
        "(a physical law, or a blended model outside its training support) / free road (no leader: the set-speed "
        "rule) / bounded by SUMO's safe speed / handed to SUMO; they sum to 100 %.\n\n";
  const std::size_t li = metric_index("learned_share"), pi = metric_index("own_physics_share"),
                    fi = metric_index("free_road_share"), bi = metric_index("safe_speed_bounded_share"),
                    di = metric_index("handed_to_sumo_share");
  const auto pct = [](double x) { return fixed(100.0 * x, 1) + " %"; };
  for (const auto& sc : c.scenarios) {
    md << "### " << sc << "\n\n"
       << penetration_table(c, sc, aggs,
                            [&](const Aggregate& a, const SweepModel& m, int p) {
                              if (p == 0 || m.path.empty()) return fixed(a.mean[ci], 1) + " / — / — / —";  // no model drove
                              return fixed(a.mean[ci], 1) + " / " + fixed(a.mean[ii], 1) + " / " + pct(a.mean[hi]) + " / " +
                                     pct(a.mean[oi]);
                            })
       << "\nWho drove (learned / own physics / free road / bounded / handed to SUMO):\n\n"
       << penetration_table(c, sc, aggs,
                            [&](const Aggregate& a, const SweepModel& m, int p) {
                              if (p == 0 || m.path.empty()) return std::string("—");  // no model drove
                              return pct(a.mean[li]) + " / " + pct(a.mean[pi]) + " / " + pct(a.mean[fi]) + " / " +
                                     pct(a.mean[bi]) + " / " + pct(a.mean[di]);
                            })
       << "\n";
  }
  std::ostringstream flagged;
  std::size_t with_interventions = 0, with_collisions = 0;
  for (const auto& r : rows) {
    const double interventions = r.values[ii], collisions = r.values[ci];
    if (!(interventions > 0.0) && !(collisions > 0.0)) continue;
    with_interventions += interventions > 0.0;
    with_collisions += collisions > 0.0;
    const bool bug = collisions > 0.0 && c.safety.on() && find_model(c, r.job.model) && !find_model(c, r.job.model)->path.empty();
    flagged << "| " << r.job.scenario << " | " << r.job.model << " | " << r.job.penetration << " % | " << r.job.seed << " | "
            << fixed(collisions, 0) << (bug ? " **(with the safety layer on: a bug, please report it)**" : "") << " | "
            << fixed(interventions, 2) << " | " << fixed(100.0 * r.values[hi], 1) << " % |\n";
  }
  // Pooled over the whole sweep, weighted by each run's model vehicle-steps.
  const std::size_t wi = metric_index("model_vehicle_steps");
  md << "Over the whole sweep (every scenario and penetration, pooled by vehicle-steps; own command over the pooled "
        "steps with a leader):\n\n"
     << "| model | model vehicle-steps | own command | interventions / 1000 | handed over | learned | own physics | "
        "free road | bounded |\n|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& m : c.models) {
    if (m.path.empty()) continue;
    // Step counts from each run's shares times its steps: pooled, the shares are ratios of sums.
    double steps = 0.0, interventions = 0.0, handed = 0.0, learned = 0.0, physics = 0.0, free_road = 0.0;
    for (const auto& r : rows) {
      const double w = r.values[wi];
      if (r.job.model != m.name || !(w > 0.0)) continue;
      steps += w;
      interventions += w * r.values[ii] / 1000.0;
      handed += w * r.values[hi];
      learned += w * r.values[li];
      physics += w * r.values[pi];
      free_road += w * r.values[fi];
    }
    const auto of = [&](double x, double total) { return total > 0 ? pct(x / total) : std::string("—"); };
    md << "| " << m.name << " | " << fixed(steps, 0) << " | " << of(learned + physics, steps - free_road) << " | "
       << (steps > 0 ? fixed(1000.0 * interventions / steps, 2) : "—") << " | " << of(handed, steps) << " | "
       << of(learned, steps) << " | " << of(physics, steps) << " | " << of(free_road, steps) << " | "
       << of(interventions, steps) << " |\n";
  }
  md << "\n**" << with_interventions << " of " << rows.size() << " runs had safety interventions, " << with_collisions
     << " had collisions.**";
  if (with_interventions + with_collisions > 0) {
    md << " Their numbers describe the model together with the layer that kept it from crashing:\n\n"
       << "| scenario | model | penetration | seed | collisions | interventions / 1000 | hand-over |\n"
       << "|---|---|---|---|---|---|---|\n"
       << flagged.str();
  }
  md << "\n\n";
  return md.str();
}

// Where each scenario puts each model, against the states the model was trained on.
std::string envelope_section(const SweepConfig& c) {
  std::ostringstream md;
  md << "## Scenarios against the models' training envelopes\n\n"
     << "Each scenario's equilibrium states (ring: the uniform flow at its spacing; bottleneck: free flow at the "
        "limit and the neck; platoon: the leader's slowest and fastest speed; on-ramp: the motorway and the ramp at "
        "their limits; a user's scenario: its fastest lane at the equipped type's desired speed), at the model's own equilibrium, "
        "against the speeds and spacings its training data covered. Outside, a model answers by extrapolation, "
        "and with the safety layer on those vehicles are handed to SUMO's model (the hand-over share above), "
        "unless the model is defined everywhere (a physical law, or a learned model blended with its physics): "
        "that one drives there itself, on the true state.\n\n"
     << "| model | trained v (m/s) | trained s (m) |";
  for (const auto& sc : c.scenarios) md << " " << sc << " |";
  md << "\n|---|---|---|";
  for (std::size_t i = 0; i < c.scenarios.size(); ++i) md << "---|";
  md << "\n";
  const VehicleTypeSpec type;
  const BottleneckSpec road;
  const OnRampSpec onramp;
  // A user's scenario: its fastest lane at the desired speed of the equipped type.
  double user_speed = 0.0;
  std::string user_where;
  if (!c.sumocfg.empty()) {
    UserScenarioOptions uo;
    uo.work_dir = c.out_dir / "work" / "report";
    const UserScenario sc = read_user_scenario(c.sumocfg, uo);
    const auto t = sc.vtypes.find(c.from_type);
    user_speed = t == sc.vtypes.end() ? sc.max_speed_limit_mps
                                      : std::min(sc.max_speed_limit_mps * t->second.speed_factor, t->second.max_speed);
    user_where = "fastest lane (edge " + sc.fastest_edge + ")";
    std::error_code ec;
    std::filesystem::remove_all(uo.work_dir, ec);
  }
  for (const auto& m : c.models) {
    if (m.path.empty()) continue;
    const LoadedModel loaded = load_model(m.path);
    const Envelope e = Envelope::from_meta(loaded.meta, m.path);
    md << "| " << m.name << " | " << fixed(e.v_min, 1) << "–" << fixed(e.v_max, 1)
       << (e.from_model ? "" : " (no envelope in the file)") << " | " << fixed(e.s_min, 1) << "–" << fixed(e.s_max, 1) << " |";
    for (const auto& sc : c.scenarios) {
      EnvelopeCheck check;
      if (sc == "ring") {
        check = check_ring(*loaded.model, e, c.ring_length_m, c.ring_vehicles, type.length_m);
      } else if (sc == "bottleneck") {
        check = check_bottleneck(*loaded.model, e, road.speed_limit, road.neck_speed_limit, c.bottleneck_demand, type.length_m);
      } else if (sc == "onramp") {
        check = check_speeds(*loaded.model, e, {{"motorway at its limit", onramp.speed_limit}, {"ramp at its limit", onramp.ramp_speed_limit}});
      } else if (sc != "platoon") {
        check = check_speeds(*loaded.model, e, {{user_where, user_speed}});
      } else {
        const DisturbanceSpec d;
        check = check_platoon(*loaded.model, e, d.base_speed - d.amplitude, d.base_speed);
      }
      std::string cell;
      for (const auto& p : check.points) {
        const std::string why = describe_exits(p.exits & EnvelopePolicy::kHandOverExits);
        cell += (cell.empty() ? "" : "; ") + p.what + ": " +
                (std::isfinite(p.v) && std::isfinite(p.s) ? fixed(p.v, 1) + " m/s at " + fixed(p.s, 1) + " m"
                                                          : std::string("no equilibrium")) +
                (p.inside() ? "" : " **outside**" + (why.empty() ? std::string() : " (" + why + ")"));
      }
      md << " " << cell << " |";
    }
    md << "\n";
  }
  md << "\n";
  return md.str();
}

}  // namespace

void write_sweep_report(const SweepConfig& c, const std::vector<ResultRow>& rows) {
  const std::filesystem::path out(c.out_dir);
  const auto aggs = aggregate(c, rows);
  write_file_atomically(out / "aggregate.csv", aggregates_csv(aggs), Overwrite::kYes);

  // Analytic string stability of every model file over a grid of equilibrium speeds.
  std::vector<double> speeds;
  for (double v = 5.0; v <= 30.0 + 1e-9; v += 5.0) speeds.push_back(v);
  std::string ss_csv = "model,speed_mps,spacing_m,f_s,f_v,f_dv,lambda2,stable\n";
  std::string ss_md = "| model |";
  for (double v : speeds) ss_md += " " + fixed(v, 0) + " m/s |";
  ss_md += "\n|---|";
  for (std::size_t i = 0; i < speeds.size(); ++i) ss_md += "---|";
  ss_md += "\n";
  for (const auto& m : c.models) {
    if (m.path.empty()) continue;
    const auto model = load_model(m.path).model;
    ss_md += "| " + m.name + " |";
    for (const auto& p : string_stability(*model, speeds)) {
      ss_csv += m.name + "," + exact(p.v) + "," + exact(p.s) + "," + exact(p.f_s) + "," + exact(p.f_v) + "," + exact(p.f_dv) +
                "," + exact(p.lambda2) + "," + (std::isfinite(p.lambda2) ? (p.stable() ? "1" : "0") : "") + "\n";
      // The condition presumes a rational law (f_s > 0, f_v < 0, f_dv >= 0); say where it is not.
      std::string why;
      if (p.f_s <= 0.0) why += " f_s ≤ 0";
      if (p.f_v >= 0.0) why += " f_v ≥ 0";
      if (p.f_dv < 0.0) why += " f_Δv < 0";
      ss_md += " " + (std::isfinite(p.lambda2) ? fixed(p.lambda2, 3) + (p.stable() ? " (stable)" : " (**unstable**)") +
                                                     (why.empty() ? "" : " irrational:" + why)
                                               : std::string("no equilibrium")) + " |";
    }
    ss_md += "\n";
  }
  write_file_atomically(out / "string_stability.csv", ss_csv, Overwrite::kYes);

  std::ostringstream md;
  md << "# ACC penetration sweep\n\n"
     << "Scenarios " << [&] { std::string s; for (const auto& x : c.scenarios) s += (s.empty() ? "" : ", ") + x; return s; }()
     << "; penetrations";
  for (int p : c.penetrations) md << " " << p << " %";
  md << "; " << c.seeds.size() << " seeds; humans: SUMO " << c.human_model << " with sigma " << c.sigma
     << "; equipped vehicles at random places fixed by the seed. " << rows.size() << " runs in `runs.csv`; "
     << "means and 95 % confidence intervals (Student t over seeds) in `aggregate.csv`. The 0 % runs have no "
     << "equipped vehicle and are shared by every model.\n\n"
     << "Metrics: throughput at the induction loop (veh/h), maximum flow over 60 s, mean speed and speed "
     << "standard deviation over all vehicles, share of time stopped (< 1 m/s) and stops per vehicle "
     << "(stop-and-go), amplification: the per-vehicle growth factor of a small braking pulse (> 1: disturbances "
     << "grow; ring: vehicle v00 brakes at 20 s, and the spread of speeds across the ring grows or decays, per vehicle "
     << "the disturbance passes; bottleneck: the car nearest the middle of the neck brakes at the end of the "
     << "warm-up, and its followers' deviation from the unperturbed flow through the neck grows or decays from car to "
     << "car: string stability where the neck is saturated, see the envelope table; platoon: the followers' speed "
     << "spread over their leaders'), collisions, minimum time-to-collision (capped at 60 s), and the driver layer's "
     << "interventions per 1000 model vehicle-steps, hand-over share, own-command share (free road left out) and who "
     << "drove (learned, own physics, free road, bounded by SUMO's safe speed, handed to SUMO), and fuel (l/100 km) "
     << "and CO2 (g/km) from SUMO's emission model (HBEFA3/PC_G_EU4 for racer's roads; a user's scenario keeps "
     << "its vTypes' classes) over all, the equipped and the human vehicles (total fuel over total distance; "
     << "`plots/<scenario>_fuel_by_role.png`). On the on-ramp and a user's scenario the traffic numbers come from "
     << "every vehicle's trip (arrivals per hour, distance over time, time stopped) and amplification is not "
     << "measured.\n\n";
  md << driver_layer_section(c, rows, aggs) << envelope_section(c);
  const std::vector<std::string> shown{"throughput_veh_h", "mean_speed_mps", "speed_sd_mps", "stops_per_vehicle",
                                       "amplification", "collisions", "min_ttc_s", "safety_interventions",
                                       "handover_share", "own_command_share", "fuel_l_100km",
                                       "fuel_l_100km_equipped", "fuel_l_100km_human", "co2_g_km"};
  for (const auto& sc : c.scenarios) {
    md << "## " << sc << "\n\n";
    for (const auto& metric : shown) {
      const std::size_t mi = metric_index(metric);
      md << "### " << metric << "\n\n"
         << penetration_table(c, sc, aggs, [&](const Aggregate& a, const SweepModel&, int) { return mean_ci(a, mi); });
      md << "\n![" << sc << " " << metric << "](plots/" << sc << "_" << metric << ".png)\n\n";
    }
  }
  md << "## String stability: analytic and measured\n\n"
     << "λ₂ = f_s / f_v³ · (f_v² / 2 − f_Δv · f_v − f_s) at the equilibrium spacing of each speed (bisection on "
     << "a(s, v, Δv = 0) = 0, central differences of the model's acceleration with a constant history; see "
     << "`string_stability.csv`); λ₂ ≤ 0 is string stable. The condition presumes a rational law (f_s > 0, "
     << "f_v < 0, f_Δv ≥ 0); where a learned model breaks that, the table says so and λ₂ means little.\n\n"
     << ss_md << "\nMeasured amplification along the equipped vehicles at the highest penetration (mean ± 95 % CI):\n\n"
     << "| model |";
  for (const auto& sc : c.scenarios) md << " " << sc << " |";
  md << "\n|---|";
  for (std::size_t i = 0; i < c.scenarios.size(); ++i) md << "---|";
  md << "\n";
  const int top = c.penetrations.empty() ? 100 : *std::max_element(c.penetrations.begin(), c.penetrations.end());
  const std::size_t ai = metric_index("amplification");
  for (const auto& m : c.models) {
    md << "| " << m.name << " |";
    for (const auto& sc : c.scenarios) {
      for (const auto& a : aggs) {
        if (a.scenario == sc && a.model == m.name && a.penetration == top) {
          md << " " << (a.runs ? mean_ci(a, ai) : "—") << " |";
        }
      }
    }
    md << "\n";
  }
  md << "\nTime–space diagrams of the first seed at the lowest and highest penetration: `plots/tsd_*.png` "
     << "(from `trajectories/`).\n";
  write_file_atomically(out / "report.md", md.str(), Overwrite::kYes);
}

}  // namespace racer::sumo
