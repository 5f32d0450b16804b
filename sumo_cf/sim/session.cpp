#include "sim/session.h"

#include <cstdlib>
#include <set>

#include <pugixml.hpp>

#include "common/error.h"
#include "sim/process.h"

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

Session::Session(const SessionOptions& options) : options_(options) {
  ensure_sumo_home();
  if (options.step_length_s <= 0.0) throw InputError("the SUMO step length must be > 0 s");
  std::error_code ec;
  std::filesystem::create_directories(options.work_dir, ec);
  if (ec) throw InputError(options.work_dir.string(), 0, "", "cannot create the SUMO work folder: " + ec.message());
  if (!std::filesystem::is_regular_file(options.net_file)) {
    throw InputError(options.net_file.string(), 0, "", "the SUMO network file does not exist");
  }
  collision_file_ = options.work_dir / "collisions.xml";
  log_file_ = options.work_dir / "sumo.log";
  std::filesystem::remove(collision_file_, ec);
  std::filesystem::remove(log_file_, ec);
  auto join = [](const std::vector<std::filesystem::path>& files) {
    std::string s;
    for (const auto& f : files) s += (s.empty() ? "" : ",") + f.string();
    return s;
  };
  args_ = {"-n", options.net_file.string()};
  if (!options.route_files.empty()) args_.insert(args_.end(), {"-r", join(options.route_files)});
  if (!options.additional_files.empty()) args_.insert(args_.end(), {"-a", join(options.additional_files)});
  // Collisions are logged, not resolved (so a bad controller shows as a count instead of vanishing
  // vehicles), a touching pair counts (mingap-factor 0) and nothing is ever teleported.
  args_.insert(args_.end(), {"--step-length", std::to_string(options.step_length_s),
                             "--collision.action", "warn",
                             "--collision.mingap-factor", "0",
                             "--time-to-teleport", "-1",
                             "--collision-output", collision_file_.string(),
                             "--error-log", log_file_.string(),
                             "--seed", std::to_string(options.seed),
                             "--no-step-log", "true",
                             "--duration-log.disable", "true"});
  args_.insert(args_.end(), options.extra_args.begin(), options.extra_args.end());
  backend_ = make_backend(options.backend);
  try {
    backend_->start({options.sumo_binary, args_, log_file_.string(), options.choose_traci_port});
  } catch (const InputError& e) {
    // Name the scenario: SUMO's own message may not (libsumo writes its errors to stderr only).
    throw InputError(options.net_file.string(), 0, "", std::string("SUMO could not run this scenario: ") + e.what());
  }
}

Session::~Session() {
  if (!closed_ && backend_) backend_->close();
}

std::vector<CollisionEvent> Session::close() {
  if (closed_) return read_collision_output(collision_file_);
  closed_ = true;
  backend_->close();
  return read_collision_output(collision_file_);
}

std::vector<CollisionEvent> read_collision_output(const std::filesystem::path& path) {
  std::vector<CollisionEvent> out;
  if (!std::filesystem::exists(path)) return out;
  pugi::xml_document doc;
  const auto result = doc.load_file(path.c_str());
  if (!result) throw InputError(path.string(), 0, "", std::string("unreadable collision output: ") + result.description());
  std::set<std::pair<std::string, std::string>> seen;
  for (const auto& c : doc.child("collisions").children("collision")) {
    CollisionEvent e{c.attribute("time").as_double(), c.attribute("collider").as_string(),
                     c.attribute("victim").as_string()};
    if (seen.insert({e.collider, e.victim}).second) out.push_back(e);
  }
  return out;
}

}  // namespace racer::sumo
