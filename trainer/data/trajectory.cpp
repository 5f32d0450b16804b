#include "data/trajectory.h"

#include "common/error.h"

namespace racer {

Trajectory Platoon::pair(std::size_t i) const {
  // The link index usually comes from the user (a CLI option), so a bad one is an input error.
  if (i >= followers()) {
    throw InputError(source, 0, "",
                     "link " + std::to_string(i) + " does not exist: the data has " + std::to_string(followers()) +
                         " link(s), numbered 0 (leader -> first follower) to " +
                         std::to_string(followers() == 0 ? 0 : followers() - 1));
  }
  Trajectory out;
  out.source = source;
  out.dt = dt;
  out.t = t;
  out.vl = speed[i];
  out.v = speed[i + 1];
  out.s = gap[i];
  return out;
}

}  // namespace racer
