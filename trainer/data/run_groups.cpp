#include "data/run_groups.h"

#include <algorithm>
#include <cctype>
#include <map>
#include <string_view>

#include "common/atomic_file.h"
#include "common/error.h"
#include "common/text.h"
#include "data/csv_table.h"

namespace racer {
namespace fs = std::filesystem;

GroupRule parse_group_rule(const std::string& text) {
  if (text == "openacc") return GroupRule::kOpenAcc;
  if (text == "index") return GroupRule::kIndex;
  if (text == "folder") return GroupRule::kFolder;
  throw InputError("", 0, "--group", "unknown rule '" + text + "' (choose from openacc, index, folder)");
}

const char* to_string(GroupRule rule) {
  switch (rule) {
    case GroupRule::kOpenAcc: return "openacc";
    case GroupRule::kIndex: return "index";
    case GroupRule::kFolder: return "folder";
  }
  return "?";
}

std::string RunFileKey::id() const { return setting.empty() ? car : car + "_" + setting; }

namespace {

bool digits(std::string_view t) {
  return !t.empty() && std::all_of(t.begin(), t.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)) != 0; });
}
bool alnum(std::string_view t) {
  return !t.empty() && std::all_of(t.begin(), t.end(), [](char c) { return std::isalnum(static_cast<unsigned char>(c)) != 0; });
}
// "p12" with prefix "p": the prefix, then digits.
bool numbered(std::string_view t, std::string_view prefix) {
  return t.size() > prefix.size() && t.substr(0, prefix.size()) == prefix && digits(t.substr(prefix.size()));
}

}  // namespace

// Parsed by hand, not with std::regex: the names are a few '_'-separated tokens, and GCC 12's
// <regex> trips -Werror=maybe-uninitialized in the sanitizer build.
RunFileKey openacc_key(const fs::path& file) {
  const std::string name = file.filename().string();
  std::vector<std::string> tok;
  const std::string_view ext = ".csv";
  if (name.size() > ext.size() && std::string_view(name).substr(name.size() - ext.size()) == ext) {
    tok = split(std::string_view(name).substr(0, name.size() - ext.size()), '_');
  }
  // ZalaZone: (dyn|hdl)_pNN_(S|L)_posK_MAKE_MODEL[_segK].csv
  if (tok.size() >= 5 && (tok[0] == "dyn" || tok[0] == "hdl") && numbered(tok[1], "p") && (tok[2] == "S" || tok[2] == "L") &&
      numbered(tok[3], "pos")) {
    std::size_t end = tok.size();
    if (end > 5 && numbered(tok[end - 1], "seg")) --end;  // a later piece of the same run
    std::string make;
    bool ok = true;
    for (std::size_t i = 4; i < end; ++i) {
      ok = ok && alnum(tok[i]);
      make += (make.empty() ? "" : "_") + tok[i];
    }
    if (ok) return {make, tok[2], tok[0] + "_" + tok[1]};
  }
  // AstaZero: asta_pN_posK_carC.csv
  if (tok.size() == 4 && tok[0] == "asta" && numbered(tok[1], "p") && numbered(tok[2], "pos") && numbered(tok[3], "car")) {
    return {"asta_" + tok[3], "", tok[0] + "_" + tok[1]};
  }
  throw InputError(file.string(), 0, "",
                   "--group openacc: not an OpenACC file name (dyn_p01_S_pos2_BMW_I3.csv, hdl_p02_L_pos3_AUDI_A4_seg2.csv "
                   "or asta_p7_pos3_car3.csv); use --group index or --group folder for other data");
}

RunFileKey folder_key(const fs::path& file) {
  const fs::path abs = fs::absolute(file).lexically_normal();
  const std::string car = abs.parent_path().filename().string();
  if (car.empty()) throw InputError(file.string(), 0, "", "--group folder: the file has no parent folder to name its car");
  return {car, "", abs.stem().string()};
}

bool natural_less(const std::string& a, const std::string& b) {
  std::size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    const bool da = std::isdigit(static_cast<unsigned char>(a[i])) != 0;
    const bool db = std::isdigit(static_cast<unsigned char>(b[j])) != 0;
    if (da && db) {
      std::size_t ie = i, je = j;
      while (ie < a.size() && std::isdigit(static_cast<unsigned char>(a[ie]))) ++ie;
      while (je < b.size() && std::isdigit(static_cast<unsigned char>(b[je]))) ++je;
      // Compare as numbers without overflow: strip leading zeros, then the longer is larger.
      std::size_t ia = i, jb = j;
      while (ia + 1 < ie && a[ia] == '0') ++ia;
      while (jb + 1 < je && b[jb] == '0') ++jb;
      const std::string_view na(a.data() + ia, ie - ia), nb(b.data() + jb, je - jb);
      if (na.size() != nb.size()) return na.size() < nb.size();
      if (na != nb) return na < nb;
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  if ((a.size() - i) != (b.size() - j)) return (a.size() - i) < (b.size() - j);
  return a < b;  // equal up to leading zeros: any fixed order
}

namespace {

// The index rule's keys, by the file's path relative to the index's folder.
std::map<std::string, RunFileKey> read_index(const fs::path& index) {
  const std::string text = read_file(index);
  const CsvTable t(text, index.string());
  if (t.rows() == 0) throw InputError(index.string(), 0, "", "the index is empty");
  std::map<std::string, std::size_t> col;
  for (std::size_t c = 0; c < t.width(0); ++c) col[std::string(t.field(0, c))] = c;
  for (const char* need : {"file", "follower", "setting", "run"}) {
    if (!col.count(need)) throw InputError(index.string(), t.line(0), need, "the index has no such column");
  }
  std::map<std::string, RunFileKey> keys;
  for (std::size_t r = 1; r < t.rows(); ++r) {
    if (t.width(r) != t.width(0)) {
      throw InputError(index.string(), t.line(r), "", "has " + std::to_string(t.width(r)) + " fields, the header " +
                                                          std::to_string(t.width(0)));
    }
    const std::string file(t.field(r, col["file"]));
    RunFileKey k{std::string(t.field(r, col["follower"])), std::string(t.field(r, col["setting"])),
                 std::string(t.field(r, col["run"]))};
    if (file.empty() || k.car.empty() || k.run.empty()) {
      throw InputError(index.string(), t.line(r), file.empty() ? "file" : k.car.empty() ? "follower" : "run", "is empty");
    }
    if (!keys.emplace(fs::path(file).lexically_normal().string(), std::move(k)).second) {
      throw InputError(index.string(), t.line(r), "file", "'" + file + "' is listed twice");
    }
  }
  return keys;
}

}  // namespace

void assign_holdout(RunGroup& g) {
  const std::size_t n = g.runs.size();
  const std::size_t n_test = n >= 10 ? 2 : 1;
  const std::size_t rest = n - std::min(n, n_test);
  const std::size_t n_val = rest >= 3 ? 1 : 0;
  g.train.clear();
  g.validation.clear();
  g.test.clear();
  g.train_runs.clear();
  g.validation_runs.clear();
  g.test_runs.clear();
  for (std::size_t i = 0; i < n; ++i) {
    const bool test = i + n_test >= n;
    const bool val = !test && i + n_test + n_val >= n;
    auto& files = test ? g.test : val ? g.validation : g.train;
    auto& runs = test ? g.test_runs : val ? g.validation_runs : g.train_runs;
    runs.push_back(g.runs[i]);
    files.insert(files.end(), g.run_files[i].begin(), g.run_files[i].end());
  }
}

namespace {

// A car's id names its folder (groups/<id>), an --only entry (comma separated) and, in a fleet, a
// SUMO vType: letters, digits, '_', '-' and '.', and not "." or "..".
void check_id(const std::string& id, const std::string& file) {
  const bool chars = !id.empty() && std::all_of(id.begin(), id.end(), [](char ch) {
    return std::isalnum(static_cast<unsigned char>(ch)) != 0 || ch == '_' || ch == '-' || ch == '.';
  });
  if (!chars || id == "." || id == "..") {
    throw InputError(file, 0, "", "the car id '" + id + "' (from the car and setting) may hold only letters, digits, '_', '-' and '.'");
  }
}

}  // namespace

Grouping group_runs(const std::vector<std::string>& files, const GroupingOptions& o) {
  std::map<std::string, RunFileKey> index;
  fs::path index_dir;
  if (o.rule == GroupRule::kIndex) {
    if (o.index.empty()) throw InputError("", 0, "--index", "--group index needs the index.csv (--index FILE)");
    index = read_index(o.index);
    index_dir = fs::absolute(o.index).parent_path().lexically_normal();
  }
  // id -> run -> files
  std::map<std::string, RunFileKey> group_key;
  std::map<std::string, std::string> folder_of;  // the folder rule: id -> its folder
  std::map<std::string, std::map<std::string, std::vector<std::string>>> by_group;
  for (const std::string& f : files) {
    RunFileKey k;
    if (o.rule == GroupRule::kOpenAcc) {
      k = openacc_key(f);
    } else if (o.rule == GroupRule::kFolder) {
      k = folder_key(f);
    } else {
      const std::string rel = fs::absolute(f).lexically_normal().lexically_relative(index_dir).string();
      const auto it = index.find(rel);
      if (it == index.end()) {
        throw InputError(f, 0, "", "--group index: " + o.index.string() + " lists no file '" + rel + "'");
      }
      k = it->second;
    }
    const std::string id = k.id();
    check_id(id, f);
    if (o.rule == GroupRule::kFolder) {
      // Two folders of the same name elsewhere would silently make one car.
      const std::string parent = fs::absolute(f).lexically_normal().parent_path().string();
      const auto [it, fresh] = folder_of.emplace(id, parent);
      if (!fresh && it->second != parent) {
        throw InputError(f, 0, "", "--group folder: the car '" + id + "' is also the folder " + it->second +
                                       "; rename one of the folders");
      }
    }
    group_key.emplace(id, k);
    by_group[id][k.run].push_back(f);
  }
  Grouping out;
  for (auto& [id, runs] : by_group) {
    if (runs.size() < std::max<std::size_t>(o.min_runs, 2)) {
      out.left_out.push_back(id + ": " + std::to_string(runs.size()) + " run(s)");
      continue;
    }
    RunGroup g;
    g.id = id;
    g.car = group_key[id].car;
    g.setting = group_key[id].setting;
    for (const auto& [run, fs_of_run] : runs) g.runs.push_back(run);
    std::sort(g.runs.begin(), g.runs.end(), natural_less);
    for (const std::string& run : g.runs) {
      std::vector<std::string> v = runs[run];
      std::sort(v.begin(), v.end(), natural_less);
      g.run_files.push_back(std::move(v));
    }
    assign_holdout(g);
    out.groups.push_back(std::move(g));
  }
  return out;
}

}  // namespace racer
