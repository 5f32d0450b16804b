#pragma once
// Which runs belong to which car, and which of a car's runs are held out: the grouping and hold-out
// rules of `racer-train catalog`, kept apart from it so they are tested on file names alone.
//
// A group is one car at one gap setting; a run is one drive of it (a run's pieces, OpenACC's
// `_segK` files, stay together). Three rules name them:
//   openacc  from OpenACC's file names (data/real/README): ZalaZone `dyn_p01_S_pos2_BMW_I3.csv`
//            is car BMW_I3, setting S, run dyn_p01 (`_seg2` etc. join their run); AstaZero
//            `asta_p7_pos3_car3.csv` is car asta_car3, no setting, run asta_p7. Any other name is
//            an error naming the file.
//   index    from an index.csv with the columns file, follower, setting and run (OpenACC's
//            data/real/index.csv): group (follower, setting), run `run`; files are matched by
//            their path relative to the index's folder. A file the index lacks is an error.
//   folder   the user's own data: the parent folder is the car, the file (its stem) the run.
//
// The hold-out rule, fixed before any catalogue result was seen and the same as the ACC-law and
// learned-car studies' (scripts/acc_law_study.sh): a group's runs are put in natural order (names
// compared with their numbers as numbers: dyn_p2 < dyn_p10 < hdl_p1; asta_p7 < asta_p8). The last
// run is the test run, the last two when the group has 10 or more. Of the rest, the last is the
// validation run when at least 3 remain (model selection then never sees a row it trained on, nor
// a test row); with fewer, the validation rows are the last 10 % of every training run (train's
// default). Every other run trains.
#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

namespace racer {

enum class GroupRule { kOpenAcc, kIndex, kFolder };
GroupRule parse_group_rule(const std::string& text);  // InputError naming --group
const char* to_string(GroupRule rule);

// One file's place: its group's car and setting, and its run.
struct RunFileKey {
  std::string car, setting, run;
  std::string id() const;  // car, or car_setting: the group's id (file and folder names)
};

// The key of one file by the openacc or folder rule (InputError naming the file if it does not fit).
RunFileKey openacc_key(const std::filesystem::path& file);
RunFileKey folder_key(const std::filesystem::path& file);

// "dyn_p2" < "dyn_p10": digit runs compared as numbers, the rest as text.
bool natural_less(const std::string& a, const std::string& b);

struct RunGroup {
  std::string id, car, setting;
  std::vector<std::string> runs;  // natural order
  std::vector<std::vector<std::string>> run_files;  // per run, its files (sorted)
  std::vector<std::string> train, validation, test;  // files, by the hold-out rule
  std::vector<std::string> train_runs, validation_runs, test_runs;
};

struct GroupingOptions {
  GroupRule rule = GroupRule::kOpenAcc;
  std::filesystem::path index;  // the index rule's index.csv
  std::size_t min_runs = 2;     // groups with fewer runs are left out (never fewer than 2: a test and a training run)
};

struct Grouping {
  std::vector<RunGroup> groups;        // by id
  std::vector<std::string> left_out;   // "ID: N run(s)" of the groups with fewer than min_runs runs
};

// Groups `files` (each listed once) and applies the hold-out rule. InputError naming the file for
// a name or index entry that does not fit.
Grouping group_runs(const std::vector<std::string>& files, const GroupingOptions& options);

// The hold-out rule on one group whose runs and run_files are set.
void assign_holdout(RunGroup& group);

}  // namespace racer
