#pragma once
// One complete `racer-train train` run, independent of the command line: prepare the windows,
// calibrate the physics of PINN and racer-phys and the blend, train (or resume), and on success save the model file with its
// metadata (data fingerprint, settings, history, test metrics); on interruption save the
// checkpoint instead. cmd_train.cpp only parses options and wires Ctrl-C to should_stop.
#include <filesystem>
#include <functional>
#include <iosfwd>
#include <string>

#include <nlohmann/json.hpp>

#include "data/dataset.h"
#include "data/trajectory.h"
#include "models/net_spec.h"
#include "train/support_fit.h"
#include "train/trainer.h"

namespace racer {

// "nn" (MSE), "pinn" (alpha MSE + (1-alpha) MSE to its physics: the car's ACC law, or the paper's
// OVRV with TrainRunOptions.physics), "racer" (MSE + RDC penalties),
// "racer-past" (RACER on the past-only window, NetSpec.seq_sees_current = false), "racer-m"
// (past-only and monotone by construction, NetSpec.monotone; projected Adam; its RDC penalties go on
// the whole-window derivative, or none with lambda 0), "racer-mi" (monotone X_phy path with an LSTM
// that reads the changes of state, NetSpec.seq_increments: rational for every persistent change of
// state by construction; data loss only), "racer-s" (racer-m's network with its LSTM state carried
// from step to step, NetSpec.streaming: one LSTM step per simulation step; trained on teacher-forced
// streams, TrainConfig.stream, and with --rollout-steps on streaming closed-loop rollouts; data loss
// only), "racer-phys" (a monotone network whose LSTM reads the changes between past rows, as a
// bounded correction, at most correction_bound, of the car's ACC law calibrated with the trajectory
// objective on the same train rows, which the blend fades out by the distance to the training
// support; or of the paper's OVRV with a box fade: models/physics_head.h; rational in the current
// state and in every persistent change by construction; its data loss plus an anchor that asks the
// correction to vanish at the physics' equilibrium, LossConfig.equilibrium_weight).
const std::vector<std::string>& trainable_kinds();

// The selection a run uses: `requested` unless it is "auto", which is "val-loss" for racer-m trained
// one-step and "closed-loop" for everything else. Why: the closed-loop score of one validation
// rollout is a noisy selector (from epoch to epoch it jumps by more than the models differ, and the
// epoch it picks is partly luck); it is worth that noise where the lowest-val-loss epoch can be an
// unstable controller, which it is for the unconstrained nets and racer-mi (Tesla S test spacing
// RMSE with val-loss selection: NN 22.7 m, RACER 3.0 m, PINN 1.18 m, racer-mi 0.95 m, 5 seeds
// each). racer-m alone is rational both in the current state (by construction) and under a
// persistent change of state (its window penalty), and for it the val loss selects better: 0.70 +-
// 0.01 m against 0.76 +- 0.04 m on Tesla S, 0.96 against 1.95 m on Tesla L, 2.53 against 2.65 m on
// BMW L, 1.25 against 1.22 m on BMW S; on two files the rule was not chosen on (3 seeds), Tesla
// Model 3 S 1.92 against 1.72 m (worse) and Mercedes GLE L 1.72 against 2.19 m (better). With
// rollout training the val loss lacks the rollout term that the training optimises, so closed-loop
// selection stays (racer-m Tesla S 0.81 m with val-loss, 3 seeds, against 0.79 m). Throws
// InputError for a value other than auto, closed-loop or val-loss.
std::string resolve_selection(const std::string& requested, const std::string& model, int rollout_steps);

// The rollout training a run uses: `requested`, unless its steps are RolloutConfig::kAuto (the
// default), which resolves per model: 200 steps (K from 20, doubling every 3 epochs) for racer-s,
// whose rollouts cost one LSTM step per simulated step and which with them drives the BMW L file
// without drifting (docs/results.md); off for the window models, whose rollouts re-run the window
// at every step (--rollout-steps 80 is their measured recipe, see docs/results.md).
RolloutConfig resolve_rollout(const RolloutConfig& requested, const std::string& model);

// The sizes of `arch` with the layout flags of `model` (one of trainable_kinds(): which rows the
// LSTM reads, monotone, streaming), no normalisation: what run_training trains, and what tells a
// comparison each model's history length before anything is trained.
NetSpec model_layout(const std::string& model, const NetSpec& arch);

struct TrainRunOptions {
  std::string model = "racer";
  NetSpec arch;          // sizes only; the normalisation is fitted here
  TrainConfig train;     // loss.kind and spec flags are set from `model`
  double accel_interval_s = 0.1;
  // PINN and racer-phys: the law PINN is pulled toward and racer-phys corrects. "acc" (default): the
  // car's ACC law (models/acc.h, the blend's physics, one calibration for all). "ovrv": the paper's,
  // PINN's target its one-step OVRV fit and racer-phys's physics its trajectory OVRV fit, with the
  // box fade of models/physics_head.h.
  std::string physics = "acc";
  double correction_bound = 1.0;  // racer-phys: B, the largest correction of the physics, m/s^2
  // racer-phys: the weight of its equilibrium anchor (LossConfig.equilibrium_weight, net_loss.h):
  // 1 counts the squared correction at the physics' equilibrium like a data point's squared error.
  double equilibrium_weight = 1.0;
  // Blend the learned model with its car's ACC law by the distance to the training support
  // (runtime/support_blend.h): what is saved, selected and driven. Off: the bare network, which a
  // caller must keep inside its envelope.
  bool blend = true;
  SupportFitOptions blend_options;
  std::filesystem::path out;  // MODEL.json; the checkpoint is MODEL.json.ckpt
  bool resume = false;
  bool force = false;    // replace an existing MODEL.json (and ignore an existing checkpoint)
  std::ostream* log = nullptr;  // progress and notes; null = silent
  bool tty = false;      // rewrite the progress line in place
  int progress_every = 10;
  // Which epoch's weights are kept, and what early stopping watches: "closed-loop" = the lowest
  // closed-loop spacing RMSE on the validation rows (evaluate's protocol, paper integrator);
  // "val-loss" = the lowest validation loss, the paper's and the PyTorch reference's protocol;
  // "auto" (default) = the one measured better for the model, see resolve_selection().
  std::string selection = "auto";
  std::function<bool()> should_stop;  // polled after every batch (Ctrl-C)
  std::string created_by = "racer-train train";
};

struct TrainRunResult {
  StopReason reason = StopReason::kMaxEpochs;
  std::filesystem::path written;  // the model file, or the checkpoint when interrupted
  nlohmann::json meta;            // the model file's meta (empty when interrupted)
  TrainState state;
};

// Trains on the train spans of `runs` (one or several files, data/dataset.h), selects on their
// validation spans and reports on their test spans; runs.k must be the target interval of
// options.accel_interval_s. Throws InputError for bad settings or data (before any training), and
// if `out` exists without force, or --resume finds no usable checkpoint.
TrainRunResult run_training(const Runs& runs, const TrainRunOptions& options);
// One file, split 80/10/10.
TrainRunResult run_training(const Trajectory& trajectory, const TrainRunOptions& options);

// The identity a checkpoint must match to be resumed (see checkpoint.h), from the options and the
// spec, loss, selection and training settings the run resolved them to.
nlohmann::json run_identity(const Runs& runs, const TrainRunOptions& options, const NetSpec& spec,
                            const LossConfig& loss, const std::string& selection, const TrainConfig& config);

nlohmann::json to_json(const LossConfig& loss);
nlohmann::json to_json(const RolloutConfig& rollout);  // {"steps": 0} when off
nlohmann::json to_json(const StreamConfig& stream);    // {"steps": 0} when off
// meta["data"] of a model made from `runs`: for one file split per file its source, fingerprint
// and rows as before several runs existed; otherwise also the protocol and every file with its role.
nlohmann::json data_json(const Runs& runs, double accel_interval_s);
nlohmann::json spec_to_json(const NetSpec& spec);  // sizes and the normalisation

}  // namespace racer
