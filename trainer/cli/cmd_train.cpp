// racer-train train: learn one of the network kinds (NN, PINN, RACER, ..., racer-s, racer-phys) from one
// or several runs of a car.
#include <csignal>
#include <iostream>
#include <memory>
#include <sstream>

#include <unistd.h>
#ifdef __GLIBC__
#include <malloc.h>
#endif

#include "cli/cli_common.h"
#include "cli/subcommand.h"
#include "common/error.h"
#include "data/readers.h"
#include "train/checkpoint.h"
#include "train/train_run.h"

namespace racer::cli {
namespace {

struct TrainOptions {
  DataOptions data;
  OutputOptions output;
  TrainRunOptions run;
  std::string out;
  std::string lambda = "1,1,1";
  std::string derivative = "phy";
  std::string precision = "float";
  int progress_every = 10;
  // Which loss options were given on the command line (not left at their defaults): an option the
  // chosen model does not use is refused rather than silently ignored.
  bool given_alpha = false, given_lambda = false, given_derivative = false, given_bound = false, given_stream = false,
       given_equilibrium = false, given_physics = false;
};

// The loss options each model reads (train_run.cpp): --alpha only PINN; --lambda the RACER family;
// --rdc-derivative only RACER (racer-past is fixed to phy = total, racer-m to window).
void check_loss_options(const TrainOptions& o) {
  const std::string& m = o.run.model;
  if (o.given_alpha && m != "pinn") {
    throw InputError("", 0, "--alpha", "applies to --model pinn only (its blend of data and physics), not to " + m);
  }
  if (o.given_physics && m != "pinn" && m != "racer-phys") {
    throw InputError("", 0, "--physics", "applies to --model pinn and racer-phys only (the law they are built on), not to " + m);
  }
  const bool racer_family = m == "racer" || m == "racer-past" || m == "racer-m" || m == "racer-s";
  if (o.given_lambda && !racer_family) {
    throw InputError("", 0, "--lambda",
                     "applies to racer, racer-past, racer-m and racer-s only, not to " + m +
                         (m == "racer-mi" || m == "racer-phys"
                              ? " (rational by construction for every persistent change of state; it trains on the "
                                "data loss alone)"
                              : ""));
  }
  if (o.given_stream && m != "racer-s") {
    throw InputError("", 0, "--stream-steps", "and --stream-batch apply to --model racer-s only (the streaming network), not to " + m);
  }
  if (o.given_derivative && m != "racer") {
    throw InputError("", 0, "--rdc-derivative",
                     "applies to --model racer only (racer-past penalises phy = total, racer-m and racer-s the whole "
                     "window), not to " + m);
  }
  if (o.given_bound && m != "racer-phys") {
    throw InputError("", 0, "--correction-bound", "applies to --model racer-phys only (the bound of its correction), not to " + m);
  }
  if (o.given_equilibrium && m != "racer-phys") {
    throw InputError("", 0, "--equilibrium-weight",
                     "applies to --model racer-phys only (its correction's anchor at the physics' equilibrium), not to " + m);
  }
}

std::array<double, 3> parse_lambda(const std::string& text) {
  std::array<double, 3> l{};
  std::istringstream in(text);
  std::string part;
  int i = 0;
  while (std::getline(in, part, ',')) {
    if (i >= 3) break;
    try {
      std::size_t used = 0;
      l[static_cast<std::size_t>(i)] = std::stod(part, &used);
      if (used != part.size()) throw std::invalid_argument(part);
    } catch (const std::exception&) {
      throw InputError("", 0, "--lambda", "'" + text + "' is not three numbers like 1,1,1");
    }
    ++i;
  }
  if (i != 3 || in.rdbuf()->in_avail() > 0) {
    throw InputError("", 0, "--lambda", "'" + text + "' is not three numbers like 1,1,1 (v, s, r penalty weights)");
  }
  return l;
}

// Eigen's matrix products allocate their packing workspace (some hundred KB) on every call, and
// the tapes' matrices change size between the train, last and validation batches. glibc's defaults
// hand such blocks back to the kernel on free (heap trim above 128 KB free, mmap for big blocks),
// so every training step page-faulted the same memory back in, a large share of an epoch under
// perf (bench_net_loss prints a step's time, with or without this). Keep freed memory in the
// process instead; the peak RSS is the same, it is merely not given back.
void keep_freed_memory() {
#ifdef __GLIBC__
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
#endif
}

int run_train(TrainOptions& o) {
  keep_freed_memory();
  if (o.derivative != "phy" && o.derivative != "total" && o.derivative != "window") {
    throw InputError("", 0, "--rdc-derivative", "must be 'phy', 'total' or 'window', not '" + o.derivative + "'");
  }
  if (o.precision != "float" && o.precision != "double") {
    throw InputError("", 0, "--precision", "must be 'float' or 'double', not '" + o.precision + "'");
  }
  check_loss_options(o);
  TrainRunOptions& r = o.run;
  r.train.loss.precision = o.precision == "float" ? Precision::kFloat : Precision::kDouble;
  r.train.loss.lambda = parse_lambda(o.lambda);
  r.train.loss.derivative = o.derivative == "phy"     ? RdcDerivative::kPhy
                            : o.derivative == "total" ? RdcDerivative::kTotal
                                                      : RdcDerivative::kWindow;
  r.accel_interval_s = o.data.accel_interval_s;
  r.out = o.out;
  r.force = o.output.force;
  r.log = &std::cerr;
  r.tty = isatty(STDERR_FILENO) == 1;
  r.progress_every = o.progress_every;
  const Runs runs = load_runs(o.data);
  arm_interrupt();
  r.should_stop = [] { return interrupt_requested(); };
  const TrainRunResult res = run_training(runs, r);
  disarm_interrupt();
  if (res.reason == StopReason::kInterrupted) {
    std::cerr << "racer-train: interrupted after epoch " << res.state.epochs_done << " (batch "
              << res.state.batches_done << " of the next); checkpoint saved to " << res.written.string()
              << "\n  continue with the same command plus --resume\n";
    return 130;  // the shell's convention for "terminated by SIGINT"
  }
  const auto& m = res.meta;
  const auto& rdc = m["metrics"]["rdc_test"];
  std::cout << "trained " << r.model << ": " << m["training"]["epochs"].get<int>() << " epochs ("
            << to_string(res.reason) << "), best epoch " << m["training"]["best_epoch"].get<int>() << ", "
            << fmt(m["training"]["s_per_epoch"].get<double>(), 3) << " s/epoch over "
            << m["training"]["windows"]["train"].get<std::size_t>() << " train windows, peak memory "
            << fmt(m["training"]["peak_rss_mb"].get<double>(), 0) << " MB\n"
            << "  test one-step accel RMSE " << fmt(m["metrics"]["onestep_accel_rmse_test"].get<double>(), 4)
            << " m/s^2\n"
            << "  RDC violations at test points (% dv>0 / ds<0 / dr<0):\n";
  for (const char* how : {"phy", "total", "window"}) {
    std::cout << "    " << how << ": " << fmt(rdc[how]["viol_dv_pct"].get<double>(), 1) << " / "
              << fmt(rdc[how]["viol_ds_pct"].get<double>(), 1) << " / "
              << fmt(rdc[how]["viol_dr_pct"].get<double>(), 1) << "\n";
  }
  std::cout << "  model written to " << res.written.string() << "\n";
  emit_json(o.output, m);
  return 0;
}

const Subcommand kTrain{
    "train", "Train an NN, PINN or RACER network (LSTM + dense) on one or several runs of a car",
    [](CLI::App& app) {
      auto o = std::make_shared<TrainOptions>();
      add_data_options(app, o->data);
      add_validation_option(app, o->data);
      app.add_option("--model", o->run.model,
                     "nn (MSE), pinn (0.7 MSE + 0.3 MSE to the car's calibrated ACC law, see --physics),\n"
                     "racer (MSE + rationality\n"
                     "penalties on da/dX_phy), racer-past (RACER whose LSTM sees only past states, so the\n"
                     "penalised derivative is the total one), racer-m (past-only and monotone by\n"
                     "construction: da/dv <= 0, da/ds >= 0, da/dr >= 0 for any history and weights;\n"
                     "its penalties go on the whole-window derivative), racer-mi (monotone X_phy path, and an\n"
                     "LSTM that reads the changes of state instead of the states: rational for every\n"
                     "persistent change of state, by construction; data loss only, no --lambda), racer-s\n"
                     "(racer-m's network streaming: its LSTM state is carried from step to step, one LSTM\n"
                     "step per simulation step instead of a whole window; trained on teacher-forced streams,\n"
                     "see --stream-steps, with racer-m's whole-window penalties), racer-phys (a monotone\n"
                     "network reading the changes between past rows, as a correction of at most\n"
                     "--correction-bound to the car's ACC law calibrated on the same train rows (trajectory\n"
                     "objective), faded out by the blend with the distance to the training support: rational in\n"
                     "the current state and every persistent change by construction, physics where the data\n"
                     "ends; data loss only)")
          ->required()
          ->check(CLI::IsMember(trainable_kinds()));
      app.add_option("--out", o->out, "Model file to write (JSON); refused if it exists unless --force")->required();
      app.add_option("--layers", o->run.arch.layers, "Stacked LSTM layers")->capture_default_str();
      app.add_option("--hidden", o->run.arch.hidden, "LSTM hidden size")->capture_default_str();
      app.add_option("--seq", o->run.arch.seq_len, "History window length in steps")->capture_default_str();
      app.add_option("--dense", o->run.arch.dense, "Width of the sequence and X_phy dense branches")
          ->capture_default_str();
      app.add_option("--merge", o->run.arch.merge, "Width of the merge layer")->capture_default_str();
      app.add_option("--epochs", o->run.train.max_epochs, "Maximum epochs")->capture_default_str();
      app.add_option("--patience", o->run.train.patience,
                     "Early stopping: epochs without a better selection score (see --select) before stopping")
          ->capture_default_str();
      app.add_option("--batch", o->run.train.batch, "Mini-batch size")->capture_default_str();
      app.add_option("--lr", o->run.train.adam.lr, "Adam learning rate")->capture_default_str();
      app.add_option("--seed", o->run.train.seed, "Seed of the initial weights and the batch order")
          ->capture_default_str();
      CLI::Option* alpha = app.add_option("--alpha", o->run.train.loss.alpha,
                                          "PINN: weight of the data MSE (1 - alpha on its physics)")
                               ->capture_default_str();
      CLI::Option* physics =
          app.add_option("--physics", o->run.physics,
                         "pinn, racer-phys: the law they are built on: acc (the car's ACC law, calibrated once with the\n"
                         "trajectory objective; the blend's physics too) or ovrv (the paper's: PINN's one-step OVRV fit,\n"
                         "racer-phys's trajectory OVRV fit with a fade outside the train rows' box)")
              ->check(CLI::IsMember({"acc", "ovrv"}))
              ->capture_default_str();
      CLI::Option* lambda = app.add_option("--lambda", o->lambda,
                                           "racer, racer-past, racer-m, racer-s: penalty weights for da/dv, da/ds, da/dr")
                                ->capture_default_str();
      CLI::Option* bound = app.add_option("--correction-bound", o->run.correction_bound,
                                          "racer-phys: the largest correction of the physics, m/s^2")
                               ->check(CLI::PositiveNumber)
                               ->capture_default_str();
      CLI::Option* equilibrium =
          app.add_option("--equilibrium-weight", o->run.equilibrium_weight,
                         "racer-phys: weight of the squared correction at the physics' equilibrium (the ACC law: s = s0 + T v;\n"
                         "OVRV: s = eta + tau v; r = 0, a steady history) next to the data MSE; keeps the calibrated equilibrium gap (0 = off)")
              ->check(CLI::NonNegativeNumber)
              ->capture_default_str();
      CLI::Option* derivative = app.add_option("--rdc-derivative", o->derivative,
                     "racer only: penalise the derivative w.r.t. X_phy only (phy, the paper's), the total\n"
                     "derivative w.r.t. the current state (total), or w.r.t. every row of the window\n"
                     "together (window: a persistent change of state). racer-past uses phy (= total),\n"
                     "racer-m always window")
          ->capture_default_str();
      app.add_flag("!--no-blend", o->run.blend,
                   "Save the bare network instead of blending it with the car's ACC law (calibrated on the\n"
                   "same train rows) by the distance to the training support: by default the learned model\n"
                   "drives inside the support, within --band of the law, and the law where the data ends");
      app.add_option("--band", o->run.blend_options.band,
                     "The blend: how far (m/s^2) the learned model may move from the car's ACC gap law inside\n"
                     "its support (the ramps outside it widen with the band)")
          ->check(CLI::PositiveNumber)
          ->capture_default_str();
      add_rollout_options(app, o->run.train.rollout);
      const std::size_t options_before_stream = app.get_options().size();
      add_stream_options(app, o->run.train.stream);
      std::vector<CLI::Option*> stream_options;
      for (std::size_t i = options_before_stream; i < app.get_options().size(); ++i) stream_options.push_back(app.get_options()[i]);
      app.add_option("--threads", o->run.train.threads,
                     "Threads per batch (results are identical for the same seed AND thread count)")
          ->capture_default_str();
      app.add_option("--precision", o->precision,
                     "Arithmetic of the training steps and validation loss: float (about twice as fast,\n"
                     "the same accuracy) or double; test metrics are always computed in double")
          ->capture_default_str();
      app.add_option("--select", o->run.selection,
                     "Which epoch is kept, and what early stopping watches: closed-loop (the lowest\n"
                     "closed-loop spacing RMSE on the validation rows: the model as a controller),\n"
                     "val-loss (the lowest validation loss, the paper's and the PyTorch reference's), or\n"
                     "auto: val-loss for racer-m without rollouts, closed-loop otherwise (what measured\n"
                     "better for each, see docs/results.md)")
          ->check(CLI::IsMember({"auto", "closed-loop", "val-loss"}))
          ->capture_default_str();
      app.add_option("--progress-every", o->progress_every,
                     "When stderr is not a terminal: print the progress line every N epochs")
          ->capture_default_str();
      app.add_flag("--resume", o->run.resume,
                   "Continue an interrupted run from OUT.ckpt (same data and settings): written at the end of every\n"
                   "epoch, so also after a kill -9, an OOM kill or a preemption, and mid-epoch on Ctrl-C");
      add_output_options(app, o->output);
      return std::function<int()>([o, alpha, physics, lambda, derivative, bound, equilibrium, stream_options] {
        o->given_bound = bound->count() > 0;
        o->given_equilibrium = equilibrium->count() > 0;
        for (const CLI::Option* opt : stream_options) o->given_stream = o->given_stream || opt->count() > 0;
        o->given_alpha = alpha->count() > 0;
        o->given_physics = physics->count() > 0;
        o->given_lambda = lambda->count() > 0;
        o->given_derivative = derivative->count() > 0;
        return run_train(*o);
      });
    },
    /*order=*/30};

}  // namespace
}  // namespace racer::cli
