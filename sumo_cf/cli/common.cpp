#include "cli/common.h"

#include <cmath>
#include <cstdio>
#include <iostream>

#include "common/atomic_file.h"
#include "common/error.h"
#include "runtime/model_file.h"

namespace racer::sumo::cli {

void add_common_options(CLI::App& app, CommonOptions& o) {
  app.add_option("--model", o.model_path,
                 "Model file written by racer-train (OVRV/IDM/Gipps parameters, NN, PINN, RACER). "
                 "Without it SUMO's own car-following model (--sumo-model) drives, as a baseline")
      ->check(CLI::ExistingFile);
  app.add_option("--out", o.out_dir, "Output folder: trajectory.csv, metrics.json, and sumo/ (scenario files, logs)")
      ->required();
  app.add_flag("--force", o.force, "Replace outputs that already exist in --out");
  app.add_option("--backend", o.backend,
                 "libsumo: SUMO inside this process (fast); libtraci: a separate sumo/sumo-gui process over TraCI")
      ->check(CLI::IsMember({"libsumo", "libtraci"}))
      ->capture_default_str();
  app.add_option("--sumo-binary", o.sumo_binary,
                 "With --backend libtraci: the program to start, e.g. sumo-gui to watch the run (it starts "
                 "on its own and its window closes at the end)")
      ->capture_default_str();
  app.add_flag("--keep-gui-open", o.keep_gui_open,
               "With --sumo-binary sumo-gui: leave the window open at the end to look at the final state; "
               "racer-sumo writes its results once you close it (SUMO writes its outputs as it exits)");
  app.add_option("--gui-delay", o.gui_delay_ms,
                 "With sumo-gui: its Delay, ms of wall time per simulated second (1000 = real time, 0 = as fast "
                 "as it can)")
      ->check(CLI::Range(0.0, 1e6))
      ->capture_default_str();
  app.add_option("--netconvert", o.netconvert, "SUMO's network builder (used to build the road)")->capture_default_str();
  app.add_flag("--no-trajectory", o.no_trajectory, "Do not write trajectory.csv (metrics only)");
  app.add_option("--seed", o.seed, "SUMO's random seed")->capture_default_str();
  app.add_option("--step-length", o.step_length, "Simulation step, s (the model's data step; 0.1 for racer's data)")
      ->check(CLI::Range(0.001, 10.0))
      ->capture_default_str();
  app.add_option("--vehicle-length", o.vehicle_length, "Vehicle length, m")->check(CLI::Range(1.0, 30.0))->capture_default_str();
  app.add_option("--min-gap", o.min_gap, "SUMO's minGap, m (used by SUMO-driven vehicles; racer adds it back to gaps)")
      ->check(CLI::Range(0.0, 20.0))
      ->capture_default_str();
  app.add_option("--sumo-model", o.sumo_model,
                 "SUMO car-following model for vehicles racer does not drive (and after a safety fallback)")
      ->check(CLI::IsMember({"ACC", "CACC", "Krauss", "IDM", "EIDM"}))
      ->capture_default_str();
  app.add_option("--threads", o.threads,
                 "Threads the learned model may split a step's vehicles over (pays from about a hundred\n"
                 "controlled vehicles; 2 on a 2-core machine). Results do not depend on it")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  add_safety_options(app, o.safety, o.safety_options);
  add_set_speed_option(app, o.set_speed);
}

void add_set_speed_option(CLI::App& app, std::string& mode) {
  app.add_option("--set-speed", mode,
                 "The ACC's set speed of every car with one (the ACC law, blended models, racer-phys): road (the "
                 "desired speed SUMO gives the car on its lane, as a driver sets an ACC to the road) or model (the "
                 "calibrated one, which test-track runs that never cruise do not identify)")
      ->check(CLI::IsMember({"road", "model"}))
      ->capture_default_str();
}

void add_safety_options(CLI::App& app, std::string& mode, SafetyOptions& s) {
  app.add_option("--safety", mode,
                 "Driver/AEB layer behind the model: sumo (SUMO's safe speed bounds every command, counted as "
                 "interventions; outside the model's training envelope SUMO's model of the vType drives, counted as "
                 "hand-over) or off (the model's command exactly)")
      ->check(CLI::IsMember({"off", "sumo"}))
      ->capture_default_str();
  app.add_option("--safety-headway", s.headway_s, "--safety sumo: reaction time in SUMO's safe speed, s (>= the step)")
      ->check(CLI::Range(0.001, 10.0))
      ->capture_default_str();
  app.add_option("--safety-decel", s.decel,
                 "--safety sumo: the braking SUMO's safe speed assumes, and the hardest a command may brake, m/s^2")
      ->check(CLI::Range(0.5, 20.0))
      ->capture_default_str();
}

Prepared prepare(const CommonOptions& o) {
  const std::filesystem::path out(o.out_dir);
  const Overwrite ow = o.force ? Overwrite::kYes : Overwrite::kNo;
  if (!o.no_trajectory) check_can_write(out / "trajectory.csv", ow);
  check_can_write(out / "metrics.json", ow);
  check_can_write(out / "vehicles.csv", ow);
  Prepared p;
  if (!o.model_path.empty()) {
    LoadedModel loaded = load_model(o.model_path);
    check_model_step(loaded.meta, o.model_path, o.step_length);
    p.model = std::move(loaded.model);
    p.common.envelope = Envelope::from_meta(loaded.meta, o.model_path);
  }
  p.common.session.backend = parse_backend(o.backend);
  p.common.session.sumo_binary = o.sumo_binary;
  p.common.session.keep_gui_open = o.keep_gui_open;
  p.common.session.gui_delay_ms = o.gui_delay_ms;
  p.common.session.seed = o.seed;
  p.common.session.step_length_s = o.step_length;
  p.common.netconvert = o.netconvert;
  p.common.type.length_m = o.vehicle_length;
  p.common.type.min_gap_m = o.min_gap;
  p.common.type.car_follow_model = o.sumo_model;
  p.common.threads = o.threads;
  // Absolute: SUMO resolves relative paths inside scenario files against the file that names them,
  // not against our working directory.
  p.common.work_dir = std::filesystem::absolute(out) / "sumo";
  p.common.record = true;  // metrics such as amplification need the traces
  p.common.safety = o.safety_options;
  p.common.safety.mode = parse_safety(o.safety);
  p.common.set_speed_from_road = o.set_speed == "road";
  return p;
}

std::string duration_text(double s) {
  char buf[32];
  const long t = static_cast<long>(s + 0.5);
  if (t >= 3600) std::snprintf(buf, sizeof(buf), "%ldh%02ldm", t / 3600, (t % 3600) / 60);
  else std::snprintf(buf, sizeof(buf), "%ldm%02lds", t / 60, t % 60);
  return buf;
}

void print_fuel(const nlohmann::json& m) {
  if (!m.contains("fuel") || !m["fuel"].contains("by_role")) return;
  auto num = [](const nlohmann::json& j, int digits) -> std::string {
    if (!j.is_number()) return "n/a";
    char buf[40];
    std::snprintf(buf, sizeof(buf), "%.*f", digits, j.get<double>());
    return buf;
  };
  for (const auto& [role, f] : m["fuel"]["by_role"].items()) {
    std::cout << "  " << role << ": " << f["vehicles"].get<std::size_t>() << " vehicles, fuel " << num(f["fuel_l_per_100km"], 2)
              << " l/100 km (" << num(f["fuel_l"], 3) << " l), CO2 " << num(f["co2_g_per_km"], 1) << " g/km, mean travel time "
              << num(f["mean_travel_time_s"], 1) << " s\n";
  }
}

void print_drivers(const nlohmann::json& m) {
  if (!m.contains("drivers") || !m.contains("responsible_vehicle_steps") || m["responsible_vehicle_steps"].get<std::size_t>() == 0) return;
  const auto& d = m["drivers"];
  auto pct = [](const nlohmann::json& j) -> std::string {
    if (!j.is_number()) return "n/a";
    char buf[40];
    std::snprintf(buf, sizeof(buf), "%.1f %%", 100.0 * j.get<double>());
    return buf;
  };
  std::cout << "  who drove the " << m["responsible_vehicle_steps"].get<std::size_t>() << " model vehicle-steps: learned "
            << pct(d["learned_share"]) << ", own physics " << pct(d["own_physics_share"]) << ", free road "
            << pct(d["free_road_share"]) << ", bounded by SUMO's safe speed " << pct(d["safe_speed_bounded_share"])
            << ", stopped for a signal " << pct(d.value("signal_stop_share", nlohmann::json())) << ", held at a stop of its route "
            << pct(d.value("scheduled_stop_share", nlohmann::json())) << ", handed to SUMO " << pct(d["handed_to_sumo_share"]) << "; own command (free road left out) "
            << pct(m["own_command_share"]) << "\n";
  if (d.contains("interventions_by_cause") && d["safe_speed_bounded"].get<std::size_t>() > 0) {
    const auto& c = d["interventions_by_cause"];
    std::cout << "  why SUMO's safe speed bounded the " << d["safe_speed_bounded"].get<std::size_t>() << " commands:";
    const char* sep = " ";
    for (const char* k : {"car_following", "cut_in", "own_lane_change", "merge_or_junction", "road_ahead", "insertion"}) {
      if (!c.contains(k)) continue;
      std::cout << sep << k << " " << pct(c[std::string(k) + "_share"]);
      sep = ", ";
    }
    std::cout << "\n";
  }
  if (m.contains("red_light_violations")) {
    std::cout << "  signals: " << m.value("signal_stops", std::size_t{0}) << " steps stopped for a light (not interventions), "
              << m["red_light_violations"].get<std::size_t>() << " red lights crossed\n";
  }
}

void write_outputs(const CommonOptions& o, const StudyResult& r) {
  const std::filesystem::path out(o.out_dir);
  const Overwrite ow = o.force ? Overwrite::kYes : Overwrite::kNo;
  if (!o.no_trajectory) write_file_atomically(out / "trajectory.csv", traces_csv(r.traces), ow);
  write_file_atomically(out / "metrics.json", r.metrics.dump(2) + "\n", ow);
  if (!r.vehicles_csv.empty()) write_file_atomically(out / "vehicles.csv", r.vehicles_csv, ow);
  const auto& m = r.metrics;
  auto num = [&](const char* key) -> std::string {
    if (!m.contains(key) || m.at(key).is_null()) return "n/a";
    std::ostringstream os;
    os.precision(4);
    os << m.at(key).get<double>();
    return os.str();
  };
  std::cout << m.value("scenario", "") << " (" << m.value("backend", "") << ", " << m.value("model", "")
            << "): " << m.value("steps", 0) << " steps in " << num("wall_time_s") << " s (" << num("steps_per_s")
            << " steps/s)\n"
            << "  collisions " << m.value("collisions", 0) << ", min gap " << num("min_gap_m") << " m, min TTC "
            << num("min_ttc_s") << " s, safety fallbacks " << m.value("fallbacks", 0) << "\n";
  if (m.value("safety", "") == "sumo") {
    std::cout << "  driver layer (--safety sumo): " << num("safety_interventions")
              << " interventions per 1000 vehicle-steps, handed over to SUMO in " << 100.0 * m.value("handover_share", 0.0)
              << " % of them\n";
  }
  print_drivers(m);
  if (m.contains("envelope_clamped_fraction") && m["envelope_clamped_fraction"].get<double>() > 0) {
    // Outside the training envelope the model answers for a state it never saw: say how often.
    std::cout << "  current state outside the training envelope (clamped) in "
              << 100.0 * m["envelope_clamped_fraction"].get<double>() << " % of model calls\n";
  }
  if (m.contains("amplification") && !m["amplification"]["max_link_speed_std_ratio"].is_null()) {
    std::cout << "  worst link disturbance amplification (speed std ratio) "
              << m["amplification"]["max_link_speed_std_ratio"].get<double>() << "\n";
  }
  if (m.contains("detector") && !m["detector"]["flow_veh_per_h"].is_null()) {
    std::cout << "  detector: " << m["detector"]["vehicles"].get<int>() << " vehicles, flow "
              << m["detector"]["flow_veh_per_h"].get<double>() << " veh/h\n";
  }
  print_fuel(m);
  std::cout << "  wrote " << (o.no_trajectory ? "" : (out / "trajectory.csv").string() + ", ")
            << (out / "metrics.json").string() << (r.vehicles_csv.empty() ? "" : ", " + (out / "vehicles.csv").string()) << "\n";
}

}  // namespace racer::sumo::cli
