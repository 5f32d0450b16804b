// The trajectory readers: header -> column layout -> validated values -> Platoon / Trajectory.
// Validation happens while reading so that the first problem is reported with the line a user can
// open; nothing downstream has to re-check the data.
#include "data/readers.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <string_view>
#include <vector>

#include "common/atomic_file.h"
#include "common/error.h"
#include "data/csv_table.h"

namespace racer {
namespace {

// OpenACC files carry key,value metadata lines (Date, Vehicle_order, Number_of_vehicles, ACC,
// Distance_setting, ...) before their header; the header is found as the first row with a time
// column among this many rows.
constexpr std::size_t kMaxPreambleRows = 64;
// Two time steps are needed to check that the grid is uniform.
constexpr std::size_t kMinDataRows = 3;
// |time| beyond about 30 years of seconds is a corrupt value (e.g. 1e300), not a clock.
constexpr double kMaxAbsTime = 1e9;

constexpr const char* kPairHeader = "time_s,lead_speed_mps,follower_speed_mps,spacing_m";
constexpr const char* kPlatoonHeader = "time_s,v0_mps,v1_mps,v2_mps,gap01_m,gap12_m";

enum class Role { kTime, kSpeed, kGap };

struct Column {
  std::string name;
  std::size_t index = 0;  // in the header row
  Role role = Role::kTime;
  std::size_t vehicle = 0;  // speed: vehicle (0 = first read); gap: link from that vehicle
};

struct Header {
  std::size_t row = 0;  // table row of the header
  CsvFormat format = CsvFormat::kPair;
  // name -> the header positions where it occurs (more than one = duplicate)
  std::vector<std::pair<std::string_view, std::vector<std::size_t>>> names;

  std::optional<std::size_t> find(std::string_view name) const {
    for (const auto& [n, positions] : names) {
      if (n == name) return positions.front();
    }
    return std::nullopt;
  }
  const std::vector<std::size_t>* positions(std::string_view name) const {
    for (const auto& [n, pos] : names) {
      if (n == name) return &pos;
    }
    return nullptr;
  }
};

std::string excerpt(const CsvTable& table, std::size_t row) {
  std::string out;
  for (std::size_t c = 0; c < table.width(row); ++c) {
    if (c) out += ',';
    out += table.field(row, c);
    if (out.size() > 60) {
      out.resize(60);
      out += "...";
      break;
    }
  }
  return out;
}

std::string fmt(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", x);
  return buf;
}

Header find_header(const CsvTable& table) {
  if (table.rows() == 0) {
    throw InputError(table.name(), 1, "",
                     std::string("empty file: expected a header line such as '") + kPairHeader + "'");
  }
  Header h;
  bool found = false;
  for (std::size_t r = 0; r < std::min(table.rows(), kMaxPreambleRows) && !found; ++r) {
    for (std::size_t c = 0; c < table.width(r); ++c) {
      const std::string_view f = table.field(r, c);
      if (f == "time_s" || f == "Time") {
        h.row = r;
        found = true;
        break;
      }
    }
  }
  if (!found) {
    throw InputError(table.name(), table.line(0), "time_s",
                     std::string("no header with a time column: expected '") + kPairHeader + "', '" +
                         kPlatoonHeader + "' or an OpenACC header 'Time,Speed1,...,IVS1,...'; line " +
                         std::to_string(table.line(0)) + " reads '" + excerpt(table, 0) + "'");
  }
  for (std::size_t c = 0; c < table.width(h.row); ++c) {
    const std::string_view f = table.field(h.row, c);
    if (f.empty()) continue;  // a trailing comma; unnamed columns are ignored
    auto it = std::find_if(h.names.begin(), h.names.end(), [&](const auto& p) { return p.first == f; });
    if (it == h.names.end()) {
      h.names.push_back({f, {c}});
    } else {
      it->second.push_back(c);
    }
  }
  if (h.find("time_s")) {
    const bool platoon = h.find("v0_mps") || h.find("v1_mps") || h.find("v2_mps") || h.find("gap01_m") ||
                         h.find("gap12_m");
    h.format = (platoon && !h.find("lead_speed_mps")) ? CsvFormat::kPlatoon3 : CsvFormat::kPair;
  } else {
    h.format = CsvFormat::kOpenAcc;
  }
  // Only OpenACC files have a preamble; anything else before a pair/platoon3 header is a damaged
  // or concatenated file.
  if (h.row > 0 && h.format != CsvFormat::kOpenAcc) {
    throw InputError(table.name(), table.line(0), "",
                     "unexpected line before the header (line " + std::to_string(table.line(h.row)) +
                         "): '" + excerpt(table, 0) + "'");
  }
  return h;
}

// The required column `name` of the header, or an InputError naming it.
Column require(const CsvTable& table, const Header& h, const std::string& name, Role role, std::size_t vehicle,
               const std::string& what) {
  const auto* pos = h.positions(name);
  const std::size_t line = table.line(h.row);
  if (pos == nullptr) {
    throw InputError(table.name(), line, name,
                     "missing required column '" + name + "' (" + what + ") in the " + to_string(h.format) +
                         " header");
  }
  if (pos->size() > 1) {
    throw InputError(table.name(), line, name,
                     "duplicate column '" + name + "' (columns " + std::to_string((*pos)[0] + 1) + " and " +
                         std::to_string((*pos)[1] + 1) + "): which one holds the data is ambiguous");
  }
  return Column{name, pos->front(), role, vehicle};
}

// The columns to read: time, the speeds of vehicles first..last and the gaps between them.
// `link` < 0 means the whole platoon the file holds.
std::vector<Column> layout(const CsvTable& table, const Header& h, int link) {
  const std::size_t line = table.line(h.row);
  std::vector<std::string> speeds;
  std::vector<std::string> gaps;
  std::string time_name = "time_s";
  switch (h.format) {
    case CsvFormat::kPair:
      speeds = {"lead_speed_mps", "follower_speed_mps"};
      gaps = {"spacing_m"};
      break;
    case CsvFormat::kPlatoon3:
      speeds = {"v0_mps", "v1_mps", "v2_mps"};
      gaps = {"gap01_m", "gap12_m"};
      break;
    case CsvFormat::kOpenAcc: {
      time_name = "Time";
      // The platoon is the chain from vehicle 1 for which SpeedK+1 and IVSK exist; raw files can
      // lack the columns of a car that had no data in a run.
      std::size_t n = 1;
      while (h.find("Speed" + std::to_string(n + 1)) && h.find("IVS" + std::to_string(n))) ++n;
      // A chain of the leader alone is no car-following data (a Platoon has >= 1 follower): asking
      // for its first follower names the column that is missing.
      if (n < 2) n = 2;
      // A link past that chain still names its columns, so the error can say which one is missing.
      if (link >= 0 && static_cast<std::size_t>(link) + 1 >= n) {
        if (link >= 1000) {
          throw InputError(table.name(), line, "", "link " + std::to_string(link) + " does not exist");
        }
        n = static_cast<std::size_t>(link) + 2;
      }
      for (std::size_t k = 1; k <= n; ++k) speeds.push_back("Speed" + std::to_string(k));
      for (std::size_t k = 1; k < n; ++k) gaps.push_back("IVS" + std::to_string(k));
      break;
    }
  }
  std::size_t first = 0;
  std::size_t last = speeds.size() - 1;
  if (link >= 0) {
    if (static_cast<std::size_t>(link) >= gaps.size()) {
      throw InputError(table.name(), line, "",
                       "link " + std::to_string(link) + " does not exist: a " + to_string(h.format) +
                           " file has " + std::to_string(gaps.size()) + " link(s), numbered from 0");
    }
    first = static_cast<std::size_t>(link);
    last = first + 1;
  }
  std::vector<Column> cols;
  cols.push_back(require(table, h, time_name, Role::kTime, 0, "time, s"));
  // Speeds before gaps: a missing vehicle is the more telling message than its missing gap.
  for (std::size_t k = first; k <= last; ++k) {
    const std::string what = k == 0 ? "leader speed, m/s" : "speed of vehicle " + std::to_string(k) + ", m/s";
    cols.push_back(require(table, h, speeds[k], Role::kSpeed, k - first, what));
  }
  for (std::size_t k = first; k < last; ++k) {
    cols.push_back(require(table, h, gaps[k], Role::kGap, k - first, "spacing to the next vehicle, m"));
  }
  return cols;
}

struct KinematicSums {
  double as_given = 0.0;
  double swapped = 0.0;
  std::size_t windows = 0;
};

KinematicCheck kinematics(const std::vector<double>& t, const std::vector<double>& vl, const std::vector<double>& v,
                          const std::vector<double>& s) {
  KinematicCheck out;
  const std::size_t n = t.size();
  if (n < 2) return out;
  const double dt = (t.back() - t.front()) / static_cast<double>(n - 1);
  // About 1 s windows: long enough that spacing noise (differenced) does not swamp the relative
  // speed, short enough that speed biases do not accumulate. 1 Hz data gets one-step windows.
  const std::size_t w = std::max<std::size_t>(1, static_cast<std::size_t>(std::lround(1.0 / dt)));
  if (n <= w) return out;
  // cum[k] = integral of (vl - v) from t[0] to t[k] (trapezoids)
  std::vector<double> cum(n, 0.0);
  for (std::size_t k = 1; k < n; ++k) {
    cum[k] = cum[k - 1] + 0.5 * ((vl[k] - v[k]) + (vl[k - 1] - v[k - 1])) * (t[k] - t[k - 1]);
  }
  double sum_given = 0.0;
  double sum_swapped = 0.0;
  for (std::size_t k = 0; k + w < n; ++k) {
    const double span = t[k + w] - t[k];
    const double ds = s[k + w] - s[k];
    const double r = cum[k + w] - cum[k];
    const double e_given = (ds - r) / span;
    const double e_swapped = (ds + r) / span;
    sum_given += e_given * e_given;
    sum_swapped += e_swapped * e_swapped;
  }
  out.windows = n - w;
  out.rms_as_given = std::sqrt(sum_given / static_cast<double>(out.windows));
  out.rms_swapped = std::sqrt(sum_swapped / static_cast<double>(out.windows));
  if (out.rms_as_given > 0.0) {
    out.ratio = out.rms_swapped / out.rms_as_given;
  } else {
    out.ratio = out.rms_swapped > 0.0 ? std::numeric_limits<double>::infinity() : 1.0;
  }
  return out;
}

[[noreturn]] void bad_number(const CsvTable& table, std::size_t row, const Column& col, std::string_view text,
                             NumberStatus status) {
  std::string why;
  switch (status) {
    case NumberStatus::kEmpty:
      why = text.empty() ? "empty value (a number is required)"
                         : "missing value '" + std::string(text) + "' (a number is required)";
      break;
    case NumberStatus::kNotFinite:
      why = "'" + std::string(text) + "' is not a finite number (NaN and inf are not allowed)";
      break;
    case NumberStatus::kOutOfRange:
      why = "'" + std::string(text) + "' is out of the range of a double";
      break;
    default:
      why = "'" + std::string(text) + "' is not a number";
      break;
  }
  throw InputError(table.name(), table.line(row), col.name, why);
}

Platoon parse(const std::string& text, const std::string& name, const ReadOptions& options, int link) {
  const CsvTable table(text, name);
  const Header h = find_header(table);
  const std::vector<Column> cols = [&] {
    auto c = layout(table, h, link);
    // Checked in the file's column order, so the first bad field of a line is the one reported.
    std::sort(c.begin(), c.end(), [](const Column& a, const Column& b) { return a.index < b.index; });
    return c;
  }();
  std::size_t vehicles = 0;
  for (const Column& c : cols) {
    if (c.role == Role::kSpeed) ++vehicles;
  }

  Platoon p;
  p.source = name;
  p.speed.assign(vehicles, {});
  p.gap.assign(vehicles - 1, {});
  const std::size_t expect_rows = table.rows() - h.row - 1;
  p.t.reserve(expect_rows);
  for (auto& x : p.speed) x.reserve(expect_rows);
  for (auto& x : p.gap) x.reserve(expect_rows);

  const std::size_t header_width = table.width(h.row);
  const std::size_t header_line = table.line(h.row);
  const Column* time_col = nullptr;
  for (const Column& c : cols) {
    if (c.role == Role::kTime) time_col = &c;
  }
  double nominal = 0.0;
  std::size_t prev_line = 0;

  for (std::size_t row = h.row + 1; row < table.rows(); ++row) {
    const std::size_t line = table.line(row);
    const std::size_t width = table.width(row);
    if (width != header_width) {
      const bool last = row + 1 == table.rows();
      const std::string field = width < header_width ? std::string(table.field(h.row, width)) : std::string();
      throw InputError(name, line, field,
                       "wrong number of fields: " + std::to_string(width) + " where the header (line " +
                           std::to_string(header_line) + ") has " + std::to_string(header_width) +
                           (last && width < header_width ? " (truncated last line?)" : ""));
    }
    double t_now = 0.0;
    for (const Column& c : cols) {
      const std::string_view f = table.field(row, c.index);
      double x = 0.0;
      const NumberStatus st = parse_number(f, x);
      if (st != NumberStatus::kOk) bad_number(table, row, c, f, st);
      switch (c.role) {
        case Role::kTime:
          if (std::abs(x) > kMaxAbsTime) {
            throw InputError(name, line, c.name, "implausible time " + fmt(x) + " s");
          }
          t_now = x;
          break;
        case Role::kSpeed:
          if (x > options.max_speed_mps) {
            throw InputError(name, line, c.name,
                             "implausible speed " + fmt(x) + " m/s (above the maximum " +
                                 fmt(options.max_speed_mps) + " m/s; are the units km/h?)");
          }
          if (x < 0.0) {
            // GNSS Doppler speeds of a stopped car scatter slightly below zero; that is noise, not
            // reversing, and is clipped. A larger negative value is a sign or sensor error.
            if (x < -options.standstill_noise_mps) {
              throw InputError(name, line, c.name,
                               "negative speed " + fmt(x) + " m/s (only standstill noise down to -" +
                                   fmt(options.standstill_noise_mps) + " m/s is accepted, and clipped to 0)");
            }
            x = 0.0;
          }
          p.speed[c.vehicle].push_back(x);
          break;
        case Role::kGap:
          if (x <= options.min_spacing_m) {
            throw InputError(name, line, c.name,
                             "implausible spacing " + fmt(x) + " m (must be above " + fmt(options.min_spacing_m) +
                                 " m: the vehicles would overlap)");
          }
          if (x > options.max_spacing_m) {
            throw InputError(name, line, c.name,
                             "implausible spacing " + fmt(x) + " m (above the maximum " +
                                 fmt(options.max_spacing_m) + " m: not car-following)");
          }
          p.gap[c.vehicle].push_back(x);
          break;
      }
    }
    if (!p.t.empty()) {
      const double prev = p.t.back();
      const double step = t_now - prev;
      if (step == 0.0) {
        throw InputError(name, line, time_col->name,
                         "duplicate time " + fmt(t_now) + " s (same as line " + std::to_string(prev_line) + ")");
      }
      if (step < 0.0) {
        throw InputError(name, line, time_col->name,
                         "time goes backwards: " + fmt(t_now) + " s after " + fmt(prev) + " s (line " +
                             std::to_string(prev_line) + "); rows must be in time order");
      }
      if (p.t.size() == 1) {
        nominal = step;
      } else if (std::abs(step - nominal) > options.dt_tolerance_s) {
        throw InputError(name, line, time_col->name,
                         "irregular time step " + fmt(step) + " s (from " + fmt(prev) + " s on line " +
                             std::to_string(prev_line) + "); the first step is " + fmt(nominal) +
                             " s and steps may differ by at most " + fmt(options.dt_tolerance_s) +
                             " s: resample the data to a uniform grid or split it at the gap");
      }
    }
    p.t.push_back(t_now);
    prev_line = line;
  }
  if (p.t.size() < kMinDataRows) {
    throw InputError(name, header_line, "",
                     p.t.empty() ? "no data rows after the header (at least " + std::to_string(kMinDataRows) +
                                       " are needed)"
                                 : "only " + std::to_string(p.t.size()) + " data row(s) after the header (at least " +
                                       std::to_string(kMinDataRows) + " are needed)");
  }
  p.dt = (p.t.back() - p.t.front()) / static_cast<double>(p.t.size() - 1);

  if (options.check_kinematics) {
    for (std::size_t i = 0; i + 1 < vehicles; ++i) {
      const KinematicCheck k = kinematics(p.t, p.speed[i], p.speed[i + 1], p.gap[i]);
      if (k.looks_swapped()) {
        std::string lead;
        std::string follower;
        std::string gap;
        for (const Column& c : cols) {
          if (c.role == Role::kSpeed && c.vehicle == i) lead = c.name;
          if (c.role == Role::kSpeed && c.vehicle == i + 1) follower = c.name;
          if (c.role == Role::kGap && c.vehicle == i) gap = c.name;
        }
        throw InputError(name, header_line, lead,
                         "the lead and follower speed columns look swapped: '" + lead + "' and '" + follower +
                             "'. The changes of '" + gap + "' follow (follower - lead) with an RMS misfit of " +
                             fmt(k.rms_swapped) + " m/s but (lead - follower) with " + fmt(k.rms_as_given) +
                             " m/s. Swap the two columns (or, if the data is right, turn the kinematic check off)");
      }
    }
  }
  return p;
}

}  // namespace

bool KinematicCheck::looks_swapped() const { return windows > 0 && ratio < kSwappedRatio; }

KinematicCheck check_kinematics(const Trajectory& trajectory) {
  return kinematics(trajectory.t, trajectory.vl, trajectory.v, trajectory.s);
}

std::string to_string(CsvFormat format) {
  switch (format) {
    case CsvFormat::kPair:
      return "pair";
    case CsvFormat::kPlatoon3:
      return "platoon3";
    case CsvFormat::kOpenAcc:
      return "openacc";
  }
  return "unknown";
}

CsvFormat detect_format(const std::filesystem::path& path) {
  const std::string text = read_file(path);
  const CsvTable table(text, path.string());
  return find_header(table).format;
}

Platoon parse_platoon_text(const std::string& text, const std::string& name, const ReadOptions& options) {
  return parse(text, name, options, -1);
}

Trajectory parse_trajectory_text(const std::string& text, const std::string& name, const ReadOptions& options,
                                 int link) {
  if (link < 0) throw InputError(name, 0, "", "link " + std::to_string(link) + " does not exist: links count from 0");
  return parse(text, name, options, link).pair(0);
}

Trajectory read_trajectory(const std::filesystem::path& path, const ReadOptions& options, int link) {
  return parse_trajectory_text(read_file(path), path.string(), options, link);
}

Platoon read_platoon(const std::filesystem::path& path, const ReadOptions& options) {
  return parse_platoon_text(read_file(path), path.string(), options);
}

}  // namespace racer
