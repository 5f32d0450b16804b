#pragma once
// Mixed traffic for the penetration studies: which vehicles are "equipped" (driven by the model,
// or, without a model, by the scenario's own vType, e.g. SUMO's ACC as a reference) and which are
// human drivers of a second vType with random imperfection (sigma > 0). The seed fixes the order,
// so a run is reproducible while the equipped vehicles sit at random places in the stream.
#include <cstdint>
#include <string>
#include <vector>

#include "sim/scenario.h"

namespace racer::sumo {

struct MixedTraffic {
  bool enabled = false;           // off: every vehicle is equipped (the single-model studies)
  double share = 1.0;             // fraction of vehicles equipped
  std::uint64_t seed = 0;         // places them (see mixed_assignment)
  std::string human_model = "Krauss";  // SUMO carFollowModel of the humans ("Krauss", "IDM", ...)
  double sigma = 0.5;             // driver imperfection of the humans (Krauss dawdling / IDM noise)
  // Per vehicle (ring/platoon: index order; bottleneck: insertion order): every one when disabled.
  std::vector<bool> assignment(std::size_t n) const;
};

// Exactly round(share * n) equipped vehicles at positions drawn from `seed` (Fisher-Yates on our
// own generator, so the order is the same with every standard library).
std::vector<bool> mixed_assignment(std::size_t n, double share, std::uint64_t seed);

// For vehicles that appear one by one (a user's flows): a number in [0, 1) fixed by the vehicle id
// and the seed alone. A vehicle is equipped at share P when its draw is below P, so the draws do not
// depend on departure order, a vehicle equipped at 20 % is also equipped at 40 % (the penetration
// levels of a sweep are nested), and every model of a sweep gets the same equipped vehicles.
double penetration_draw(const std::string& vehicle_id, std::uint64_t seed);

// Which make (penetration target) an equipped vehicle becomes, in a fleet of several: index i with
// probability weights[i] / sum, from a second number fixed by the vehicle id and the seed, drawn
// with another salt than penetration_draw's so the two are independent. It depends on neither the
// share nor departure order: a vehicle keeps its make at every penetration level of a sweep (the
// equipped at 20 % are among those at 40 %, each as the same car). A weight of 0 is never drawn.
// Throws InputError as check_make_weights.
std::size_t make_draw(const std::string& vehicle_id, std::uint64_t seed, const std::vector<double>& weights);

// Throws InputError for a negative or non-finite weight, or none > 0; returns their sum.
double check_make_weights(const std::vector<double>& weights);

// The human vType: `base` with another id ("human"), car-following model and sigma.
VehicleTypeSpec human_vtype(const VehicleTypeSpec& base, const MixedTraffic& mix);

// Rewrites a scenario's route file (as sim/scenario.cpp writes it) so that the vehicles not
// equipped use the human vType. Throws InputError if a vehicle is not found in the file.
void apply_mixed_vehicles(const Scenario& sc, const VehicleTypeSpec& base, const MixedTraffic& mix,
                          const std::vector<std::string>& ids, const std::vector<bool>& equipped);

// The bottleneck's <flow> becomes the same departures as explicit vehicles "flow.<i>" (every
// 3600 / demand s from 0 until `duration_s`, as SUMO spaces a vehsPerHour flow), each typed by the
// assignment. Returns the assignment (one entry per vehicle in the file).
std::vector<bool> apply_mixed_flow(const Scenario& sc, const VehicleTypeSpec& base, const MixedTraffic& mix,
                             const BottleneckSpec& spec);

// The insertion index of a bottleneck vehicle "flow.<i>" (npos for anything else).
std::size_t flow_index(const std::string& id);

}  // namespace racer::sumo
