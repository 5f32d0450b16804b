#pragma once
// The in-memory shape of car-following data. Every reader (uniform CSV, platoon CSV, OpenACC) and
// the synthetic test track produce these; everything downstream consumes only these.
#include <cstddef>
#include <string>
#include <vector>

namespace racer {

// One follower behind one leader on a uniform time grid.
struct Trajectory {
  std::string source;       // file path, or e.g. "synth:min_gap:seed=0"
  double dt = 0.1;          // s, uniform (validated by the readers)
  std::vector<double> t;    // s
  std::vector<double> vl;   // leader speed, m/s
  std::vector<double> v;    // follower speed, m/s
  std::vector<double> s;    // bumper-to-bumper spacing, m

  std::size_t size() const { return t.size(); }
  double r(std::size_t i) const { return vl[i] - v[i]; }  // relative speed, m/s
};

// A leader followed by N >= 1 followers (the 3-vehicle platoon files hold N = 2).
struct Platoon {
  std::string source;
  double dt = 0.1;
  std::vector<double> t;
  std::vector<std::vector<double>> speed;  // speed[i][k]: vehicle i (0 = leader) at row k
  std::vector<std::vector<double>> gap;    // gap[i][k]: from vehicle i to vehicle i+1, size N

  std::size_t size() const { return t.size(); }
  std::size_t followers() const { return gap.size(); }
  // The pair (vehicle i -> i+1) as a Trajectory, for calibration or evaluation of one link.
  Trajectory pair(std::size_t i) const;
};

}  // namespace racer
