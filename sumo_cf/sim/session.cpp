#include "sim/session.h"

#include <cstdlib>
#include <iostream>
#include <set>

#include <pugixml.hpp>

#include "common/error.h"
#include "sim/process.h"
#include "sim/xml.h"

namespace racer::sumo {

BackendKind parse_backend(const std::string& name) {
  if (name == "libsumo") return BackendKind::kLibsumo;
  if (name == "libtraci") return BackendKind::kLibtraci;
  throw InputError("unknown SUMO backend '" + name + "' (use libsumo or libtraci)");
}

std::string to_string(BackendKind kind) { return kind == BackendKind::kLibsumo ? "libsumo" : "libtraci"; }

std::unique_ptr<SumoBackend> make_backend(BackendKind kind) {
  return kind == BackendKind::kLibsumo ? make_libsumo_backend() : make_libtraci_backend();
}

namespace {
// How long a sumo process may take to write its outputs and exit after the TraCI close.
constexpr std::chrono::milliseconds kSumoExitTimeout{60000};
}  // namespace

bool is_sumo_gui(const std::string& binary) {
  return std::filesystem::path(binary).filename().string().rfind("sumo-gui", 0) == 0;
}

Session::Session(const SessionOptions& options) : options_(options), gui_(is_sumo_gui(options.sumo_binary)) {
  ensure_sumo_home();
  if (options.step_length_s <= 0.0) throw InputError("the SUMO step length must be > 0 s");
  if (gui_ && options.backend == BackendKind::kLibsumo) {
    throw InputError("'" + options.sumo_binary + "' needs the libtraci backend: libsumo runs SUMO inside racer, without a window");
  }
  if (options.keep_gui_open && !gui_) {
    throw InputError("keeping the GUI open needs sumo-gui as the SUMO binary, not '" + options.sumo_binary + "'");
  }
  if (!options_.notice) {
    options_.notice = [](const std::string& message) { std::cerr << "racer-sumo: " << message << std::endl; };
  }
  std::error_code ec;
  std::filesystem::create_directories(options.work_dir, ec);
  if (ec) throw InputError(options.work_dir.string(), 0, "", "cannot create the SUMO work folder: " + ec.message());
  const bool config = !options.config_file.empty();
  const std::filesystem::path& input = config ? options.config_file : options.net_file;
  if (!std::filesystem::is_regular_file(input)) {
    throw InputError(input.string(), 0, "", config ? "the SUMO configuration does not exist" : "the SUMO network file does not exist");
  }
  auto or_default = [&](const std::filesystem::path& p, const char* name) { return p.empty() ? options.work_dir / name : p; };
  collision_file_ = or_default(options.collision_file, "collisions.xml");
  tripinfo_file_ = or_default(options.tripinfo_file, "tripinfo.xml");
  log_file_ = or_default(options.log_file, "sumo.log");
  for (const auto* f : {&collision_file_, &tripinfo_file_, &log_file_}) {
    std::filesystem::create_directories(f->parent_path(), ec);
    std::filesystem::remove(*f, ec);
  }
  auto join = [](const std::vector<std::filesystem::path>& files) {
    std::string s;
    for (const auto& f : files) s += (s.empty() ? "" : ",") + f.string();
    return s;
  };
  if (config) {
    args_ = {"-c", options.config_file.string()};
  } else {
    args_ = {"-n", options.net_file.string()};
  }
  if (!options.route_files.empty()) args_.insert(args_.end(), {"-r", join(options.route_files)});
  if (!options.additional_files.empty()) args_.insert(args_.end(), {"-a", join(options.additional_files)});
  // Collisions are logged, not resolved (so a bad controller shows as a count instead of vanishing
  // vehicles), a touching pair counts (mingap-factor 0) and, unless the configuration's teleports
  // are kept (keep_configured_teleports), nothing is ever teleported. Every
  // vehicle carries an emissions device and its trip is recorded, also when it is still driving at
  // the end, so every study reports fuel and CO2 from SUMO's own emission model.
  args_.insert(args_.end(), {"--step-length", std::to_string(options.step_length_s),
                             "--collision.action", "warn",
                             "--collision.mingap-factor", "0",
                             "--collision-output", collision_file_.string(),
                             "--tripinfo-output", tripinfo_file_.string(),
                             "--tripinfo-output.write-unfinished", "true",
                             "--device.emissions.probability", "1",
                             "--error-log", log_file_.string(),
                             "--no-step-log", "true",
                             "--duration-log.disable", "true"});
  if (!options.keep_configured_teleports) args_.insert(args_.end(), {"--time-to-teleport", "-1"});
  if (options.set_seed) args_.insert(args_.end(), {"--seed", std::to_string(options.seed)});
  // sumo-gui would otherwise wait for someone to press play, and stay open after the run with its
  // outputs unwritten (it writes them as it exits).
  if (gui_) args_.push_back("--start");
  if (gui_ && !options.keep_gui_open) args_.push_back("--quit-on-end");
  if (gui_) args_.insert(args_.end(), {"--delay", std::to_string(options.gui_delay_ms)});
  args_.insert(args_.end(), options.extra_args.begin(), options.extra_args.end());
  backend_ = make_backend(options.backend);
  if (gui_) {
    // Kept open, sumo-gui shows a scenario it cannot load in its window and waits there (with
    // --quit-on-end it exits, and racer reports SUMO's message).
    options_.notice(std::string("waiting for sumo-gui to open and load the scenario; the run starts on its own") +
                    (options.keep_gui_open ? " (should its window show an error instead, close it)" : ""));
  }
  try {
    backend_->start({options.sumo_binary, args_, log_file_.string(), options.choose_traci_port});
  } catch (const InputError& e) {
    // Name the scenario: SUMO's own message may not (libsumo writes its errors to stderr only).
    throw InputError(input.string(), 0, "", std::string("SUMO could not run this scenario: ") + e.what());
  }
  try {
    const std::string v = backend_->option("emissions.volumetric-fuel");
    fuel_in_ml_ = v == "true" || v == "1";
  } catch (const std::exception&) {
    fuel_in_ml_ = false;  // an older SUMO without the option reports mg
  }
}

Session::~Session() {
  if (!closed_ && backend_) backend_->close(std::chrono::milliseconds(2000));
}

std::vector<CollisionEvent> Session::close() {
  if (!closed_) {
    closed_ = true;
    try {
      for (const auto& type : backend_->type_ids()) {
        emission_classes_[type] = backend_->emission_class(type);
        vehicle_classes_[type] = backend_->vehicle_class(type);
      }
    } catch (const std::exception&) {
      // A simulation whose peer died: the trips still name their types; fuel then uses the default density.
    }
    // A sumo process writes its outputs as it exits, so they are read only once it has; sumo and a
    // sumo-gui started with --quit-on-end exit right after the TraCI close.
    const auto exit_timeout = options_.keep_gui_open ? ChildProcess::kForever : kSumoExitTimeout;
    if (options_.keep_gui_open) {
      options_.notice("the run is over and sumo-gui stays open: close its window to finish "
                      "(SUMO writes its outputs only as it exits; the results follow)");
    }
    exit_status_ = backend_->close(exit_timeout);
  }
  if (!exit_status_) {
    throw InputError(collision_file_.string(), 0, "",
                     "SUMO did not exit within " + std::to_string(kSumoExitTimeout.count() / 1000) +
                         " s of the end of the run and was stopped, so it never finished this collision output; "
                         "the run's collisions are unknown (log: " + log_file_.string() + ")");
  }
  if (*exit_status_ != 0) {
    throw InputError(collision_file_.string(), 0, "",
                     "SUMO exited with status " + std::to_string(*exit_status_) +
                         " after the run, so this collision output may be incomplete; log " + log_file_.string() +
                         ":\n" + tail_of_file(log_file_));
  }
  if (!outputs_read_) {
    collisions_ = read_collision_output(collision_file_);
    trips_ = read_tripinfo(tripinfo_file_);
    outputs_read_ = true;
  }
  return collisions_;
}

std::vector<CollisionEvent> read_collision_output(const std::filesystem::path& path) {
  std::vector<CollisionEvent> out;
  if (!std::filesystem::exists(path)) return out;
  pugi::xml_document doc;
  load_xml(doc, path, "SUMO's collision output");  // (gzipped when its configured name ends in .gz)
  std::set<std::pair<std::string, std::string>> seen;
  for (const auto& c : doc.child("collisions").children("collision")) {
    CollisionEvent e{c.attribute("time").as_double(), c.attribute("collider").as_string(),
                     c.attribute("victim").as_string()};
    if (seen.insert({e.collider, e.victim}).second) out.push_back(e);
  }
  return out;
}

}  // namespace racer::sumo

namespace racer::sumo {

std::vector<TripRecord> read_tripinfo(const std::filesystem::path& path) {
  std::vector<TripRecord> out;
  if (!std::filesystem::exists(path)) return out;
  pugi::xml_document doc;
  load_xml(doc, path, "SUMO's tripinfo output");  // (gzipped when its configured name ends in .gz)
  for (const auto& t : doc.child("tripinfos").children("tripinfo")) {
    TripRecord r;
    r.id = t.attribute("id").as_string();
    r.vtype = t.attribute("vType").as_string();
    r.depart_s = t.attribute("depart").as_double();
    r.arrival_s = t.attribute("arrival").as_double(-1.0);
    // write-unfinished marks a vehicle still driving at the end with arrival -1 and vaporized="end".
    r.arrived = r.arrival_s >= 0.0 && std::string(t.attribute("vaporized").as_string()) != "end";
    r.duration_s = t.attribute("duration").as_double();
    r.route_length_m = t.attribute("routeLength").as_double();
    r.time_loss_s = t.attribute("timeLoss").as_double();
    r.waiting_time_s = t.attribute("waitingTime").as_double();
    r.waiting_count = t.attribute("waitingCount").as_int();
    if (const auto e = t.child("emissions")) {
      r.has_emissions = true;
      r.fuel = e.attribute("fuel_abs").as_double();
      r.co2_mg = e.attribute("CO2_abs").as_double();
    }
    out.push_back(std::move(r));
  }
  return out;
}

}  // namespace racer::sumo
