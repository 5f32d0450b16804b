#include "study/mixed.h"

#include <cmath>
#include <sstream>

#include "common/atomic_file.h"
#include "common/error.h"

namespace racer::sumo {
namespace {

std::string num(double x) {
  std::ostringstream os;
  os.precision(10);
  os << x;
  return os.str();
}

// splitmix64: tiny, well mixed and fully specified (std::uniform_int_distribution is not).
std::uint64_t next(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

}  // namespace

std::vector<bool> mixed_assignment(std::size_t n, double share, std::uint64_t seed) {
  if (!(share >= 0.0 && share <= 1.0)) throw InputError("the equipped share must be within [0, 1]");
  const auto k = static_cast<std::size_t>(std::llround(share * static_cast<double>(n)));
  std::vector<bool> out(n, false);
  for (std::size_t i = 0; i < k; ++i) out[i] = true;
  std::uint64_t state = seed ^ 0x5241434552ULL;  // "RACER": seed 0 is not the zero state
  for (std::size_t i = n; i > 1; --i) {
    const std::size_t j = static_cast<std::size_t>(next(state) % i);
    const bool tmp = out[i - 1];
    out[i - 1] = out[j];
    out[j] = tmp;
  }
  return out;
}

std::vector<bool> MixedTraffic::assignment(std::size_t n) const {
  return enabled ? mixed_assignment(n, share, seed) : std::vector<bool>(n, true);
}

std::string human_vtype_xml(const VehicleTypeSpec& t, const MixedTraffic& mix) {
  if (!(mix.sigma >= 0.0 && mix.sigma <= 1.0)) throw InputError("the human drivers' sigma must be within [0, 1]");
  return "  <vType id=\"human\" length=\"" + num(t.length_m) + "\" minGap=\"" + num(t.min_gap_m) + "\" accel=\"" +
         num(t.accel) + "\" decel=\"" + num(t.decel) + "\" emergencyDecel=\"" + num(t.emergency_decel) +
         "\" maxSpeed=\"" + num(t.max_speed) + "\" sigma=\"" + num(mix.sigma) + "\" speedFactor=\"1\" carFollowModel=\"" +
         mix.human_model + "\"/>\n";
}

namespace {

// Inserts the human vType right after the <routes> line.
void insert_human_type(std::string& text, const Scenario& sc, const VehicleTypeSpec& base, const MixedTraffic& mix) {
  const auto at = text.find("<routes>\n");
  if (at == std::string::npos) throw InputError(sc.route_file.string(), 0, "", "no <routes> element to add the human vType to");
  text.insert(at + 9, human_vtype_xml(base, mix));
}

}  // namespace

void apply_mixed_vehicles(const Scenario& sc, const VehicleTypeSpec& base, const MixedTraffic& mix,
                          const std::vector<std::string>& ids, const std::vector<bool>& equipped) {
  if (!mix.enabled) return;
  std::string text = read_file(sc.route_file);
  insert_human_type(text, sc, base, mix);
  for (std::size_t i = 0; i < ids.size(); ++i) {
    if (i < equipped.size() && equipped[i]) continue;
    const std::string from = "<vehicle id=\"" + ids[i] + "\" type=\"" + base.id + "\"";
    const auto at = text.find(from);
    if (at == std::string::npos) throw InputError(sc.route_file.string(), 0, ids[i], "vehicle not found in the route file");
    text.replace(at, from.size(), "<vehicle id=\"" + ids[i] + "\" type=\"human\"");
  }
  write_file_atomically(sc.route_file, text, Overwrite::kYes);
}

std::vector<bool> apply_mixed_flow(const Scenario& sc, const VehicleTypeSpec& base, const MixedTraffic& mix,
                                   const BottleneckSpec& spec) {
  if (!mix.enabled) return {};
  std::string text = read_file(sc.route_file);
  const auto b = text.find("  <flow ");
  const auto e = b == std::string::npos ? b : text.find("/>\n", b);
  if (e == std::string::npos) throw InputError(sc.route_file.string(), 0, "flow", "no <flow> element to replace");
  const double period = 3600.0 / spec.vehicles_per_hour;
  std::size_t count = 0;
  while (static_cast<double>(count) * period < spec.duration_s) ++count;
  const std::vector<bool> equipped = mix.assignment(count);
  std::string vehicles;
  for (std::size_t n = 0; n < count; ++n) {
    vehicles += "  <vehicle id=\"flow." + std::to_string(n) + "\" type=\"" + (equipped[n] ? base.id : "human") +
                "\" route=\"r\" depart=\"" + num(static_cast<double>(n) * period) + "\" departSpeed=\"" +
                num(spec.depart_speed) + "\" departPos=\"base\"/>\n";
  }
  text.replace(b, e + 3 - b, vehicles);
  insert_human_type(text, sc, base, mix);
  write_file_atomically(sc.route_file, text, Overwrite::kYes);
  return equipped;
}

std::size_t flow_index(const std::string& id) {
  if (id.rfind("flow.", 0) != 0 || id.size() == 5) return std::string::npos;
  std::size_t i = 0;
  for (std::size_t k = 5; k < id.size(); ++k) {
    if (id[k] < '0' || id[k] > '9') return std::string::npos;
    i = i * 10 + static_cast<std::size_t>(id[k] - '0');
  }
  return i;
}

}  // namespace racer::sumo
