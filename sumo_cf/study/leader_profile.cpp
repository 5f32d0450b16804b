#include "study/leader_profile.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>

#include "common/error.h"
#include "data/dataset.h"
#include "data/readers.h"

namespace racer::sumo {

Disturbance parse_disturbance(const std::string& name) {
  if (name == "sinusoid") return Disturbance::kSinusoid;
  if (name == "step") return Disturbance::kStep;
  if (name == "dip") return Disturbance::kDip;
  throw InputError("unknown leader disturbance '" + name + "' (use sinusoid, step or dip)");
}

std::string to_string(Disturbance d) {
  switch (d) {
    case Disturbance::kSinusoid: return "sinusoid";
    case Disturbance::kStep: return "step";
    case Disturbance::kDip: return "dip";
  }
  return "?";
}

LeaderProfile builtin_profile(const DisturbanceSpec& spec, double dt) {
  if (!(spec.duration_s > 0.0 && dt > 0.0)) throw InputError("the leader profile needs a duration > 0 s");
  if (!(spec.base_speed > 0.0) || !(spec.amplitude >= 0.0) || spec.amplitude > spec.base_speed) {
    throw InputError("the disturbance needs base speed > 0 and 0 <= amplitude <= base speed (the leader never reverses)");
  }
  if (!(spec.period_s > 0.0 && spec.rate > 0.0 && spec.hold_s >= 0.0 && spec.start_s >= 0.0)) {
    throw InputError("the disturbance needs period > 0, rate > 0, hold >= 0 and start >= 0");
  }
  LeaderProfile p;
  std::ostringstream src;
  src << "builtin:" << to_string(spec.kind) << "(base=" << spec.base_speed << ",amplitude=" << spec.amplitude;
  if (spec.kind == Disturbance::kSinusoid) src << ",period=" << spec.period_s;
  if (spec.kind == Disturbance::kDip) src << ",rate=" << spec.rate << ",hold=" << spec.hold_s;
  src << ",start=" << spec.start_s << ")";
  p.source = src.str();
  p.dt = dt;
  const auto n = static_cast<std::size_t>(std::llround(spec.duration_s / dt)) + 1;
  p.speed.resize(n);
  const double ramp = spec.amplitude / spec.rate;
  for (std::size_t k = 0; k < n; ++k) {
    const double t = static_cast<double>(k) * dt - spec.start_s;
    double v = spec.base_speed;
    if (t > 0.0) {
      switch (spec.kind) {
        case Disturbance::kSinusoid: v -= spec.amplitude * std::sin(2.0 * std::numbers::pi * t / spec.period_s); break;
        case Disturbance::kStep: v -= spec.amplitude; break;
        case Disturbance::kDip:
          if (t < ramp) v -= spec.rate * t;
          else if (t < ramp + spec.hold_s) v -= spec.amplitude;
          else v -= std::max(0.0, spec.amplitude - spec.rate * (t - ramp - spec.hold_s));
          break;
      }
    }
    p.speed[k] = std::max(0.0, v);
  }
  return p;
}

namespace {

void check_step(const Platoon& platoon, const std::string& where, double dt) {
  if (std::abs(platoon.dt - dt) > 1e-6) {
    std::ostringstream msg;
    msg << "the file's time step is " << platoon.dt << " s but the simulation step is " << dt
        << " s; resample the file or pass --step-length " << platoon.dt;
    throw InputError(where, 0, "time", msg.str());
  }
}

LeaderProfile from_platoon(Platoon platoon, std::size_t test_from, double dt) {
  LeaderProfile p;
  p.source = platoon.source;
  p.dt = dt;
  p.speed = platoon.speed.at(0);
  p.test_from = test_from;
  p.reference = std::move(platoon);
  return p;
}

}  // namespace

LeaderProfile profile_from_file(const std::filesystem::path& path, double dt) {
  Platoon platoon = read_platoon(path);
  check_step(platoon, path.string(), dt);
  const std::size_t test_from = chronological_split(platoon.size()).val_end;
  platoon.source = path.string();
  return from_platoon(std::move(platoon), test_from, dt);
}

LeaderProfile profile_from_files(const std::vector<std::filesystem::path>& paths, double dt) {
  if (paths.size() == 1) return profile_from_file(paths.front(), dt);
  PlatoonChain chain = read_platoon_chain(paths);
  check_step(chain.platoon, paths.front().string(), dt);
  // The first chain row inside every file's own test split.
  std::size_t test_from = 0;
  for (std::size_t i = 0; i < paths.size(); ++i) {
    const std::size_t val_end = chronological_split(chain.file_rows[i]).val_end;
    if (val_end > chain.first_row[i]) test_from = std::max(test_from, val_end - chain.first_row[i]);
  }
  return from_platoon(std::move(chain.platoon), test_from, dt);
}

LeaderProfile slice_profile(const LeaderProfile& profile, std::size_t from) {
  if (from + 2 > profile.speed.size()) {
    throw InputError(profile.source, 0, "", "fewer than 2 rows of the leader profile remain from row " + std::to_string(from));
  }
  LeaderProfile p = profile;
  const auto cut = [from](std::vector<double>& x) { x.erase(x.begin(), x.begin() + static_cast<std::ptrdiff_t>(from)); };
  cut(p.speed);
  p.test_from = profile.test_from > from ? profile.test_from - from : 0;
  if (p.reference) {
    Platoon& r = *p.reference;
    cut(r.t);
    for (double& t : r.t) t -= profile.dt * static_cast<double>(from);
    for (auto& v : r.speed) cut(v);
    for (auto& g : r.gap) cut(g);
  }
  return p;
}

}  // namespace racer::sumo
