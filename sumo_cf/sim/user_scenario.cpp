#include "sim/user_scenario.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <ctime>
#include <functional>
#include <sstream>

#include <pugixml.hpp>

#include "common/error.h"
#include "common/text.h"
#include "sim/process.h"
#include "sim/xml.h"

namespace racer::sumo {
namespace {

namespace fs = std::filesystem;

std::string join_list(const std::vector<std::string>& parts) {
  std::string out;
  for (const auto& p : parts) out += (out.empty() ? "" : ",") + p;
  return out;
}

fs::path resolve(const fs::path& base_dir, const std::string& value) {
  const fs::path p(value);
  return (p.is_absolute() ? p : base_dir / p).lexically_normal();
}

// SUMO's TIME values: seconds, or h:m:s / d:h:m:s.
bool parse_time(const std::string& text, double& out) {
  if (text.empty()) return false;
  std::vector<double> parts;
  std::string cur;
  for (char c : text + ":") {
    if (c != ':') {
      cur += c;
      continue;
    }
    char* end = nullptr;
    const double x = std::strtod(cur.c_str(), &end);
    if (cur.empty() || *end != '\0') return false;
    parts.push_back(x);
    cur.clear();
  }
  double s = 0.0;
  const double unit[] = {1.0, 60.0, 3600.0, 86400.0};
  if (parts.size() > 4) return false;
  for (std::size_t i = 0; i < parts.size(); ++i) s += parts[parts.size() - 1 - i] * unit[i];
  out = s;
  return std::isfinite(s);
}

// The mean of a speedFactor attribute: a number, or norm(mean, dev[, ...]) / normc(...).
double speed_factor_mean(const std::string& text) {
  if (text.empty()) return 1.0;
  const auto open = text.find('(');
  const std::string first = open == std::string::npos ? text : text.substr(open + 1, text.find_first_of(",)", open + 1) - open - 1);
  char* end = nullptr;
  const double x = std::strtod(first.c_str(), &end);
  return end != first.c_str() && std::isfinite(x) && x > 0.0 ? x : 1.0;
}

// Elements of additional files that write an output, and the attribute naming it (SUMO 1.15).
const char* output_attribute(const std::string& element) {
  static const std::map<std::string, const char*> table{
      {"e1Detector", "file"},       {"inductionLoop", "file"},   {"instantInductionLoop", "file"},
      {"e2Detector", "file"},       {"laneAreaDetector", "file"}, {"e3Detector", "file"},
      {"entryExitDetector", "file"}, {"edgeData", "file"},        {"laneData", "file"},
      {"edgeRelations", "file"},    {"tazRelations", "file"},     {"routeProbe", "file"},
      {"vTypeProbe", "file"},       {"timedEvent", "dest"},       {"calibrator", "output"}};
  const auto it = table.find(element);
  return it == table.end() ? nullptr : it->second;
}

// Attributes of other elements that name a file SUMO reads relative to the additional file.
bool is_input_path_attribute(const std::string& name) { return name == "file" || name == "href" || name == "imgFile"; }

void for_each_element(pugi::xml_node node, const std::function<void(pugi::xml_node)>& fn) {
  for (pugi::xml_node c = node.first_child(); c; c = c.next_sibling()) {
    if (c.type() != pugi::node_element) continue;
    fn(c);
    for_each_element(c, fn);
  }
}

// Loads an additional or route file with every <include href="..."/> replaced by the children of
// the included file's root (SUMO reads includes at that place), recursively. The included
// elements' file names (inputs and outputs) are made absolute against the included file's folder,
// where SUMO resolves them, so the caller can treat the whole document as one file's.
void load_with_includes(pugi::xml_document& doc, const fs::path& file, const std::string& what, std::vector<fs::path>& read,
                        int depth = 0) {
  load_xml(doc, file, what);
  read.push_back(file);
  std::vector<pugi::xml_node> includes;
  for_each_element(doc.document_element(), [&](pugi::xml_node e) {
    if (std::string(e.name()) == "include") includes.push_back(e);
  });
  for (pugi::xml_node inc : includes) {
    const std::string href = inc.attribute("href").as_string();
    const std::size_t line = line_of_offset(file, inc.offset_debug());
    if (href.empty()) throw InputError(file.string(), line, "href", "an <include> without href");
    if (depth >= 8) throw InputError(file.string(), line, "href", "includes nested more than 8 deep (a cycle?)");
    const fs::path included = resolve(file.parent_path(), href);
    pugi::xml_document sub;
    load_with_includes(sub, included, "a file included by " + file.string(), read, depth + 1);
    const fs::path dir = included.parent_path();
    for (pugi::xml_node c = sub.document_element().first_child(); c; c = c.next_sibling()) {
      pugi::xml_node copy = inc.parent().insert_copy_before(c, inc);
      auto absolutize = [&](pugi::xml_node e) {
        const char* out_attr = output_attribute(e.name());
        for (pugi::xml_attribute a : e.attributes()) {
          const std::string name = a.name();
          if ((out_attr && name == out_attr) || (!out_attr && is_input_path_attribute(name))) {
            if (!std::string(a.value()).empty()) a.set_value(resolve(dir, a.value()).string().c_str());
          }
        }
      };
      if (copy.type() != pugi::node_element) continue;
      absolutize(copy);
      for_each_element(copy, absolutize);
    }
    inc.parent().remove_child(inc);
  }
}

// Option elements of a configuration: children of the sections (SUMO ignores the section names) or
// of the root itself.
std::vector<pugi::xml_node> option_nodes(pugi::xml_node root) {
  std::vector<pugi::xml_node> out;
  for (pugi::xml_node c : root.children()) {
    if (c.type() != pugi::node_element) continue;
    if (c.attribute("value")) {
      out.push_back(c);
      continue;
    }
    for (pugi::xml_node o : c.children()) {
      if (o.type() == pugi::node_element && o.attribute("value")) out.push_back(o);
    }
  }
  return out;
}

std::string timestamp() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  localtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%d-%H-%M-%S", &tm);
  return buf;
}

class Preparer {
 public:
  Preparer(const fs::path& config, const UserScenarioOptions& o) : options_(o) {
    sc_.config = fs::absolute(config).lexically_normal();
    config_dir_ = sc_.config.parent_path();
    sc_.outputs_dir = fs::absolute(o.work_dir) / "outputs";
    scenario_dir_ = fs::absolute(o.work_dir) / "scenario";
  }

  UserScenario run() {
    pugi::xml_document doc;
    load_xml(doc, sc_.config, "the SUMO configuration");
    sc_.read_files.push_back(sc_.config);
    pugi::xml_node root = doc.document_element();
    const auto options = option_nodes(root);
    if (options.empty()) {
      throw InputError(sc_.config.string(), 0, "", "not a SUMO configuration: no <option value=\"...\"/> elements under <" +
                                                        std::string(root.name()) + ">");
    }
    std::error_code ec;
    fs::create_directories(scenario_dir_, ec);
    fs::create_directories(sc_.outputs_dir, ec);
    if (ec) throw InputError(scenario_dir_.string(), 0, "", "cannot create racer's scenario folder: " + ec.message());
    table_ = sumo_option_table(options_.sumo_binary, scenario_dir_);
    // The output prefix first: it renames every output.
    std::vector<pugi::xml_node> drop;
    for (pugi::xml_node opt : options) {
      if (table_.canonical(opt.name()) != "output-prefix") continue;
      prefix_ = opt.attribute("value").as_string();
      const auto at = prefix_.find("TIME");
      if (at != std::string::npos) prefix_.replace(at, 4, timestamp());
      drop.push_back(opt);
    }
    pugi::xml_node additional_option;
    for (pugi::xml_node opt : options) {
      const std::string name = table_.canonical(opt.name());
      if (name.empty() || name == "output-prefix") continue;  // unknown: SUMO itself says so when it starts
      const std::string value = opt.attribute("value").as_string();
      const std::size_t line = line_of_offset(sc_.config, opt.offset_debug());
      if (name == "step-length" || name == "begin" || name == "end") {
        double t = 0.0;
        if (!parse_time(value, t)) throw InputError(sc_.config.string(), line, name, "not a time: '" + value + "'");
        if (name == "step-length") {
          if (!(t > 0.0)) throw InputError(sc_.config.string(), line, name, "the step length must be > 0");
          sc_.step_length_s = t;
          sc_.step_length_set = true;
        } else if (name == "begin") {
          sc_.begin_s = t;
        } else {
          sc_.end_s = t;
        }
        continue;
      }
      if (table_.is_output(name)) {
        std::vector<std::string> parts;
        for (const auto& part : split_list(value)) {
          const fs::path target = redirect(resolve(config_dir_, part), "option " + name);
          parts.push_back(target.string());
          if (name == "collision-output") sc_.collision_file = target;
          if (name == "tripinfo-output") sc_.tripinfo_file = target;
          if (name == "error-log") sc_.log_file = target;
        }
        opt.attribute("value").set_value(join_list(parts).c_str());
        continue;
      }
      if (!table_.is_input_file(name)) continue;
      std::vector<std::string> parts;
      for (const auto& part : split_list(value)) {
        const fs::path p = resolve(config_dir_, part);
        parts.push_back(p.string());
        if (name == "net-file") sc_.net_file = p;
        if (name == "route-files") sc_.route_files.push_back(p);
        if (name == "additional-files") sc_.additional_files.push_back(p);
        if ((name == "net-file" || name == "route-files" || name == "additional-files") && !fs::is_regular_file(p)) {
          throw InputError(sc_.config.string(), line, name, "names '" + part + "', which does not exist (" + p.string() + ")");
        }
      }
      opt.attribute("value").set_value(join_list(parts).c_str());
      if (name == "additional-files") additional_option = opt;
    }
    for (auto n : drop) n.parent().remove_child(n);
    if (sc_.net_file.empty()) throw InputError(sc_.config.string(), 0, "net-file", "the configuration names no network");
    std::vector<std::string> additional;
    for (std::size_t i = 0; i < sc_.additional_files.size(); ++i) additional.push_back(prepare_additional(sc_.additional_files[i], i).string());
    if (additional_option) additional_option.attribute("value").set_value(join_list(additional).c_str());
    for (const auto& f : sc_.route_files) read_types(f, "a route file of the configuration");
    for (const auto& f : sc_.additional_files) read_types(f, "an additional file of the configuration");
    read_speed_limits();
    sc_.derived = scenario_dir_ / (sc_.config.stem().string() + ".sumocfg");
    save_xml(doc, sc_.derived);
    return sc_;
  }

 private:
  UserScenarioOptions options_;
  UserScenario sc_;
  fs::path config_dir_, scenario_dir_;
  SumoOptionTable table_;
  std::string prefix_;
  std::map<fs::path, fs::path> redirected_;
  std::set<fs::path> targets_;

  fs::path redirect(const fs::path& original, const std::string& what) {
    if (auto it = redirected_.find(original); it != redirected_.end()) return it->second;
    fs::path rel = original.lexically_relative(config_dir_);
    if (rel.empty() || *rel.begin() == "..") rel = original.filename();
    rel = rel.parent_path() / (prefix_ + rel.filename().string());
    fs::path target = sc_.outputs_dir / rel;
    for (int k = 2; targets_.count(target); ++k) {
      target = sc_.outputs_dir / rel.parent_path() / (rel.stem().string() + "_" + std::to_string(k) + rel.extension().string());
    }
    std::error_code ec;
    fs::create_directories(target.parent_path(), ec);
    targets_.insert(target);
    redirected_[original] = target;
    sc_.outputs.push_back({what, original, target});
    return target;
  }

  // The additional file itself when it writes nothing (its includes included), else racer's copy
  // with the outputs moved and the includes inlined.
  fs::path prepare_additional(const fs::path& file, std::size_t index) {
    pugi::xml_document doc;
    load_with_includes(doc, file, "an additional file of the configuration", sc_.read_files);
    const fs::path dir = file.parent_path();
    bool writes = false;
    for_each_element(doc.document_element(), [&](pugi::xml_node e) {
      if (output_attribute(e.name())) writes = true;
    });
    if (!writes) return file;
    for_each_element(doc.document_element(), [&](pugi::xml_node e) {
      const char* out_attr = output_attribute(e.name());
      for (pugi::xml_attribute a : e.attributes()) {
        const std::string name = a.name(), value = a.value();
        if (value.empty()) continue;
        if (out_attr && name == out_attr) {
          const std::string id = e.attribute("id").as_string();
          a.set_value(redirect(resolve(dir, value), std::string(e.name()) + (id.empty() ? "" : " '" + id + "'") + " in " +
                                                        file.string()).string().c_str());
        } else if (!out_attr && is_input_path_attribute(name)) {
          a.set_value(resolve(dir, value).string().c_str());
        }
      }
    });
    const fs::path copy = scenario_dir_ / ("additional_" + std::to_string(index) + "_" + plain_name(file));
    save_xml(doc, copy);
    return copy;
  }

  void read_types(const fs::path& file, const std::string& what) {
    pugi::xml_document doc;
    std::vector<fs::path> read;  // (additional files were listed by prepare_additional)
    load_with_includes(doc, file, what, read);
    for (const auto& f : read) {
      if (std::find(sc_.read_files.begin(), sc_.read_files.end(), f) == sc_.read_files.end()) sc_.read_files.push_back(f);
    }
    auto add_type = [&](pugi::xml_node t, const std::string& distribution) {
      VTypeDefinition d;
      d.id = t.attribute("id").as_string();
      d.file = file;
      d.line = line_of_offset(file, t.offset_debug());
      d.distribution = distribution;
      d.speed_factor = speed_factor_mean(t.attribute("speedFactor").as_string());
      d.max_speed = t.attribute("maxSpeed").as_double(1e9);
      std::ostringstream xml;
      t.print(xml, "", pugi::format_raw);
      d.element_xml = xml.str();
      if (d.id.empty()) throw InputError(file.string(), d.line, "id", "a vType without an id");
      sc_.vtypes[d.id] = d;
      if (!distribution.empty()) sc_.distributions[distribution].push_back(d.id);
    };
    for_each_element(doc.document_element(), [&](pugi::xml_node e) {
      const std::string tag = e.name();
      if (tag == "vType" && std::string(e.parent().name()) != "vTypeDistribution") {
        add_type(e, "");
      } else if (tag == "vTypeDistribution") {
        const std::string id = e.attribute("id").as_string();
        sc_.distributions[id];  // known even while it has no members yet
        for (pugi::xml_node t : e.children("vType")) add_type(t, id);
        std::istringstream listed(e.attribute("vTypes").as_string());
        for (std::string m; listed >> m;) sc_.distributions[id].push_back(m);
      } else if (tag == "vehicle" || tag == "flow" || tag == "trip") {
        const std::string type = e.attribute("type").as_string();
        ++sc_.departing[type.empty() ? "DEFAULT_VEHTYPE" : type];
      }
    });
  }

  void read_speed_limits() {
    pugi::xml_document doc;  // (a gzipped net too: load_xml reads what SUMO reads)
    load_xml(doc, sc_.net_file, "the network of the configuration");
    sc_.read_files.push_back(sc_.net_file);
    for (pugi::xml_node e : doc.document_element().children("edge")) {
      if (std::string(e.attribute("function").as_string()) == "internal") continue;
      for (pugi::xml_node l : e.children("lane")) {
        const double v = l.attribute("speed").as_double();
        if (v > sc_.max_speed_limit_mps) {
          sc_.max_speed_limit_mps = v;
          sc_.fastest_edge = e.attribute("id").as_string();
        }
      }
    }
    // The net's signal programs (an additional file may give a light another program, never a
    // light the net does not have).
    for ([[maybe_unused]] pugi::xml_node t : doc.document_element().children("tlLogic")) ++sc_.traffic_lights;
  }
};

}  // namespace

bool is_sumo_default_type(const std::string& id) {
  return id == "DEFAULT_VEHTYPE" || id == "DEFAULT_PEDTYPE" || id == "DEFAULT_BIKETYPE" || id == "DEFAULT_CONTAINERTYPE" ||
         id == "DEFAULT_TAXITYPE" || id == "DEFAULT_RAILTYPE";
}

bool is_valid_sumo_id(const std::string& id) { return !id.empty() && id.find_first_of(" \t\n\r|\\'\";,<>&") == std::string::npos; }

std::string SumoOptionTable::canonical(const std::string& name) const {
  const auto it = synonyms.find(name);
  return it == synonyms.end() ? "" : it->second;
}

bool SumoOptionTable::is_output(const std::string& name) const {
  const auto it = options.find(name);
  if (it == options.end()) return false;
  // Files SUMO writes without a FILE type of their own.
  if (name == "device.ssm.file" || name == "device.toc.file") return true;
  if (it->second.type.find("FILE") == std::string::npos || name.find("input") != std::string::npos) return false;
  auto ends_with = [&](const std::string& suffix) {
    return name.size() >= suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0;
  };
  return it->second.topic == "output" || it->second.topic == "report" || ends_with("-output") || ends_with(".output") ||
         name == "save-configuration" || name == "save-template" || name == "save-schema";
}

bool SumoOptionTable::is_input_file(const std::string& name) const {
  const auto it = options.find(name);
  return it != options.end() && it->second.type.find("FILE") != std::string::npos && !is_output(name) &&
         name != "configuration-file";
}

SumoOptionTable sumo_option_table(const std::string& sumo_binary, const std::filesystem::path& work_dir) {
  const fs::path file = work_dir / "sumo_options.xml";
  // sumo-gui has the same options plus its own; the table is read from the binary racer will run.
  run_tool({sumo_binary, "--save-template", file.string()}, work_dir / "sumo_options.log", std::chrono::seconds(30),
           "sumo (asked for its option list)");
  pugi::xml_document doc;
  load_xml(doc, file, "SUMO's option template");
  SumoOptionTable t;
  for (pugi::xml_node section : doc.document_element().children()) {
    for (pugi::xml_node o : section.children()) {
      if (o.type() != pugi::node_element) continue;
      t.options[o.name()] = {section.name(), o.attribute("type").as_string()};
      t.synonyms[o.name()] = o.name();
      std::istringstream syn(o.attribute("synonymes").as_string());
      for (std::string s; syn >> s;) t.synonyms[s] = o.name();
    }
  }
  if (t.options.empty()) throw InputError(file.string(), 0, "", "SUMO's option template lists no options");
  return t;
}

bool UserScenario::defines(const std::string& type) const {
  return vtypes.count(type) || distributions.count(type) || is_sumo_default_type(type);
}

std::vector<std::string> UserScenario::member_types(const std::string& type) const {
  const auto it = distributions.find(type);
  if (it == distributions.end()) return {type};
  return it->second;
}

std::string UserScenario::defined_types_text() const {
  std::string out;
  for (const auto& [id, d] : vtypes) out += (out.empty() ? "" : ", ") + id + (d.distribution.empty() ? "" : " (in " + d.distribution + ")");
  for (const auto& [id, members] : distributions) {
    if (vtypes.count(id)) continue;
    out += (out.empty() ? "" : ", ") + id + " (distribution)";
  }
  if (!distributions.count("DEFAULT_VEHTYPE") && !vtypes.count("DEFAULT_VEHTYPE")) {
    out += (out.empty() ? "" : ", ") + std::string("DEFAULT_VEHTYPE (SUMO's default)");
  }
  return out;
}

void add_additional_file(const UserScenario& sc, const std::filesystem::path& file) {
  pugi::xml_document doc;
  load_xml(doc, sc.derived, "racer's derived configuration");
  pugi::xml_node root = doc.document_element(), option;
  for (pugi::xml_node o : option_nodes(root)) {
    const std::string name = o.name();
    if (name == "additional-files" || name == "additional" || name == "a") option = o;
  }
  if (!option) {
    pugi::xml_node input = root.child("input");
    if (!input) input = root.prepend_child("input");
    option = input.append_child("additional-files");
    option.append_attribute("value");
  }
  std::vector<std::string> parts = split_list(option.attribute("value").as_string());
  parts.push_back(fs::absolute(file).string());
  option.attribute("value").set_value(join_list(parts).c_str());
  save_xml(doc, sc.derived);
}

UserScenario read_user_scenario(const std::filesystem::path& sumocfg, const UserScenarioOptions& options) {
  ensure_sumo_home();
  return Preparer(sumocfg, options).run();
}

}  // namespace racer::sumo
