#include "train/train_run.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <iostream>
#include <limits>
#include <system_error>

#include <sys/resource.h>

#include "calibrate/calibrate.h"
#include "common/atomic_file.h"
#include "common/error.h"
#include "data/dataset.h"
#include "eval/closed_loop.h"
#include "eval/envelope.h"
#include "models/acc.h"
#include "models/ovrv.h"
#include "net/net_eval.h"
#include "runtime/support_blend.h"
#include "train/support_fit.h"
#include "runtime/model_file.h"
#include "runtime/net_model.h"
#include "train/checkpoint.h"
#include "train/progress.h"
#include "train/rdc_analysis.h"
#include "train/weight_vector.h"
#include "train/windows.h"

namespace racer {
namespace {

// A checkpoint made before --select auto existed records the selection that was then the default
// (closed-loop, for every model). Resumed under "auto", which now means val-loss for racer-m, the
// identity check would only say the settings differ although the user changed none: say what
// happened and how to continue instead. Anything else wrong with the file is load_checkpoint's to report.
void check_checkpoint_selection(const std::filesystem::path& ckpt, const std::string& selection) {
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(read_file(ckpt));
  } catch (const std::exception&) {
    return;
  }
  if (!doc.is_object() || !doc.contains("run") || !doc["run"].is_object()) return;
  const nlohmann::json& run = doc["run"];
  if (!run.contains("selection") || !run["selection"].is_string()) return;
  const std::string saved = run["selection"].get<std::string>();
  if (saved == selection) return;
  throw InputError(ckpt.string(), 0, "run.selection",
                   "this checkpoint was made with --select " + saved + ", and --select auto (the default) now means " +
                       selection + " for this model: continue it with --select " + saved +
                       " --resume, or delete this checkpoint to start afresh");
}

// The process's peak resident memory so far (getrusage), MB: what training at fleet size costs.
double peak_rss_mb() {
  rusage u{};
  if (getrusage(RUSAGE_SELF, &u) != 0) return std::numeric_limits<double>::quiet_NaN();
  return static_cast<double>(u.ru_maxrss) / 1024.0;  // Linux reports kilobytes
}

double median(std::vector<double> x) {
  if (x.empty()) return 0.0;
  std::sort(x.begin(), x.end());
  const std::size_t n = x.size();
  return n % 2 ? x[n / 2] : 0.5 * (x[n / 2 - 1] + x[n / 2]);
}

const char* to_string(Precision p) { return p == Precision::kFloat ? "float" : "double"; }

const char* to_string(LossKind k) {
  switch (k) {
    case LossKind::kMse: return "mse";
    case LossKind::kPinn: return "pinn";
    case LossKind::kRacer: return "racer";
  }
  return "?";
}

void check_arch(const NetSpec& a) {
  auto need = [](bool ok, const char* field, const std::string& msg) {
    if (!ok) throw InputError("", 0, field, msg);
  };
  need(a.layers >= 1 && a.layers <= NetLimits::kMaxLayers, "--layers", "must be 1.." + std::to_string(NetLimits::kMaxLayers));
  need(a.hidden >= 1 && a.hidden <= NetLimits::kMaxHidden, "--hidden", "must be 1.." + std::to_string(NetLimits::kMaxHidden));
  need(a.seq_len >= 1 && a.seq_len <= NetLimits::kMaxSeqLen, "--seq", "must be 1.." + std::to_string(NetLimits::kMaxSeqLen));
  need(a.dense >= 1 && a.dense <= NetLimits::kMaxDense, "--dense", "must be 1.." + std::to_string(NetLimits::kMaxDense));
  need(a.merge >= 1 && a.merge <= NetLimits::kMaxDense, "--merge", "must be 1.." + std::to_string(NetLimits::kMaxDense));
}

void check_config(const TrainConfig& c) {
  auto need = [](bool ok, const char* field, const std::string& msg) {
    if (!ok) throw InputError("", 0, field, msg);
  };
  need(c.max_epochs >= 1, "--epochs", "must be >= 1");
  need(c.patience >= 1, "--patience", "must be >= 1");
  need(c.batch >= 1, "--batch", "must be >= 1");
  need(std::isfinite(c.adam.lr) && c.adam.lr > 0, "--lr", "must be a positive number");
  need(c.threads >= 1 && c.threads <= 256, "--threads", "must be 1..256");
  const RolloutConfig& r = c.rollout;
  need(r.steps >= 0 && r.steps <= 10000, "--rollout-steps", "must be 0 (off) .. 10000");  // after resolve_rollout
  need(r.steps_start >= 1, "--rollout-start", "must be >= 1");
  need(r.grow_every >= 1, "--rollout-grow-every", "must be >= 1");
  need(r.starts >= 1, "--rollout-batch", "must be >= 1");
  need(std::isfinite(r.weight) && r.weight >= 0, "--rollout-weight", "must be finite and >= 0");
  need(r.max_window_evals >= 1, "--rollout-max-evals", "must be >= 1");
  need(std::isfinite(c.loss.alpha) && c.loss.alpha >= 0 && c.loss.alpha <= 1, "--alpha", "must be in [0, 1]");
  for (double l : c.loss.lambda) need(std::isfinite(l) && l >= 0, "--lambda", "weights must be finite and >= 0");
}

}  // namespace

const std::vector<std::string>& trainable_kinds() {
  static const std::vector<std::string> k{"nn",     "pinn",     "racer",   "racer-past",
                                          "racer-m", "racer-mi", "racer-s", "racer-phys"};
  return k;
}

nlohmann::json to_json(const LossConfig& l) {
  nlohmann::json j = {{"kind", to_string(l.kind)}};
  // Only racer-phys sets it, and only when on: every other kind's record (and checkpoint identity) is unchanged.
  if (l.equilibrium_weight > 0) j["equilibrium_weight"] = l.equilibrium_weight;
  if (l.kind == LossKind::kPinn) j["alpha"] = l.alpha;
  if (l.kind == LossKind::kRacer) {
    j["lambda"] = {l.lambda[0], l.lambda[1], l.lambda[2]};
    j["derivative"] = l.derivative == RdcDerivative::kPhy     ? "phy"
                      : l.derivative == RdcDerivative::kTotal ? "total"
                                                              : "window";
  }
  return j;
}

nlohmann::json spec_to_json(const NetSpec& s) {
  auto arr = [](const auto& a) { return std::vector<double>(a.begin(), a.end()); };
  nlohmann::json j = {{"layers", s.layers},
                      {"hidden", s.hidden},
                      {"seq_len", s.seq_len},
                      {"dense", s.dense},
                      {"merge", s.merge},
                      {"seq_sees_current", s.seq_sees_current},
                      {"monotone", s.monotone},
                      {"seq_mean", arr(s.seq_mean)},
                      {"seq_std", arr(s.seq_std)},
                      {"phy_mean", arr(s.phy_mean)},
                      {"phy_std", arr(s.phy_std)}};
  // Only change-reading nets record their input kind and change statistics: other specs, and so
  // their checkpoints' identities, stay as they were before racer-mi (old checkpoints resume).
  if (s.seq_increments) {
    j["seq_input"] = "increments";
    j["increment_mean"] = arr(s.inc_mean);
    j["increment_std"] = arr(s.inc_std);
  }
  if (s.physics) j["physics"] = physics_head_to_json(*s.physics);
  if (s.streaming) j["streaming"] = true;  // likewise: only streaming nets record it
  return j;
}

nlohmann::json data_json(const Runs& runs, double accel_interval_s) {
  nlohmann::json j = {{"source", describe(runs)},
                      {"fingerprint", fingerprint(runs)},
                      {"rows", runs.rows()},
                      {"dt", runs.dt()},
                      {"accel_interval", accel_interval_s}};
  if (runs.files.size() == 1 && runs.split.protocol == SplitProtocol::kPerFile) return j;
  j["protocol"] = to_string(runs.split.protocol);
  nlohmann::json files = nlohmann::json::array();
  for (std::size_t i = 0; i < runs.files.size(); ++i) {
    const Trajectory& f = runs.files[i];
    files.push_back({{"source", f.source},
                     {"fingerprint", fingerprint(f)},
                     {"rows", f.size()},
                     {"role", file_role(runs.split, i)}});
  }
  j["files"] = std::move(files);
  return j;
}

nlohmann::json to_json(const RolloutConfig& r) {
  if (!r.enabled()) return {{"steps", 0}};
  return {{"steps", r.steps},           {"steps_start", r.steps_start}, {"grow_every", r.grow_every},
          {"starts", r.starts},         {"weight", r.weight},           {"max_window_evals", r.max_window_evals}};
}

nlohmann::json to_json(const StreamConfig& s) {
  if (!s.enabled()) return {{"steps", 0}};
  return {{"steps", s.steps}, {"starts", s.starts}};
}

RolloutConfig resolve_rollout(const RolloutConfig& requested, const std::string& model) {
  if (requested.steps != RolloutConfig::kAuto) return requested;
  RolloutConfig r = requested;
  r.steps = 0;
  if (model == "racer-s") {
    r.steps = 200;
    r.steps_start = 20;
  }
  return r;
}

nlohmann::json run_identity(const Runs& runs, const TrainRunOptions& o, const NetSpec& spec,
                            const LossConfig& loss, const std::string& selection, const TrainConfig& c) {
  nlohmann::json id = {{"data_fingerprint", fingerprint(runs)},
          {"rows", runs.rows()},
          {"accel_interval_s", o.accel_interval_s},
          {"model", o.model},
          {"loss", to_json(loss)},
          {"spec", spec_to_json(spec)},
          {"batch", c.batch},
          {"lr", c.adam.lr},
          {"seed", c.seed},
          {"threads", c.threads},
          // float and double runs differ from the first step on, so a checkpoint resumes only in its own.
          {"precision", to_string(loss.precision)},
          {"patience", c.patience},
          {"max_epochs", c.max_epochs},
          {"selection", selection},
          {"rollout", to_json(c.rollout)}};
  // Only streaming nets read the stream settings, so only they record them (identities of every
  // other kind, and so their checkpoints, stay as they were).
  if (spec.streaming) id["stream"] = to_json(c.stream);
  // Only the kinds built on a physical law record which (their checkpoints from before the ACC law
  // were made on OVRV and do not resume under it).
  if (o.model == "pinn" || o.model == "racer-phys") id["physics"] = o.physics;
  // Likewise only racer-phys starts from physics and keeps epoch 0 as a candidate; its checkpoints
  // made before that started from a random correction and must not resume under the new rule.
  if (c.select_initial) id["initial_candidate"] = true;
  // Selection scores the blended model, so a checkpoint resumes only under the same blend.
  if (o.blend) id["blend"] = {{"band", o.blend_options.band}, {"min_count", o.blend_options.grid.min_count},
                              {"physics_given", o.blend_options.physics.has_value()}};
  return id;
}

NetSpec model_layout(const std::string& model, const NetSpec& arch) {
  NetSpec spec = arch;
  const bool phys = model == "racer-phys";
  spec.seq_sees_current = model != "racer-past" && model != "racer-m" && model != "racer-s" && !phys;
  spec.monotone = model == "racer-m" || model == "racer-mi" || model == "racer-s" || phys;
  spec.seq_increments = model == "racer-mi" || phys;
  spec.streaming = model == "racer-s";
  return spec;
}

std::string resolve_selection(const std::string& requested, const std::string& model, int rollout_steps) {
  if (requested == "closed-loop" || requested == "val-loss") return requested;
  if (requested != "auto") {
    throw InputError("", 0, "--select", "must be 'auto', 'closed-loop' or 'val-loss', not '" + requested + "'");
  }
  return model == "racer-m" && rollout_steps == 0 ? "val-loss" : "closed-loop";
}

TrainRunResult run_training(const Trajectory& tr, const TrainRunOptions& o) {
  return run_training(make_runs({tr}, o.accel_interval_s), o);
}

TrainRunResult run_training(const Runs& runs, const TrainRunOptions& o) {
  const auto& kinds = trainable_kinds();
  if (std::find(kinds.begin(), kinds.end(), o.model) == kinds.end()) {
    throw InputError("", 0, "--model",
                     "unknown model '" + o.model +
                         "' (choose nn, pinn, racer, racer-past, racer-m, racer-mi, racer-s or racer-phys)");
  }
  check_arch(o.arch);
  TrainConfig config = o.train;
  config.rollout = resolve_rollout(config.rollout, o.model);
  check_config(config);
  const std::string selection = resolve_selection(o.selection, o.model, config.rollout.steps);
  NetSpec spec = model_layout(o.model, o.arch);
  const bool phys = o.model == "racer-phys";
  LossConfig& loss = config.loss;
  loss.kind = o.model == "nn" ? LossKind::kMse : o.model == "pinn" ? LossKind::kPinn : LossKind::kRacer;
  // racer-m is rational by construction w.r.t. the current state (models/net_monotone.h), so its
  // phy and total penalties are identically zero. What the construction leaves free is the history
  // branch: a persistent change of state (every row of the window) can still move a the wrong way,
  // and that positive feedback is what makes a model drift in closed loop. So racer-m's penalties
  // go on the whole-window derivative (--lambda 0,0,0 leaves the bare monotone network).
  if (o.model == "racer-m") {
    loss.derivative = RdcDerivative::kWindow;
    // With every lambda 0 the window tangents would cost several plain steps (bench_net_loss prints
    // each derivative's step time) and add nothing.
    if (loss.lambda == std::array<double, 3>{0, 0, 0}) loss.kind = LossKind::kMse;
  }
  // racer-mi reads the changes of state in its LSTM and the levels only through the monotone X_phy
  // path, so a persistent change of state (the window derivative) is rational by construction and
  // its X_phy derivative equals it; the one derivative left free is the current row alone, which
  // moves the last change, i.e. the latest acceleration. That is the ACC's acceleration memory
  // (lag-1 autocorrelation of a ~0.995 on the OpenACC files), not an irrational response, so it is
  // not penalised: racer-mi trains on the data loss alone (--lambda does not apply).
  if (o.model == "racer-mi") loss.kind = LossKind::kMse;
  // racer-phys's network reads the changes between PAST rows only (NetSpec.seq_increments without
  // seq_sees_current), so the current state, X_phy and a persistent change of state are one
  // derivative, rational by construction for any history, and the physics head keeps it so
  // (models/physics_head.h): nothing is left to penalise, it trains on the data loss alone. (With
  // racer-m's level-reading LSTM under the head, the free history branch made a persistent change
  // move the correction the wrong way at many of the BMW i3 test points without a penalty, and the
  // closed loop on held-out runs fell behind the bare physics; docs/results.md.)
  if (phys) loss.kind = LossKind::kMse;
  // Its data loss plus the equilibrium anchor: the correction vanishes where the trajectory-fitted
  // physics holds its gap (net_loss.h, equilibrium_batch). A loss term, not a constraint: the
  // construction above is what keeps the model rational, whatever the anchor's weight.
  loss.equilibrium_weight = phys ? o.equilibrium_weight : 0.0;
  // racer-s is racer-m's network with its LSTM state carried: rational in the current state by
  // construction for ANY state, its history branch free. Its data term comes from teacher-forced
  // streams (the carried state at the age it has when driving); racer-m's penalties on a persistent
  // change of state (the positive feedback behind closed-loop drift) go on the same windows racer-m
  // trains on, which for racer-s are the streams' warm-up (the state the window leaves is exactly
  // the state a stream starts from). Without them racer-s accelerated into its leader on the BMW L
  // file (2 of 2 seeds crashed, docs/results.md).
  if (o.model == "racer-s") {
    loss.derivative = RdcDerivative::kWindow;
    if (loss.lambda == std::array<double, 3>{0, 0, 0}) loss.kind = LossKind::kMse;
    if (config.stream.enabled()) loss.mse_weight = 0.0;
  }
  // Past-only window: the current state enters only through X_phy, so its total derivative IS the
  // X_phy derivative; penalising kPhy is exact and cheaper than kTotal.
  if (o.model == "racer-past") loss.derivative = RdcDerivative::kPhy;

  // Refuse before any work: an existing model is never replaced without --force.
  const Overwrite overwrite = o.force ? Overwrite::kYes : Overwrite::kNo;
  check_can_write(o.out, overwrite);
  const std::filesystem::path ckpt = checkpoint_path(o.out);
  std::error_code ec;
  const bool have_ckpt = std::filesystem::exists(ckpt, ec);
  if (o.resume && !have_ckpt) {
    throw InputError(ckpt.string(), 0, "", "--resume: no checkpoint here (one is written at the end of every epoch, and on Ctrl-C)");
  }
  if (o.resume && o.selection == "auto") check_checkpoint_selection(ckpt, selection);
  if (!o.resume && have_ckpt && !o.force) {
    throw InputError(ckpt.string(), 0, "",
                     "an interrupted run left this checkpoint: continue it with --resume, or start afresh "
                     "with --force (which discards it)");
  }

  if (o.physics != "acc" && o.physics != "ovrv") {
    throw InputError("", 0, "--physics", "is '" + o.physics + "': choose acc (the car's ACC law) or ovrv (the paper's)");
  }
  const bool pinn = loss.kind == LossKind::kPinn;
  // The car's ACC law, calibrated once (Ceres, trajectory objective, train rows) and used by all
  // that ask for it: PINN's physics target and racer-phys's head with --physics acc, and the blend.
  std::optional<AccLawFit> acc;
  if (o.blend_options.physics) {
    acc = AccLawFit{*o.blend_options.physics, nlohmann::json{{"given", true}}};
  } else if (o.blend || (o.physics == "acc" && (pinn || phys))) {
    acc = fit_acc_law(runs);
  }
  // What PINN and racer-phys record of that fit: all but its wall time, so the same data and
  // settings give the same meta (the blend's record keeps the time).
  nlohmann::json acc_fit_record = acc ? acc->record : nlohmann::json();
  if (acc_fit_record.is_object()) acc_fit_record.erase("seconds");
  // PINN's physics target: the car's ACC law (default), or the paper's OVRV calibrated on the train
  // rows with the one-step (accel) objective, as the reference does.
  PhysicsTarget pinn_target;
  nlohmann::json pinn_json;
  if (pinn && o.physics == "acc") {
    const AccParams p = acc->params;
    pinn_target = [p](double s, double v, double r) { return acc_acceleration(p, s, v, r); };
    pinn_json = {{"law", "acc"}, {"fit", acc_fit_record}};
  } else if (pinn) {
    const CalibrationResult cal = calibrate("ovrv", Objective::kAccel, runs);
    OvrvParams ovrv;
    for (std::size_t i = 0; i < cal.names.size(); ++i) {
      if (cal.names[i] == "k1") ovrv.k1 = cal.params[i];
      if (cal.names[i] == "k2") ovrv.k2 = cal.params[i];
      if (cal.names[i] == "eta") ovrv.eta = cal.params[i];
      if (cal.names[i] == "tau") ovrv.tau = cal.params[i];
    }
    pinn_target = [ovrv](double s, double v, double r) {
      return ovrv_acceleration(ovrv.k1, ovrv.k2, ovrv.eta, ovrv.tau, s, v, r);
    };
    pinn_json = {{"law", "ovrv"}, {"k1", ovrv.k1}, {"k2", ovrv.k2}, {"eta", ovrv.eta}, {"tau", ovrv.tau},
                 {"objective", "accel"}, {"train_rmse", cal.rmse}};
  }
  if (runs.k != target_steps(runs.files.front(), o.accel_interval_s)) {
    throw std::invalid_argument("run_training: runs.k is not the target interval of accel_interval_s");
  }
  // racer-phys: the physics under the correction. With --physics acc (default) the car's ACC law,
  // with no fade of its own: the blend fades the correction by the distance to the training support.
  // With ovrv, the OVRV calibrated with the trajectory objective on the same train rows, fading out
  // beyond the box of those rows (the files made before the ACC law).
  nlohmann::json physics_json;
  if (phys) {
    if (!(std::isfinite(o.correction_bound) && o.correction_bound > 0)) {
      throw InputError("", 0, "--correction-bound", "must be a positive number of m/s^2");
    }
    if (!(std::isfinite(o.equilibrium_weight) && o.equilibrium_weight >= 0)) {
      throw InputError("", 0, "--equilibrium-weight", "must be a finite number >= 0");
    }
    const nlohmann::json env = training_envelope(runs);
    const std::array<double, 3> lo{env["v"][0], env["s"][0], env["r"][0]}, hi{env["v"][1], env["s"][1], env["r"][1]};
    if (o.physics == "acc") {
      spec.physics = make_acc_physics_head(acc->params, o.correction_bound, lo, hi);
      physics_json = {{"fit", acc_fit_record}};
    } else {
      const CalibrationResult cal = calibrate("ovrv", Objective::kTrajectory, runs);
      spec.physics = make_physics_head(cal.params[0], cal.params[1], cal.params[2], cal.params[3], o.correction_bound, lo, hi);
      physics_json = {{"objective", "trajectory"}, {"train_rmse_m", cal.rmse}};
    }
    if (const auto bad = physics_head_violation(*spec.physics)) {
      throw InputError(describe(runs), 0, "", "the calibrated " + o.physics + " law cannot carry a rational correction: " +
                                                  bad->field + " " + bad->message);
    }
    physics_json["head"] = physics_head_to_json(*spec.physics);
    if (o.physics == "acc" && !o.blend && o.log) {
      *o.log << "note: racer-phys on the ACC law has no fade of its own (the blend fades it by the support); with "
                "--no-blend its correction of up to --correction-bound applies at every state\n";
    }
  }
  // The car's physics where the data ends (runtime/support_blend.h): its ACC law and the support of
  // the train rows. Selection scores the blended model, the car that will be driven. racer-phys's
  // inputs are not clamped (its head must see the true state to answer it with its physics), so
  // its learned part reads the wide default box.
  std::optional<SupportFit> blend;
  if (o.blend) {
    const Envelope box = phys ? Envelope{} : Envelope::from_meta(nlohmann::json{{"envelope", training_envelope(runs)}}, describe(runs));
    blend = fit_support_blend(runs, box, o.blend_options, &*acc);
  }
  const auto as_driven = [&](const NetModel& net) -> std::unique_ptr<CarFollowingModel> {
    if (!blend) return net.clone();
    return std::make_unique<SupportBlendModel>(net.clone(), blend->blend);
  };
  const TrainingData data = prepare_training_data(runs, spec, pinn ? &pinn_target : nullptr);
  // Closed-loop selection: the candidate weights drive the follower over the validation rows exactly
  // as `evaluate` drives it over the test rows (each file's span from its true initial state, then
  // its own simulated history); the score is the spacing RMSE over all those rows together.
  if (selection == "closed-loop") {
    config.select_score = [&](const NetWeights& w) {
      const NetModel candidate(o.model, spec, w);
      return closed_loop_spans(*as_driven(candidate), runs, runs.split.val).spacing_rmse;
    };
  }
  // racer-phys starts as its physics (Trainer::initial_state), so the untrained model is a
  // candidate: a correction that does not help on the validation rows is not kept.
  config.select_initial = phys;
  const nlohmann::json identity = run_identity(runs, o, spec, loss, selection, config);

  Trainer trainer(spec, config, data.train.batch, data.val.batch);
  // Rollouts and streams start from, and are compared with, the train rows only: one stretch per
  // file's train span (validation streams: per val span), so none runs from one file into the next.
  RolloutSet rollout_set, validation_rows;
  auto rows_of = [&](const std::vector<RowSpan>& spans, RolloutSet& set) {
    set.dt = runs.dt();
    for (const RowSpan& sp : spans) {
      const Trajectory& tr = runs.file(sp);
      set.append(tr.s, tr.v, tr.vl, sp.lo, sp.hi, &runs.accel[sp.file], runs.k);
    }
  };
  std::size_t longest_train = 0;
  for (const RowSpan& sp : runs.split.train) longest_train = std::max(longest_train, sp.size());
  const bool streams = spec.streaming && config.stream.enabled();
  if (streams || config.rollout.enabled()) rows_of(runs.split.train, rollout_set);
  if (streams) {
    // A stream stays inside one file's train rows, so some file must hold the warm-up plus the stream.
    const std::size_t need = static_cast<std::size_t>(spec.seq_len) + static_cast<std::size_t>(config.stream.steps);
    if (longest_train < need) {
      throw InputError(describe(runs), 0, "--stream-steps",
                       std::to_string(config.stream.steps) + " rows plus a warm-up of " + std::to_string(spec.seq_len) +
                           " need " + std::to_string(need) + " train rows of one file; the longest train span has " +
                           std::to_string(longest_train));
    }
    rows_of(runs.split.val, validation_rows);
    trainer.set_rollout_data(&rollout_set);
    trainer.set_validation_rows(&validation_rows);
  }
  if (config.rollout.enabled()) {
    // A K the train rows cannot hold would silently switch the rollout term off mid-curriculum.
    // A rollout stays inside one file's train rows, so some file must hold the window plus K steps.
    const std::size_t need = static_cast<std::size_t>(spec.history_length()) + static_cast<std::size_t>(config.rollout.steps);
    if (longest_train < need) {
      throw InputError(describe(runs), 0, "--rollout-steps",
                       std::to_string(config.rollout.steps) + " steps plus a window of " +
                           std::to_string(spec.history_length()) + " need " + std::to_string(need) +
                           " train rows of one file; the longest train span has " + std::to_string(longest_train));
    }
    trainer.set_rollout_data(&rollout_set);
  }
  TrainRunResult result;
  const auto n_params = static_cast<Eigen::Index>(weight_count(zero_weights(spec)));
  result.state = o.resume ? load_checkpoint(ckpt, identity, n_params) : trainer.initial_state();
  TrainState& state = result.state;
  if (o.log) {
    *o.log << (o.resume ? "resuming " : "training ") << o.model << " (" << spec.layers << "x" << spec.hidden
           << ", seq " << spec.seq_len << (spec.seq_sees_current ? "" : " past-only") << ") on " << describe(runs)
           << ": windows train/val/test " << data.train.ends.size() << "/" << data.val.ends.size() << "/"
           << data.test.ends.size() << ", batch " << config.batch << ", " << config.threads << " thread(s), select "
           << selection;
    if (o.resume) *o.log << ", from epoch " << state.epochs_done + 1 << " batch " << state.batches_done + 1;
    *o.log << "\n";
  }
  ProgressLine progress(o.log ? *o.log : std::cerr, o.tty, o.progress_every, config.max_epochs, loss.kind);
  std::vector<double> times;
  for (const auto& r : state.history) times.push_back(r.seconds);
  const auto t_start = std::chrono::steady_clock::now();
  // Every epoch's end is a checkpoint, written atomically (a SIGKILL, an OOM kill, a preemption or a
  // power cut loses at most the epoch under way; Ctrl-C still saves mid-epoch). Its cost is recorded
  // (training.checkpoint_s) next to the epochs' so it stays visibly small.
  double checkpoint_s = 0;
  result.reason = trainer.run(state, o.should_stop, [&](const EpochRecord& rec, const TrainState& s) {
    times.push_back(rec.seconds);
    const auto t_ckpt = std::chrono::steady_clock::now();
    save_checkpoint(ckpt, identity, s);
    checkpoint_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t_ckpt).count();
    if (o.log) progress.epoch(rec, s, median(times));
  });
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  if (o.log) progress.finish();
  // Training's tapes are not needed for the test analysis below; freeing them keeps the peak RSS
  // to the larger of the two phases instead of their sum.
  trainer.release_memory();

  if (result.reason == StopReason::kInterrupted) {
    save_checkpoint(ckpt, identity, state);
    result.written = ckpt;
    return result;
  }

  const NetWeights best = trainer.best_weights(state);
  const NetModel model(o.model, spec, best);
  double rmse = 0;
  if (spec.streaming) {
    // A streaming net's one-step error is teacher-forced along the test rows, its state carried
    // (closed_loop.h one_step_accel_rmse), in double like every test metric.
    const NetModel reference(o.model, spec, best, NetPrecision::kDouble);
    rmse = one_step_accel_rmse(reference, runs, runs.split.test, spec.history_length());
  } else {
    const Eigen::VectorXd pred = net_predict(spec, best, data.test.batch);
    rmse = std::sqrt((pred - data.test.batch.target).squaredNorm() / static_cast<double>(pred.size()));
  }
  const RdcReport rdc_test = rdc_analysis(spec, best, data.test.batch);
  double train_total = 0;
  for (double t : times) train_total += t;

  nlohmann::json training = {{"model", o.model},
                             {"loss", to_json(loss)},
                             {"spec", spec_to_json(spec)},
                             {"epochs", state.epochs_done},
                             {"best_epoch", state.best_epoch},
                             {"selection", selection},
                             {"best_score", state.best_val},  // val loss, or CL val spacing RMSE (m)
                             {"best_val_loss", state.best_epoch > 0 ? state.history[static_cast<std::size_t>(state.best_epoch - 1)].val.total
                                               : state.initial                  ? state.initial->val.total
                                                                                : state.best_val},
                             {"stop_reason", to_string(result.reason)},
                             {"s_per_epoch", median(times)},
                             {"train_total_s", train_total},
                             {"wall_s_this_session", wall},
                             {"checkpoint_s_this_session", checkpoint_s},
                             {"peak_rss_mb", peak_rss_mb()},
                             {"resumed", o.resume},
                             {"seed", config.seed},
                             {"threads", config.threads},
                             {"precision", to_string(loss.precision)},
                             {"batch", config.batch},
                             {"lr", config.adam.lr},
                             {"rollout", to_json(config.rollout)},
                             {"patience", config.patience},
                             {"max_epochs", config.max_epochs},
                             {"windows", {{"train", data.train.ends.size()},
                                          {"val", data.val.ends.size()},
                                          {"test", data.test.ends.size()}}}};
  if (pinn) training["pinn_physics"] = pinn_json;
  if (blend) training["blend"] = blend->record;
  if (phys) training["physics"] = physics_json;
  // Epoch 0, the untrained candidate (racer-phys: the calibrated physics alone); best_epoch 0 kept it.
  if (state.initial) {
    training["initial"] = history_to_json({*state.initial}).at(0);
    training["initial"].erase("train");  // no training pass before epoch 1
  }
  if (spec.streaming) training["stream"] = to_json(streams ? config.stream : StreamConfig{0});
  result.meta = {{"created_by", o.created_by},
                 {"data", data_json(runs, o.accel_interval_s)},
                 {"training", training},
                 {"history", history_to_json(state.history)},
                 {"metrics", {{"onestep_accel_rmse_test", rmse}, {"rdc_test", to_json(rdc_test)}}}};
  // The SUMO controller clamps a model's inputs into meta.envelope, since a learned model answers
  // outside it for states it never saw. racer-phys needs no clamp, it falls back to its physics
  // there by itself, and a clamp would hide from that physics the very states it must answer (a
  // gap shorter than any in training would be read as the shortest one, and braked for too
  // little); its envelope lives in its spec (params.spec.physics.envelope).
  if (!phys) result.meta["envelope"] = training_envelope(runs);
  save_model(o.out, *as_driven(model), result.meta, overwrite);
  result.written = o.out;
  // The run is complete and saved; a stale checkpoint would only invite a wrong --resume.
  std::filesystem::remove(ckpt, ec);
  return result;
}

}  // namespace racer
