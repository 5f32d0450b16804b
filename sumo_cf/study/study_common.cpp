#include "study/study.h"

#include <cmath>
#include <iostream>
#include <sstream>

#include "common/error.h"

namespace racer::sumo {

ControllerOptions controller_options(const StudyCommon& common, SessionOptions& session) {
  ControllerOptions co;
  co.dt = session.step_length_s;
  co.envelope = common.envelope;
  co.threads = common.threads;
  co.warn = common.warn;
  co.safety = common.safety;
  co.read_signals = false;  // racer's own roads have no traffic lights
  co.set_speed_from_road = common.set_speed_from_road;
  if (common.safety.on()) {
    session.additional_files.push_back(
        write_guard_vtype(common.work_dir / "scenario", common.type, common.safety, session.step_length_s));
    co.guard_type = guard_type_id(common.type);
  }
  return co;
}

nlohmann::json report_envelope_check(const EnvelopeCheck& check, const StudyCommon& common) {
  for (const auto& msg : check.problems(common.safety.on())) {
    if (common.warn) common.warn(msg);
    else std::cerr << "racer-sumo: warning: " << msg << "\n";
  }
  return check.to_json();
}

void check_model_step(const nlohmann::json& meta, const std::string& source, double step_s) {
  if (!meta.is_object() || !meta.contains("data") || !meta["data"].is_object() || !meta["data"].contains("dt")) return;
  const auto& dt = meta["data"]["dt"];
  if (!dt.is_number() || !(dt.get<double>() > 0.0)) throw InputError(source, 0, "meta.data.dt", "expected a step > 0 s");
  if (std::abs(dt.get<double>() - step_s) > 1e-9) {
    std::ostringstream msg;
    msg << "the model was trained on data with a " << dt.get<double>() << " s step but the simulation step is " << step_s
        << " s: its history window and its acceleration target mean other times here (pass --step-length "
        << dt.get<double>() << ", or train on data at " << step_s << " s)";
    throw InputError(source, 0, "meta.data.dt", msg.str());
  }
}

nlohmann::json no_controller_metrics() {
  // SUMO drives everything: nothing was asked of a model, nothing was handed over.
  return {{"fallbacks", 0},          {"inference_calls", 0},  {"model_calls", 0},          {"safety", "n/a"},
          {"responsible_vehicle_steps", 0}, {"interventions", 0}, {"safety_interventions", 0.0},
          {"handovers", 0},          {"handover_share", 0.0}, {"own_command_share", nullptr},
          {"signal_stops", 0},       {"red_light_violations", 0}, {"scheduled_stops", 0},
          {"drivers",
           {{"learned", 0}, {"own_physics", 0}, {"free_road", 0}, {"safe_speed_bounded", 0}, {"signal_stop", 0},
            {"scheduled_stop", 0}, {"handed_to_sumo", 0}, {"learned_share", nullptr}, {"own_physics_share", nullptr},
            {"free_road_share", nullptr}, {"safe_speed_bounded_share", nullptr}, {"signal_stop_share", nullptr},
            {"scheduled_stop_share", nullptr}, {"handed_to_sumo_share", nullptr}}}};
}

}  // namespace racer::sumo
