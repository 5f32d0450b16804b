#include "study/sweep_store.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <map>
#include <set>

#include "common/atomic_file.h"
#include "common/error.h"
#include "common/text.h"
#include "measure/run_metrics.h"

namespace racer::sumo {
namespace {

bool parse_double(const std::string& s, double& out) {
  if (s.empty()) return false;
  char* end = nullptr;
  out = std::strtod(s.c_str(), &end);
  return *end == '\0';
}

// Appends `text` (whole lines) with a single write() under an exclusive lock (safe with concurrent
// workers), `header` first if the file is empty, then flushed to disk.
void append_locked(const std::filesystem::path& csv, const std::string& header, std::string text) {
  const int fd = ::open(csv.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) throw InputError(csv.string(), 0, "", std::string("cannot open the results file: ") + std::strerror(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  if (::flock(fd, LOCK_EX) != 0) throw InputError(csv.string(), 0, "", "cannot lock the results file");
  const off_t size = ::lseek(fd, 0, SEEK_END);
  if (size == 0) text = header + text;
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

// Whether a row's scenario and model belong to `config` with this fingerprint (cached per pair).
class FingerprintFilter {
 public:
  explicit FingerprintFilter(const SweepConfig& c) : c_(c) {}
  bool matches(const SweepJob& job, const std::string& fingerprint) {
    const std::string which = job.scenario + ":" + job.model;
    auto it = known_.find(which);
    if (it == known_.end()) {
      const bool known = (job.model == kHumanModel || find_model(c_, job.model)) &&
                         (is_builtin_scenario(job.scenario) || (!c_.sumocfg.empty() && job.scenario == c_.user_scenario_name()));
      it = known_.emplace(which, known ? config_fingerprint(c_, job.scenario, job.model) : "").first;
    }
    return !it->second.empty() && fingerprint == it->second;
  }

 private:
  const SweepConfig& c_;
  std::map<std::string, std::string> known_;
};

// The complete lines of a results file after its header (which must be `header`); a truncated
// last line is left out.
std::vector<std::string> result_lines(const std::filesystem::path& csv, const std::string& header) {
  std::vector<std::string> lines;
  if (!std::filesystem::exists(csv)) return lines;
  const std::string text = read_file(csv);
  std::size_t pos = 0, line_no = 0;
  while (pos < text.size()) {
    const auto nl = text.find('\n', pos);
    if (nl == std::string::npos) break;  // truncated last line: the run that wrote it did not finish
    std::string line = text.substr(pos, nl - pos);
    pos = nl + 1;
    if (++line_no == 1) {
      if (line + "\n" != header) throw InputError(csv.string(), 1, "", "not a racer-sumo sweep results file (or one with other columns)");
      continue;
    }
    lines.push_back(std::move(line));
  }
  return lines;
}

}  // namespace

std::string results_header() {
  std::string h = "config,scenario,model,penetration,seed";
  for (const auto& n : run_metric_names()) h += "," + n;
  return h + "\n";
}

std::string format_row(const std::string& fingerprint, const ResultRow& row) {
  std::string line = fingerprint + "," + row.job.scenario + "," + row.job.model + "," + std::to_string(row.job.penetration) +
                     "," + std::to_string(row.job.seed);
  for (double v : row.values) line += "," + exact_number(v);
  return line + "\n";
}

std::vector<ResultRow> read_results(const std::filesystem::path& csv, const SweepConfig& config) {
  std::vector<ResultRow> rows;
  const std::size_t columns = 5 + run_metric_names().size();
  FingerprintFilter filter(config);
  std::set<std::string> seen;
  for (const auto& line : result_lines(csv, results_header())) {
    const auto f = split(line, ',');
    if (f.size() != columns) continue;
    ResultRow r;
    double v = 0.0;
    bool ok = is_valid_sweep_name(f[2]) && parse_job_number(f[3], r.job.penetration) && parse_job_number(f[4], r.job.seed);
    for (std::size_t i = 5; ok && i < f.size(); ++i) {
      ok = parse_double(f[i], v);
      r.values.push_back(v);
    }
    if (!ok) continue;
    r.job.scenario = f[1];
    r.job.model = f[2];
    if (!filter.matches(r.job, f[0])) continue;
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
  append_locked(csv, results_header(), format_row(fingerprint, row));
}

const std::vector<std::string>& make_metric_names() {
  static const std::vector<std::string> names{"vehicles",          "collisions",       "safety_interventions",
                                              "interventions",     "handovers",        "handover_share",
                                              "own_command_share", "fuel_l_100km",     "co2_g_km",
                                              // Who drove the make's steps (metrics.json fleet[].drivers).
                                              "learned_share",     "own_physics_share", "free_road_share",
                                              "safe_speed_bounded_share", "handed_to_sumo_share"};
  return names;
}

std::string make_results_header() {
  std::string h = "config,scenario,model,penetration,seed,make";
  for (const auto& n : make_metric_names()) h += "," + n;
  return h + "\n";
}

std::vector<MakeRow> make_rows(const SweepJob& job, const nlohmann::json& fleet) {
  std::vector<MakeRow> rows;
  if (!fleet.is_array()) return rows;
  const auto num = [](const nlohmann::json& e, const char* key) {
    return e.contains(key) && e.at(key).is_number() ? e.at(key).get<double>() : std::nan("");
  };
  for (const auto& e : fleet) {
    if (!e.contains("make")) continue;
    const nlohmann::json fuel = e.value("fuel", nlohmann::json::object());
    const nlohmann::json drivers = e.value("drivers", nlohmann::json::object());
    rows.push_back({job, e.at("make").get<std::string>(),
                    {num(e, "departed"), num(e, "collisions"), num(e, "safety_interventions"), num(e, "interventions"),
                     num(e, "handovers"), num(e, "handover_share"), num(e, "own_command_share"), num(fuel, "fuel_l_per_100km"),
                     num(fuel, "co2_g_per_km"), num(drivers, "learned_share"), num(drivers, "own_physics_share"),
                     num(drivers, "free_road_share"), num(drivers, "safe_speed_bounded_share"),
                     num(drivers, "handed_to_sumo_share")}});
  }
  return rows;
}

void append_make_results(const std::filesystem::path& csv, const std::string& fingerprint, const std::vector<MakeRow>& rows) {
  if (rows.empty()) return;
  std::string text;
  for (const auto& r : rows) {
    text += fingerprint + "," + r.job.scenario + "," + r.job.model + "," + std::to_string(r.job.penetration) + "," +
            std::to_string(r.job.seed) + "," + r.make;
    for (double v : r.values) text += "," + exact_number(v);
    text += "\n";
  }
  append_locked(csv, make_results_header(), text);
}

std::vector<MakeRow> read_make_results(const std::filesystem::path& csv, const SweepConfig& config) {
  std::vector<MakeRow> rows;
  const std::size_t columns = 6 + make_metric_names().size();
  FingerprintFilter filter(config);
  std::set<std::string> seen;
  for (const auto& line : result_lines(csv, make_results_header())) {
    const auto f = split(line, ',');
    if (f.size() != columns) continue;
    MakeRow r;
    double v = 0.0;
    bool ok = is_valid_sweep_name(f[2]) && parse_job_number(f[3], r.job.penetration) && parse_job_number(f[4], r.job.seed) && !f[5].empty();
    for (std::size_t i = 6; ok && i < f.size(); ++i) {
      ok = parse_double(f[i], v);  // (strtod reads exact_number's "nan" back as NaN)
      r.values.push_back(v);
    }
    if (!ok) continue;
    r.job.scenario = f[1];
    r.job.model = f[2];
    r.make = f[5];
    if (!filter.matches(r.job, f[0])) continue;
    if (!seen.insert(r.job.key() + ":" + r.make).second) continue;  // a job redone: its first rows count
    rows.push_back(std::move(r));
  }
  return rows;
}

}  // namespace racer::sumo
