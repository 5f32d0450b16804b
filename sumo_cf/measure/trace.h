#pragma once
// Per-vehicle time series recorded during a study, and their CSV form (long format: one row per
// vehicle per step), which scripts/plot_platoon.py reads.
#include <functional>
#include <string>
#include <vector>

namespace racer::sumo {

struct VehicleTrace {
  std::string id;
  std::string role;          // "leader" | "controlled" | "sumo" | "equipped" | "human"
  std::vector<double> t;     // s
  std::vector<double> x;     // m along the route from the road start (grows past the ring length)
  std::vector<double> v;     // m/s
  std::vector<double> a;     // m/s^2, (v[k] - v[k-1]) / dt; NaN at the first row
  std::vector<double> s;     // m, bumper-to-bumper gap to the leader; NaN with no leader in sight
  std::vector<double> vl;    // m/s, the leader's speed; NaN with none
  std::vector<int> mode;     // 0 scripted, 1 controlled, 2 released to SUMO, 3 SUMO's own vehicle,
                             // 4 handed over to SUMO outside the model's envelope (--safety sumo)
  void push(double ti, double xi, double vi, double dt, double si, double vli, int m);
};

// id -> role of the traced vehicles ("" for any other), e.g. for the fuel numbers by role.
std::function<std::string(const std::string&)> trace_roles(const std::vector<VehicleTrace>& traces);

// time_s,vehicle,role,position_m,speed_mps,accel_mps2,gap_m,leader_speed_mps,mode (undefined = empty)
std::string traces_csv(const std::vector<VehicleTrace>& traces);

}  // namespace racer::sumo
