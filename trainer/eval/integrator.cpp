#include "eval/integrator.h"

#include "common/error.h"

namespace racer {

Integrator parse_integrator(const std::string& name) {
  if (name == "paper") return Integrator::kPaperEuler;
  if (name == "sumo") return Integrator::kSumoEuler;
  throw InputError("integrator '" + name +
                   "' is not known: use 'paper' (the paper's explicit Euler, the default) or 'sumo' "
                   "(SUMO's default Euler update)");
}

std::string to_string(Integrator integrator) {
  switch (integrator) {
    case Integrator::kPaperEuler:
      return "paper";
    case Integrator::kSumoEuler:
      return "sumo";
  }
  return "unknown";
}

}  // namespace racer
