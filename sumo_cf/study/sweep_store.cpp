#include "study/sweep_store.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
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
    bool ok = is_valid_sweep_name(f[2]) && parse_job_number(f[3], r.job.penetration) && parse_job_number(f[4], r.job.seed);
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

}  // namespace racer::sumo
