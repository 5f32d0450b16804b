#include "study/mixed.h"

#include <cmath>

#include "common/error.h"
#include "common/text.h"
#include "sim/xml.h"

namespace racer::sumo {
namespace {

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

namespace {

// A number in [0, 1) from the id's hash mixed with the seed and a salt: one salt per use, so the
// numbers of two uses for the same vehicle are unrelated.
double id_draw(const std::string& vehicle_id, std::uint64_t seed, std::uint64_t salt) {
  const std::uint64_t h = fnv1a(vehicle_id);
  std::uint64_t state = h ^ (seed * 0x9E3779B97F4A7C15ULL) ^ salt;
  return static_cast<double>(next(state) >> 11) * 0x1.0p-53;
}

}  // namespace

double penetration_draw(const std::string& vehicle_id, std::uint64_t seed) {
  return id_draw(vehicle_id, seed, 0x5241434552ULL);  // "RACER" (the salt every earlier run used)
}

double check_make_weights(const std::vector<double>& weights) {
  double total = 0.0;
  for (const double w : weights) {
    if (!(w >= 0.0) || !std::isfinite(w)) throw InputError("a make's weight must be a finite number >= 0");
    total += w;
  }
  if (!(total > 0.0) || !std::isfinite(total)) throw InputError("the makes' weights must not all be 0 (and their sum must be finite)");
  return total;
}

std::size_t make_draw(const std::string& vehicle_id, std::uint64_t seed, const std::vector<double>& weights) {
  const double total = check_make_weights(weights);
  // "MAKERACE": a salt of its own, so the make is independent of the penetration draw.
  const double x = id_draw(vehicle_id, seed, 0x4D414B4552414345ULL) * total;
  double cum = 0.0;
  std::size_t last = 0;
  for (std::size_t i = 0; i < weights.size(); ++i) {
    if (weights[i] <= 0.0) continue;  // (a zero weight spans no interval: never drawn)
    cum += weights[i];
    last = i;
    if (x < cum) return i;
  }
  return last;  // x rounded up to the total: the last make with a weight
}

std::vector<bool> MixedTraffic::assignment(std::size_t n) const {
  return enabled ? mixed_assignment(n, share, seed) : std::vector<bool>(n, true);
}

VehicleTypeSpec human_vtype(const VehicleTypeSpec& base, const MixedTraffic& mix) {
  if (!(mix.sigma >= 0.0 && mix.sigma <= 1.0)) throw InputError("the human drivers' sigma must be within [0, 1]");
  VehicleTypeSpec h = base;
  h.id = "human";
  h.car_follow_model = mix.human_model;
  h.sigma = mix.sigma;
  h.speed_dev = -1.0;  // humans keep SUMO's speed spread
  return h;
}

namespace {

// The route file as sim/scenario.cpp wrote it, with the human vType inserted first (SUMO reads a
// vType before the vehicles that use it).
pugi::xml_node load_routes_with_human_type(pugi::xml_document& doc, const Scenario& sc, const VehicleTypeSpec& base,
                                           const MixedTraffic& mix) {
  load_xml(doc, sc.route_file, "the scenario's route file");
  auto routes = doc.child("routes");
  if (!routes) throw InputError(sc.route_file.string(), 0, "", "no <routes> element to add the human vType to");
  pugi::xml_document tmp;
  append_vtype(tmp.append_child("routes"), human_vtype(base, mix));
  routes.prepend_copy(tmp.child("routes").child("vType"));
  return routes;
}

}  // namespace

void apply_mixed_vehicles(const Scenario& sc, const VehicleTypeSpec& base, const MixedTraffic& mix,
                          const std::vector<std::string>& ids, const std::vector<bool>& equipped) {
  if (!mix.enabled) return;
  pugi::xml_document doc;
  auto routes = load_routes_with_human_type(doc, sc, base, mix);
  for (std::size_t i = 0; i < ids.size(); ++i) {
    if (i < equipped.size() && equipped[i]) continue;
    auto v = routes.find_child_by_attribute("vehicle", "id", ids[i].c_str());
    if (!v || std::string(v.attribute("type").as_string()) != base.id) {
      throw InputError(sc.route_file.string(), 0, ids[i], "vehicle of type '" + base.id + "' not found in the route file");
    }
    set_attr(v, "type", "human");
  }
  save_xml(doc, sc.route_file);
}

std::vector<bool> apply_mixed_flow(const Scenario& sc, const VehicleTypeSpec& base, const MixedTraffic& mix,
                                   const BottleneckSpec& spec) {
  if (!mix.enabled) return {};
  pugi::xml_document doc;
  auto routes = load_routes_with_human_type(doc, sc, base, mix);
  auto flow = routes.child("flow");
  if (!flow) throw InputError(sc.route_file.string(), 0, "flow", "no <flow> element to replace");
  const double period = 3600.0 / spec.vehicles_per_hour;
  std::size_t count = 0;
  while (static_cast<double>(count) * period < spec.duration_s) ++count;
  const std::vector<bool> equipped = mix.assignment(count);
  for (std::size_t n = 0; n < count; ++n) {
    auto v = routes.insert_child_before("vehicle", flow);
    set_attr(v, "id", "flow." + std::to_string(n));
    set_attr(v, "type", equipped[n] ? base.id : std::string("human"));
    set_attr(v, "route", "r");
    set_attr(v, "depart", static_cast<double>(n) * period);
    set_attr(v, "departSpeed", spec.depart_speed);
    set_attr(v, "departPos", "base");
  }
  routes.remove_child(flow);
  save_xml(doc, sc.route_file);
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
