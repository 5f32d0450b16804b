#include "measure/trace.h"

#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <unordered_map>

namespace racer::sumo {

void VehicleTrace::push(double ti, double xi, double vi, double dt, double si, double vli, int m) {
  a.push_back(v.empty() ? std::numeric_limits<double>::quiet_NaN() : (vi - v.back()) / dt);
  t.push_back(ti);
  x.push_back(xi);
  v.push_back(vi);
  s.push_back(si);
  vl.push_back(vli);
  mode.push_back(m);
}

std::function<std::string(const std::string&)> trace_roles(const std::vector<VehicleTrace>& traces) {
  auto roles = std::make_shared<std::unordered_map<std::string, std::string>>();
  for (const auto& tr : traces) (*roles)[tr.id] = tr.role;
  return [roles](const std::string& id) {
    const auto it = roles->find(id);
    return it == roles->end() ? std::string() : it->second;
  };
}

std::string traces_csv(const std::vector<VehicleTrace>& traces) {
  static const char* kModes[] = {"scripted", "controlled", "released", "sumo", "handed_over"};
  std::string out = "time_s,vehicle,role,position_m,speed_mps,accel_mps2,gap_m,leader_speed_mps,mode\n";
  char buf[96];
  auto field = [&](double x) {
    if (std::isfinite(x)) {
      std::snprintf(buf, sizeof(buf), ",%.6f", x);
      out += buf;
    } else {
      out += ",";
    }
  };
  for (const auto& tr : traces) {
    for (std::size_t k = 0; k < tr.t.size(); ++k) {
      std::snprintf(buf, sizeof(buf), "%.2f", tr.t[k]);
      out += buf;
      out += "," + tr.id + "," + tr.role;
      field(tr.x[k]);
      field(tr.v[k]);
      field(tr.a[k]);
      field(tr.s[k]);
      field(tr.vl[k]);
      out += ",";
      out += kModes[tr.mode[k] < 0 || tr.mode[k] > 4 ? 3 : tr.mode[k]];
      out += "\n";
    }
  }
  return out;
}

}  // namespace racer::sumo
