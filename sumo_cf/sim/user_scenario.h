#pragma once
// A user's SUMO scenario (a .sumocfg racer did not write), read and prepared so that racer can run
// it without ever writing to the user's files or folders:
//  - the configuration is read with pugixml and SUMO's own option table (`sumo --save-template`,
//    which gives every option's type and synonyms), so an option is classified the way SUMO sees it;
//  - racer runs a derived copy, OUT/sumo/scenario/<name>.sumocfg: input files (network, routes,
//    additional files, weights, ...) are the user's, named by absolute path; every output the user
//    configured (FCD, tripinfo, emissions, summary, logs, ... and detector, edgeData, timedEvent,
//    calibrator and routeProbe outputs inside additional files) is produced as without racer, with
//    its file name, but inside OUT/sumo/outputs/ (the path relative to the configuration's folder is
//    kept where the output was inside it). Additional files that write outputs are copied there
//    with the output attributes redirected and their other file references made absolute; the rest
//    are used in place. A configured output-prefix is applied to the redirected names by racer (with
//    SUMO's TIME substitution), since SUMO would prepend it to an absolute path;
//  - the vTypes, vTypeDistributions and the types vehicles, flows and trips depart with are read
//    from the route and additional files, so a --control type no file defines is an error before
//    the run, and the fastest lane of the network is known for the envelope check.
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <vector>

namespace racer::sumo {

// SUMO's types that exist without being defined (SUMO 1.15).
bool is_sumo_default_type(const std::string& id);

// SUMO's rule for vType (and vehicle) ids: not empty, none of  space tab | \ ' " ; , < > &.
bool is_valid_sumo_id(const std::string& id);

struct SumoOptionTable {
  struct Info {
    std::string topic, type;
  };
  std::map<std::string, Info> options;           // canonical name -> topic ("input", "output", ...), type ("FILE", ...)
  std::map<std::string, std::string> synonyms;   // any name, synonyms included -> canonical name
  std::string canonical(const std::string& name) const;  // "" if SUMO has no such option
  bool is_output(const std::string& canonical_name) const;  // a file SUMO writes
  bool is_input_file(const std::string& canonical_name) const;  // a file (or folder) SUMO reads
};
// Runs `sumo_binary --save-template` into work_dir and reads it (InputError if that fails).
SumoOptionTable sumo_option_table(const std::string& sumo_binary, const std::filesystem::path& work_dir);

struct VTypeDefinition {
  std::string id;
  std::filesystem::path file;
  std::size_t line = 0;
  std::string distribution;  // the vTypeDistribution it is defined in ("" at the top level)
  double speed_factor = 1.0;  // the mean of its speedFactor (SUMO's default for cars: 1)
  double max_speed = 1e9;     // its maxSpeed (unbounded when the element does not set one)
  std::string element_xml;    // the <vType> element as written (to derive a vType from it)
};

struct RedirectedOutput {
  std::string what;  // e.g. "option tripinfo-output", "inductionLoop 'det' in FILE"
  std::filesystem::path original, redirected;
};

struct UserScenario {
  std::filesystem::path config;   // the user's configuration (absolute)
  std::filesystem::path derived;  // what racer runs
  std::filesystem::path outputs_dir;
  std::filesystem::path net_file;
  std::vector<std::filesystem::path> route_files, additional_files;  // the user's (absolute)
  // Every file the reader parsed, in order: the configuration, its additional files and the files
  // they include, its route files and theirs, the network (what a sweep's resume hash covers).
  std::vector<std::filesystem::path> read_files;
  double step_length_s = 1.0;  // the configuration's (SUMO's default 1 s when it sets none)
  bool step_length_set = false;
  double begin_s = 0.0, end_s = -1.0;  // -1: no end, SUMO runs until every vehicle has arrived
  std::map<std::string, VTypeDefinition> vtypes;
  std::map<std::string, std::vector<std::string>> distributions;  // id -> member vType ids
  std::map<std::string, std::size_t> departing;  // type (or distribution) -> vehicle/flow/trip elements naming it
  std::vector<RedirectedOutput> outputs;
  // The configured collision, tripinfo and error-log outputs (redirected; "" when not configured):
  // racer reads its numbers from them instead of adding its own.
  std::filesystem::path collision_file, tripinfo_file, log_file;
  double max_speed_limit_mps = 0.0;  // the fastest lane of the network (internal lanes excluded)
  std::size_t traffic_lights = 0;    // signalised junctions of the network (0: no light to read)
  std::string fastest_edge;

  // A vType or vTypeDistribution of the scenario, or one of SUMO's default types.
  bool defines(const std::string& type) const;
  bool is_distribution(const std::string& type) const { return distributions.count(type) != 0; }
  // The vTypes a vehicle of `type` can end up with: the type itself, or a distribution's members.
  std::vector<std::string> member_types(const std::string& type) const;
  // "passenger, truck (in DEFAULT_VEHTYPE), DEFAULT_VEHTYPE (distribution)" for messages.
  std::string defined_types_text() const;
};

struct UserScenarioOptions {
  std::string sumo_binary = "sumo";
  std::filesystem::path work_dir;  // derived files in work_dir/scenario, outputs in work_dir/outputs
};

// Reads `sumocfg` and everything it names (InputError naming the file and line for a missing or
// broken file) and writes the derived configuration. Never writes outside work_dir.
UserScenario read_user_scenario(const std::filesystem::path& sumocfg, const UserScenarioOptions& options);

// Adds racer's own additional file (the vTypes it defines: safety guards, SUMO's ACC of a sweep) to
// the derived configuration, after the user's, so the user's vTypes exist when it is read.
void add_additional_file(const UserScenario& scenario, const std::filesystem::path& file);

}  // namespace racer::sumo
