#pragma once
// The engine of `racer-train compare` (compare_run.cpp), apart from its command line
// (cmd_compare.cpp), so that `racer-train catalog` runs the same comparison once per car: OVRV and
// the ACC law calibrated (Ceres) and each learned kind trained once per seed, all on the same train
// rows, every model judged the same way on the test rows of every file and certified. The folder it
// writes (compare.md, compare.json, models/, traces/, rdc/) and its reuse of finished model files
// are the same whoever calls it.
#include <cstdint>
#include <iostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli/cli_common.h"
#include "data/dataset.h"
#include "models/net_spec.h"
#include "train/train_run.h"
#include "train/trainer.h"

namespace racer::cli {

struct CompareOptions {
  DataOptions data;
  OutputOptions output;
  std::string out_dir;
  std::string seeds = "0,1,2";
  std::string models = "ovrv,acc,nn,pinn,racer,racer-past,racer-m,racer-mi,racer-s,racer-phys";
  std::string ovrv_objective = "both";
  NetSpec arch;
  TrainConfig train;
  int progress_every = 10;
  // certify (certify/certify.h) every model over the default box and any history, this long each
  // (0 = skip).
  double certify_budget_s = 10;
  std::string physics = TrainRunOptions{}.physics;                // PINN's and racer-phys's law
  double correction_bound = TrainRunOptions{}.correction_bound;  // racer-phys's B
  double equilibrium_weight = TrainRunOptions{}.equilibrium_weight;  // racer-phys's anchor
  // Where the progress of the comparison and of every training goes, and whether it is a terminal
  // (the training's progress line is then rewritten in place). The catalog gives each car its log.
  std::ostream* log = &std::cerr;
  bool log_is_tty = false;
};

// The seeds of "0,1,2" and the models of "ovrv,acc,racer-s" (InputError naming --seeds or --models
// for a malformed, repeated or unknown entry).
std::vector<std::uint64_t> parse_seeds(const std::string& text);
std::vector<std::string> parse_models(const std::string& text);

// The network sizes as compare.json and a catalogue's plan record them.
nlohmann::json arch_json(const NetSpec& arch);

// What a compare folder's results depend on, apart from the lists of models and seeds: compare.json
// records it, and compare.* are rewritten without --force only when it matches.
nlohmann::json compare_identity(const Runs& runs, const CompareOptions& o);
// Whether a compare.json (old_doc) is of the comparison with this identity: equal, or equal but for
// the stream settings that adding racer-s to a folder without it brings in.
bool same_comparison(const nlohmann::json& old_doc, const nlohmann::json& identity);

struct CompareOutcome {
  bool interrupted = false;      // Ctrl-C (interrupt_requested): finished models and the checkpoint are kept
  std::string interrupted_in;    // the run under way, for the message
  bool during_training = false;  // interrupted inside a training (its checkpoint was saved)
  nlohmann::json doc;            // compare.json's content (when not interrupted)
  std::string markdown;          // compare.md's
};

// Runs the comparison of o.data into o.out_dir and writes compare.md and compare.json there (also
// o.output.json_path's copy, not "-": the caller prints). Polls interrupt_requested() but never arms
// it: the caller does. Throws InputError for bad settings or a folder that holds another comparison.
CompareOutcome run_comparison(const CompareOptions& o);

}  // namespace racer::cli
