// racer-train compare: the paper's comparison table for one car's data (one run, or several runs
// with either split protocol of data/dataset.h). The comparison itself is compare_run.h's; this
// file is its command line: options, Ctrl-C, and what is printed.
#include <iostream>
#include <memory>
#include <string>

#include <unistd.h>

#include "cli/cli_common.h"
#include "cli/compare_run.h"
#include "cli/subcommand.h"

namespace racer::cli {
namespace {

int run_compare_cli(const CompareOptions& o) {
  arm_interrupt();
  CompareOutcome out;
  try {
    out = run_comparison(o);
  } catch (...) {
    disarm_interrupt();
    throw;
  }
  disarm_interrupt();
  if (out.interrupted) {
    if (out.during_training) {
      std::cerr << "racer-train: compare interrupted during " << out.interrupted_in << "; its checkpoint and the "
                << "finished models are kept in " << o.out_dir << "/models\n  continue with the same command (without "
                << "--force)\n";
    } else {
      std::cerr << "racer-train: compare interrupted after " << out.interrupted_in << "; continue with the same command\n";
    }
    return 130;
  }
  std::cout << out.markdown;
  if (o.output.json_path == "-") std::cout << out.doc.dump(1) << "\n";
  return 0;
}

const Subcommand kCompare{
    "compare",
    "Calibrate OVRV and train NN/PINN/RACER/... over several seeds on one car's runs; the paper's table",
    [](CLI::App& app) {
      auto o = std::make_shared<CompareOptions>();
      add_data_options(app, o->data);
      add_validation_option(app, o->data);
      app.add_option("--out", o->out_dir,
                     "Output folder: compare.md, compare.json, models/, traces/, rdc/ (see below)")
          ->required();
      app.add_option("--seeds", o->seeds, "Seeds of the learned models, comma separated")->capture_default_str();
      app.add_option("--models", o->models,
                     "Models to compare, comma separated, from ovrv,acc,nn,pinn,racer,racer-past,racer-m,racer-mi,\n"
                     "racer-s,racer-phys (acc: the car's ACC law, models/acc.h; every learned model is driven\n"
                     "blended with it where its training data ends)")
          ->capture_default_str();
      app.add_option("--ovrv-objective", o->ovrv_objective,
                     "OVRV calibration objective: accel (the paper's), trajectory, or both (one row each)")
          ->check(CLI::IsMember({"accel", "trajectory", "both"}))
          ->capture_default_str();
      app.add_option("--layers", o->arch.layers, "Stacked LSTM layers")->capture_default_str();
      app.add_option("--hidden", o->arch.hidden, "LSTM hidden size")->capture_default_str();
      app.add_option("--seq", o->arch.seq_len, "History window length in steps")->capture_default_str();
      app.add_option("--dense", o->arch.dense, "Width of the sequence and X_phy dense branches")->capture_default_str();
      app.add_option("--merge", o->arch.merge, "Width of the merge layer")->capture_default_str();
      app.add_option("--epochs", o->train.max_epochs, "Maximum epochs")->capture_default_str();
      app.add_option("--patience", o->train.patience, "Early stopping patience (epochs)")->capture_default_str();
      app.add_option("--batch", o->train.batch, "Mini-batch size")->capture_default_str();
      app.add_option("--lr", o->train.adam.lr, "Adam learning rate")->capture_default_str();
      app.add_option("--threads", o->train.threads, "Training threads per batch")->capture_default_str();
      add_rollout_options(app, o->train.rollout);
      add_stream_options(app, o->train.stream);
      app.add_option("--physics", o->physics,
                     "pinn, racer-phys: the law they are built on, acc (the car's ACC law) or ovrv (the paper's)\n"
                     "(train's --physics)")
          ->check(CLI::IsMember({"acc", "ovrv"}))
          ->capture_default_str();
      app.add_option("--correction-bound", o->correction_bound,
                     "racer-phys: the largest correction of the physics, m/s^2 (train's --correction-bound)")
          ->check(CLI::PositiveNumber)
          ->capture_default_str();
      app.add_option("--equilibrium-weight", o->equilibrium_weight,
                     "racer-phys: weight of its correction's anchor at the physics' equilibrium (train's\n"
                     "--equilibrium-weight)")
          ->check(CLI::NonNegativeNumber)
          ->capture_default_str();
      app.add_option("--certify-budget", o->certify_budget_s,
                     "Seconds of 'certify' per model over the default box, any history (0 = skip)")
          ->check(CLI::NonNegativeNumber)
          ->capture_default_str();
      app.add_option("--progress-every", o->progress_every,
                     "When stderr is not a terminal: print the progress line every N epochs")
          ->capture_default_str();
      app.add_option("--json", o->output.json_path, "Also write compare.json's content to this file ('-' = stdout)");
      app.add_flag("--force", o->output.force,
                   "Retrain and recalibrate everything and replace every output in the folder");
      app.footer(
          "Runs: ovrv_accel / ovrv_trajectory and acc_trajectory (Ceres, on the train rows) and <model>_seed<k> for each\n"
          "learned model and seed; each is judged on the test rows of every file as 'evaluate' does\n"
          "(per test file and pooled), plus its RDC violation rates at the test windows. Several\n"
          "runs and --test-files: as for train (docs/guide.md, 'Several runs per car').\n"
          "Files in --out: models/<run>.json (model files; nets keep their loss history in meta),\n"
          "traces/<run>.csv (closed-loop trace; traces/<run>__<file>.csv per test file when there are\n"
          "several), rdc/<run>.csv (per-point derivatives, for plots),\n"
          "compare.md (the table, also printed) and compare.json.\n"
          "Resuming: a model file that already exists is reused, not retrained, when it matches the data\n"
          "and settings (a mismatch is an error, never silently replaced); an interrupted training\n"
          "(Ctrl-C) continues from its checkpoint. So a stopped compare continues with the same command.\n"
          "Overwriting: without --force, compare.md/compare.json are only replaced by a run of the same\n"
          "data and settings that keeps every run they list (adding seeds or models is fine); traces/\n"
          "and rdc/ are regenerated from the model files each time. --force redoes everything.\n"
          "Plots: scripts/plot_compare.py DIR.");
      return std::function<int()>([o] {
        o->log_is_tty = isatty(STDERR_FILENO) == 1;
        return run_compare_cli(*o);
      });
    },
    /*order=*/50};

}  // namespace
}  // namespace racer::cli
