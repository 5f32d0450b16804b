// The engine of `racer-train compare` (compare_run.h): the paper's comparison table for one car's data (one run, or several runs
// with either split protocol of data/dataset.h). OVRV is calibrated (Ceres) and each learned model is
// trained once per seed, all on the same train rows; every model is then judged the same way on the
// test rows of every file: closed loop (evaluate's protocol, one per test file from its own true
// initial state), one-step acceleration error and RDC violation rates, per test file and pooled.
// Everything a plot needs is kept in the output folder: the model files (with their loss history),
// the closed-loop traces and the per-point RDC derivatives.
#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>


#include "calibrate/calibrate.h"
#include "certify/certify.h"
#include "cli/cli_common.h"
#include "cli/compare_report.h"
#include "cli/compare_run.h"
#include "common/error.h"
#include "common/text.h"
#include "data/dataset.h"
#include "data/readers.h"
#include "eval/closed_loop.h"
#include "eval/envelope.h"
#include "calibrate/physical_laws.h"
#include "models/ovrv.h"
#include "runtime/support_blend.h"
#include "runtime/model_file.h"
#include "runtime/net_model.h"
#include "train/checkpoint.h"
#include "net/net_eval.h"
#include "train/net_loss.h"
#include "train/rdc_analysis.h"
#include "train/train_run.h"
#include "train/windows.h"

namespace racer::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr int kCompareFormatVersion = 1;

}  // namespace


std::vector<std::uint64_t> parse_seeds(const std::string& text) {
  std::vector<std::uint64_t> seeds;
  for (const auto& part : split(text, ',')) {
    try {
      std::size_t used = 0;
      if (part.empty() || part[0] == '-') throw std::invalid_argument(part);
      const unsigned long long s = std::stoull(part, &used);
      if (used != part.size()) throw std::invalid_argument(part);
      if (std::find(seeds.begin(), seeds.end(), s) != seeds.end()) {
        throw InputError("", 0, "--seeds", "seed " + part + " is listed twice");
      }
      seeds.push_back(s);
    } catch (const InputError&) {
      throw;
    } catch (const std::exception&) {
      throw InputError("", 0, "--seeds", "'" + text + "' is not a list of seeds like 0,1,2");
    }
  }
  if (seeds.empty()) throw InputError("", 0, "--seeds", "no seed given");
  return seeds;
}

std::vector<std::string> parse_models(const std::string& text) {
  std::vector<std::string> known{"ovrv", "acc"};
  for (const auto& k : trainable_kinds()) known.push_back(k);
  std::vector<std::string> models;
  for (const auto& m : split(text, ',')) {
    if (std::find(known.begin(), known.end(), m) == known.end()) {
      std::string names;
      for (const auto& k : known) names += (names.empty() ? "" : ",") + k;
      throw InputError("", 0, "--models", "unknown model '" + m + "' (choose from " + names + ")");
    }
    if (std::find(models.begin(), models.end(), m) != models.end()) {
      throw InputError("", 0, "--models", "'" + m + "' is listed twice");
    }
    models.push_back(m);
  }
  if (models.empty()) throw InputError("", 0, "--models", "no model given");
  return models;
}


// What a compare folder's results depend on, apart from the lists of models and seeds. compare.*
// are rewritten without --force only when this matches (see the footer of --help).
json arch_json(const NetSpec& arch) {
  return {{"layers", arch.layers},
          {"hidden", arch.hidden},
          {"seq_len", arch.seq_len},
          {"dense", arch.dense},
          {"merge", arch.merge}};
}

json compare_identity(const Runs& runs, const CompareOptions& o) {
  json id = {{"data_fingerprint", fingerprint(runs)},
          {"rows", runs.rows()},
          {"accel_interval_s", runs.k * runs.dt()},
          {"ovrv_objective", o.ovrv_objective},
          {"arch", arch_json(o.arch)},
          {"max_epochs", o.train.max_epochs},
          {"patience", o.train.patience},
          {"batch", o.train.batch},
          {"lr", o.train.adam.lr},
          {"threads", o.train.threads},
          {"rollout", to_json(o.train.rollout)},
          // certify is wall-clock bounded: a different budget can give different verdicts.
          {"certify_budget_s", o.certify_budget_s}};
  // Only when not the default, so folders made before the option continue without --force.
  if (o.correction_bound != TrainRunOptions{}.correction_bound) id["correction_bound"] = o.correction_bound;
  // Likewise: a folder made before --physics continues; its PINN and racer-phys files are retrained
  // when their law differs (net_mismatch reads it per file).
  if (o.physics != TrainRunOptions{}.physics) id["physics"] = o.physics;
  if (o.equilibrium_weight != TrainRunOptions{}.equilibrium_weight) id["equilibrium_weight"] = o.equilibrium_weight;
  // Only racer-s reads the stream settings: folders without it keep the identity they had.
  const auto models = split(o.models, ',');
  if (std::find(models.begin(), models.end(), "racer-s") != models.end()) id["stream"] = to_json(o.train.stream);
  return id;
}

// Why an existing net model file does not hold the run we would train ("" when it does).
bool same_comparison(const json& old_doc, const json& identity) {
  if (!old_doc.is_object()) return false;
  const json old = old_doc.value("identity", json());
  if (old == identity) return true;
  // The stream settings are part of the identity only once racer-s is among the models: a folder
  // without it, to which racer-s is now added, is the same comparison.
  if (!old.is_object() || old.contains("stream") || !identity.contains("stream")) return false;
  const json models = old_doc.value("settings", json::object()).value("models", json::array());
  if (std::find(models.begin(), models.end(), json("racer-s")) != models.end()) return false;
  json without = identity;
  without.erase("stream");
  return old == without;
}

namespace {

std::string net_mismatch(const json& meta, const Runs& runs, const TrainRunOptions& r) {
  try {
    if (meta.at("data").at("fingerprint") != fingerprint(runs)) return "it was trained on different data or split";
    if (std::abs(meta.at("data").at("accel_interval").get<double>() - r.accel_interval_s) > 1e-9) {
      return "its acceleration interval differs";
    }
    const json& t = meta.at("training");
    const json& s = t.at("spec");
    const std::vector<std::pair<std::string, bool>> checks{
        {"model", t.at("model") == r.model},
        {"seed", t.at("seed").get<std::uint64_t>() == r.train.seed},
        {"threads", t.at("threads") == r.train.threads},
        {"batch", t.at("batch") == r.train.batch},
        {"lr", t.at("lr").get<double>() == r.train.adam.lr},
        {"patience", t.at("patience") == r.train.patience},
        {"epochs", t.at("max_epochs") == r.train.max_epochs},
        {"layers", s.at("layers") == r.arch.layers},
        {"hidden", s.at("hidden") == r.arch.hidden},
        {"seq", s.at("seq_len") == r.arch.seq_len},
        {"dense", s.at("dense") == r.arch.dense},
        {"merge", s.at("merge") == r.arch.merge}};
    for (const auto& [name, ok] : checks) {
      if (!ok) return "its --" + name + " differs";
    }
    if (!t.contains("blend")) return "it was made without the blend with its car's ACC law (runtime/support_blend.h)";
    if (t.at("blend").at("band").get<double>() != r.blend_options.band) return "its --band differs";
    const json& loss = t.at("loss");
    if (loss.contains("alpha") && loss.at("alpha").get<double>() != r.train.loss.alpha) return "its PINN alpha differs";
    if (loss.contains("lambda") &&
        loss.at("lambda") != json::array({r.train.loss.lambda[0], r.train.loss.lambda[1], r.train.loss.lambda[2]})) {
      return "its RACER lambda differs";
    }
    // The epoch kept depends on the selection, and "auto" resolves per model (train_run.h).
    const RolloutConfig rollout_used = resolve_rollout(r.train.rollout, r.model);
    const std::string selection = resolve_selection(r.selection, r.model, rollout_used.steps);
    if (!t.contains("selection")) return "it records no model selection (made before --select)";
    if (t.at("selection") != selection) return "its model selection differs";
    // Made before the ACC law, PINN recorded its OVRV as "ovrv" and racer-phys's head had law "ovrv".
    if (r.model == "pinn" && t.value("pinn_physics", json::object()).value("law", "ovrv") != r.physics) {
      return "its PINN physics differs (--physics)";
    }
    if (r.model == "racer-phys" && t.at("physics").at("head").value("law", "ovrv") != r.physics) {
      return "its racer-phys physics differs (--physics)";
    }
    if (r.model == "racer-phys" &&
        t.at("physics").at("head").at("bound").get<double>() != r.correction_bound) {
      return "its --correction-bound differs";
    }
    if (r.model == "racer-phys" && loss.value("equilibrium_weight", 0.0) != r.equilibrium_weight) {
      return "its --equilibrium-weight differs (a racer-phys file from before the equilibrium anchor has none)";
    }
    if (r.model == "racer-phys" && !t.contains("initial")) {
      return "it was trained before racer-phys started from its physics (no epoch-0 candidate)";
    }
    // Files from before rollout training existed were trained without it.
    const json rollout = t.contains("rollout") ? t.at("rollout") : json{{"steps", 0}};
    if (rollout != to_json(rollout_used)) return "its rollout-training settings differ";
    if (r.model == "racer-s" && (!t.contains("stream") || t.at("stream") != to_json(r.train.stream))) {
      return "its stream-training settings differ";
    }
    if (!meta.contains("history") || !meta.at("history").is_array()) return "it has no training history";
  } catch (const json::exception& e) {
    return std::string("its metadata is not what racer-train train writes (") + e.what() + ")";
  }
  return "";
}

std::string ovrv_mismatch(const json& meta, const Runs& runs, Objective obj, double accel_interval_s) {
  try {
    if (meta.at("data").at("fingerprint") != fingerprint(runs)) return "it was calibrated on different data or split";
    const json& t = meta.at("training");
    if (t.at("objective") != to_string(obj)) return "its objective differs";
    if (std::abs(t.at("accel_interval_s").get<double>() - accel_interval_s) > 1e-9) {
      return "its acceleration interval differs";
    }
  } catch (const json::exception& e) {
    return std::string("its metadata is not what compare writes (") + e.what() + ")";
  }
  return "";
}

[[noreturn]] void refuse_stale(const fs::path& file, const std::string& why) {
  throw InputError(file.string(), 0, "",
                   "exists but does not match this comparison (" + why +
                       "); use another --out folder, delete this file to retrain only it, or --force to retrain "
                       "everything");
}

// The per-point RDC derivatives and the predicted acceleration at the test windows, as CSV. With
// several files a last column names the file of each point.
std::string rdc_csv(const Runs& runs, const std::vector<WindowEnd>& ends, const Eigen::VectorXd& pred,
                    const Eigen::MatrixXd& phy, const Eigen::MatrixXd& total, const Eigen::MatrixXd& window) {
  const bool files = runs.files.size() > 1;
  std::string out =
      "time_s,row,speed_mps,spacing_m,rel_speed_mps,pred_accel_mps2,true_accel_mps2,"
      "dadv_phy,dads_phy,dadr_phy,dadv_total,dads_total,dadr_total,dadv_window,dads_window,dadr_window";
  out += files ? ",file\n" : "\n";
  char buf[512];
  for (std::size_t i = 0; i < ends.size(); ++i) {
    const Trajectory& d = runs.files[ends[i].file];
    const std::size_t t = ends[i].row;
    const auto ii = static_cast<Eigen::Index>(i);
    std::snprintf(buf, sizeof buf, "%.3f,%zu,%.6g,%.6g,%.6g,%.9g,%.9g", d.t[t], t, d.v[t], d.s[t], d.vl[t] - d.v[t],
                  pred(ii), runs.accel[ends[i].file][t]);
    out += buf;
    for (const Eigen::MatrixXd* m : {&phy, &total, &window}) {
      for (Eigen::Index c = 0; c < 3; ++c) {
        std::snprintf(buf, sizeof buf, ",%.9g", (*m)(ii, c));
        out += buf;
      }
    }
    if (files) out += "," + fs::path(d.source).stem().string();
    out += "\n";
  }
  return out;
}

struct Context {
  const CompareOptions& o;
  const Runs& runs;
  int warmup;  // rows of true history before every model's closed loop (common_warmup)
  // The car's ACC law on the train rows (trajectory objective), calibrated once for every learned
  // model's blend (runtime/support_blend.h): what each training would calibrate the same way.
  std::optional<AccParams> acc;
};

// Every model of a comparison is judged on the same rows: its closed loop (and one-step error) on
// a test file starts after the same rows of true history, the longest window any of them needs
// (racer-phys reads 12 rows with the default seq 10, OVRV 1; the evaluator's minimum is 10).
// Why: with each model's own warm-up, racer-phys kept at epoch 0, which IS the calibrated OVRV,
// scored 0.002-0.007 m apart from it on the held-out runs only because it was judged from row 12
// and OVRV from row 10, and "at or below OVRV" then hung on which rows were compared.
int common_warmup(const std::vector<std::string>& models, const NetSpec& arch) {
  int w = ClosedLoopOptions{}.min_warmup;
  const auto& kinds = trainable_kinds();
  for (const std::string& m : models) {
    if (std::find(kinds.begin(), kinds.end(), m) != kinds.end()) w = std::max(w, model_layout(m, arch).history_length());
  }
  return w;
}

// Closed loop (with the trace) and one-step error on every test span, and the trace files.
// meta: the model file's (its envelope is the box the runtime feeds a network, so the one certified).
void judge(const Context& c, const CarFollowingModel& model, const json& meta, CompareRun& run) {
  ClosedLoopOptions eopt;
  eopt.keep_trace = true;
  eopt.min_warmup = c.warmup;
  run.test = evaluate_spans(model, c.runs, c.runs.split.test, "test", eopt);
  // Derived from the model file, so regenerated on every run (see --help).
  for (std::size_t i = 0; i < run.test.per_span.size(); ++i) {
    write_file_atomically(run.trace_files[i], trace_csv(run.test.per_span[i].closed_loop.trace), Overwrite::kYes);
    run.test.per_span[i].closed_loop.trace.clear();
  }
  if (c.o.certify_budget_s > 0) {
    // The paper's rates are at test points; the certificate is over the whole operating envelope.
    CertifyOptions co;
    co.box = runtime_state_box(model, meta, run.model_file.string());
    co.budget_s = c.o.certify_budget_s;
    co.seed = run.seed;
    run.cert = certify(model, co);
    *c.o.log << "compare: " << run.id << ": certify " << (run.cert->all_proved() ? "proved all"
                                                          : run.cert->any_refuted() ? "refuted some" : "inconclusive")
              << " (" << fmt(run.cert->seconds, 1) << " s)\n";
  }
}

// The options `train` gets for a learned run (also what an existing model file must match).
TrainRunOptions train_options(const Context& c, const CompareRun& run) {
  TrainRunOptions r;
  r.model = run.model;
  r.arch = c.o.arch;
  r.train = c.o.train;
  r.train.seed = run.seed;
  r.physics = c.o.physics;
  r.correction_bound = c.o.correction_bound;
  r.equilibrium_weight = c.o.equilibrium_weight;
  // As `train` does by default: float is as accurate here and faster (bench_net_loss prints both).
  r.train.loss.precision = Precision::kFloat;
  r.accel_interval_s = c.runs.k * c.runs.dt();
  r.out = run.model_file;
  r.force = c.o.output.force;
  r.log = c.o.log;
  r.tty = c.o.log_is_tty;
  r.progress_every = c.o.progress_every;
  r.should_stop = [] { return interrupt_requested(); };
  r.created_by = "racer-train compare";
  r.blend_options.physics = c.acc;
  return r;
}

// Before any work: is there a model file to reuse? A file that exists but holds another model
// than this run would make is an error (never silently replaced without --force).
void check_reuse(const Context& c, CompareRun& run) {
  run.reused = false;
  if (c.o.output.force || !fs::exists(run.model_file)) return;
  const LoadedModel loaded = load_model(run.model_file);
  std::string why;
  if (run.learned) {
    if (!network_of(*loaded.model)) {
      why = "it is a " + loaded.model->kind() + " model";
    } else {
      why = net_mismatch(loaded.meta, c.runs, train_options(c, run));
    }
  } else {
    why = loaded.model->kind() != run.model ? "it is a " + loaded.model->kind() + " model"
                                         : ovrv_mismatch(loaded.meta, c.runs, run.objective, c.runs.k * c.runs.dt());
  }
  if (!why.empty()) refuse_stale(run.model_file, why);
  run.reused = true;
}

// A physical law's run (ovrv, acc): calibrated with Ceres on the train rows, judged like the nets.
void run_physical(const Context& c, CompareRun& run) {
  std::unique_ptr<CarFollowingModel> model;
  const Runs& runs = c.runs;
  const double interval = runs.k * runs.dt();
  if (run.reused) {
    LoadedModel loaded = load_model(run.model_file);
    *c.o.log << "compare: " << run.id << ": reusing " << run.model_file.string() << " (same data and settings)\n";
    run.training = loaded.meta["training"];
    run.training["params"] = loaded.model->params_json();
    model = std::move(loaded.model);
  } else {
    *c.o.log << "compare: " << run.id << ": calibrating " << run.model << " with the " << to_string(run.objective)
              << " objective on the train rows\n";
    const CalibrationResult cal = calibrate(run.model, run.objective, runs);
    json train_rows = json::array();
    if (runs.split.train.size() == 1) {
      train_rows = {runs.split.train[0].lo, runs.split.train[0].hi};
    } else {
      for (const RowSpan& sp : runs.split.train)
        train_rows.push_back({{"source", runs.file(sp).source}, {"rows", {sp.lo, sp.hi}}});
    }
    run.training = {{"method", "ceres"},
                    {"objective", to_string(run.objective)},
                    {"integrator", "paper"},
                    {"accel_interval_s", interval},
                    {"train_rows", train_rows},
                    {"cost", cal.cost},
                    {"rmse", cal.rmse},
                    {"iterations", cal.iterations},
                    {"seconds", cal.seconds}};
    json data = data_json(runs, interval);
    data.erase("accel_interval");
    // The states the fit saw, as calibrate stores them: racer-sumo feeds the law through them.
    const json meta{{"created_by", "racer-train compare 0.1.0"},
                    {"data", data},
                    {"training", run.training},
                    {"envelope", training_envelope(runs)}};
    save_model(run.model_file, *cal.model, meta, Overwrite::kYes);
    run.training["params"] = cal.model->params_json();
    model = cal.model->clone();
  }
  judge(c, *model, json::object(), run);  // (a law defined everywhere: no envelope to read)
  // A memoryless law: phy, total and window derivatives coincide. OVRV's are the constants
  // (-k1 tau, k1, k2), exact, so the strict sign tests are not fooled by rounding; the ACC law's are
  // the slopes of the piece each state is in, which a central difference inside that piece gives
  // exactly (up to rounding) and one straddling a kink gives as a mean of two slopes of the same sign.
  if (model->kind() != run.model) throw InputError(run.model_file.string(), 0, "", "not a " + run.model + " model");
  const auto* ovrv = dynamic_cast<const OvrvModel*>(model.get());
  std::vector<WindowEnd> ends;
  for (const RowSpan& sp : runs.split.test) {
    for (std::size_t t : window_ends(runs.accel[sp.file], sp.lo, sp.hi, 1, runs.k)) ends.push_back({sp.file, t});
  }
  if (ends.empty()) throw InputError(describe(runs), 0, "", "the test rows hold no row with an acceleration target");
  const auto n = static_cast<Eigen::Index>(ends.size());
  Eigen::MatrixXd der(n, 3);
  Eigen::VectorXd pred(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Trajectory& d = runs.files[ends[static_cast<std::size_t>(i)].file];
    const std::size_t t = ends[static_cast<std::size_t>(i)].row;
    const CfState x{d.s[t], d.v[t], d.vl[t]};
    auto a = [&](double ds, double dv, double dr) {
      const CfState y{x.s + ds, x.v + dv, x.vl + dv + dr};
      return model->acceleration(std::span<const CfState>(&y, 1));
    };
    pred(i) = a(0, 0, 0);
    if (ovrv) {
      const OvrvParams& p = ovrv->params();
      der.row(i) << -p.k1 * p.tau, p.k1, p.k2;
    } else {
      const double h = 1e-6;
      der.row(i) << (a(0, h, 0) - a(0, -h, 0)) / (2 * h), (a(h, 0, 0) - a(-h, 0, 0)) / (2 * h),
          (a(0, 0, h) - a(0, 0, -h)) / (2 * h);
    }
  }
  run.rdc.phy = run.rdc.total = run.rdc.window = rdc_rates(der);
  write_file_atomically(run.rdc_file, rdc_csv(runs, ends, pred, der, der, der), Overwrite::kYes);
}

// Returns false when interrupted (a checkpoint was saved).
bool run_net(const Context& c, CompareRun& run) {
  TrainRunOptions r = train_options(c, run);
  const fs::path ckpt = checkpoint_path(run.model_file);
  if (run.reused) {
    *c.o.log << "compare: " << run.id << ": reusing " << run.model_file.string() << " (same data and settings)\n";
  } else {
    // A checkpoint must match this run's settings to be resumed; run_training checks that.
    r.resume = !c.o.output.force && fs::exists(ckpt);
    *c.o.log << "compare: " << run.id << ": "
              << (r.resume ? "resuming the interrupted training from " + ckpt.string() : std::string("training"))
              << "\n";
    const TrainRunResult res = run_training(c.runs, r);
    if (res.reason == StopReason::kInterrupted) return false;
  }
  const LoadedModel loaded = load_model(run.model_file);
  const NetModel* net = network_of(*loaded.model);
  if (!net) throw InputError(run.model_file.string(), 0, "", "not a network model");
  const json& t = loaded.meta["training"];
  run.training = {{"epochs", t["epochs"]},
                  {"best_epoch", t["best_epoch"]},
                  {"selection", t["selection"]},  // what picked best_epoch (per model with "auto")
                  {"best_val_loss", t["best_val_loss"]},
                  // What the selection minimised on the validation rows (the val loss, or the closed-loop
                  // spacing RMSE in m): what the catalogue picks a kind's seed by.
                  {"best_score", t["best_score"]},
                  {"stop_reason", t["stop_reason"]},
                  {"s_per_epoch", t["s_per_epoch"]},
                  {"train_total_s", t["train_total_s"]},
                  {"threads", t["threads"]}};
  // The car as it drives: the network blended with its ACC law where the data ends.
  judge(c, *loaded.model, loaded.meta, run);

  // The test windows of this network (its own history length; the windows are in physical units and
  // the network normalises inside, so no normalisation is fitted here).
  const SplitWindows test = split_windows(c.runs, c.runs.split.test, "test", net->spec(), nullptr);
  const NetBatch& pts = test.batch;
  const Eigen::MatrixXd phy = net_input_derivatives(net->spec(), net->weights(), pts, InputDerivative::kPhy);
  const Eigen::MatrixXd total = net_input_derivatives(net->spec(), net->weights(), pts, InputDerivative::kTotal);
  const Eigen::MatrixXd window = net_input_derivatives(net->spec(), net->weights(), pts, InputDerivative::kWindow);
  run.rdc = {rdc_rates(phy), rdc_rates(total), rdc_rates(window)};
  const Eigen::VectorXd pred = net_predict(net->spec(), net->weights(), pts);
  write_file_atomically(run.rdc_file, rdc_csv(c.runs, test.ends, pred, phy, total, window), Overwrite::kYes);
  return true;
}

// Without --force, compare.* may only be replaced by a continuation of the same comparison: same
// data and settings, and every run it reported still in the new table.
void check_compare_outputs(const fs::path& dir, const json& identity, const std::vector<std::string>& ids,
                           bool force) {
  if (force) return;
  const fs::path js = dir / "compare.json", md = dir / "compare.md";
  if (!fs::exists(js)) {
    check_can_write(md, Overwrite::kNo);  // a compare.md without its JSON is not ours to replace
    return;
  }
  json old;
  try {
    old = json::parse(read_file(js));
  } catch (const json::exception&) {
    throw InputError(js.string(), 0, "", "exists and is not a compare result; use --force to replace it");
  }
  if (!same_comparison(old, identity)) {
    throw InputError(js.string(), 0, "",
                     "exists from a comparison with other data or settings; use another --out folder, or --force "
                     "to redo everything");
  }
  for (const auto& run : old.value("runs", json::array())) {
    const std::string id = run.value("id", "");
    if (std::find(ids.begin(), ids.end(), id) == ids.end()) {
      throw InputError(js.string(), 0, "",
                       "reports run '" + id + "', which this command would drop from the table; list its model "
                       "and seed again, or use --force");
    }
  }
}

}  // namespace

CompareOutcome run_comparison(const CompareOptions& o) {
  // CLI11's number checks let nan and inf through; they would reach the comparison's identity.
  if (!std::isfinite(o.correction_bound)) throw InputError("", 0, "--correction-bound", "must be a finite number");
  if (!std::isfinite(o.equilibrium_weight)) throw InputError("", 0, "--equilibrium-weight", "must be a finite number");
  const std::vector<std::uint64_t> seeds = parse_seeds(o.seeds);
  const std::vector<std::string> models = parse_models(o.models);
  const Runs runs = load_runs(o.data);
  const fs::path dir = o.out_dir;
  Context c{o, runs, common_warmup(models, o.arch), std::nullopt};

  std::vector<CompareRun> compare_runs;
  for (const auto& m : models) {
    if (m == "acc") {
      // The car's ACC law: its trajectory fit is what the blends use (Context::acc).
      CompareRun r;
      r.model = "acc";
      r.objective = Objective::kTrajectory;
      r.id = "acc_trajectory";
      compare_runs.push_back(r);
    } else if (m == "ovrv") {
      std::vector<Objective> objs;
      if (o.ovrv_objective != "trajectory") objs.push_back(Objective::kAccel);
      if (o.ovrv_objective != "accel") objs.push_back(Objective::kTrajectory);
      for (Objective obj : objs) {
        CompareRun r;
        r.model = "ovrv";
        r.objective = obj;
        r.id = "ovrv_" + to_string(obj);
        compare_runs.push_back(r);
      }
    } else {
      for (std::uint64_t s : seeds) {
        CompareRun r;
        r.model = m;
        r.learned = true;
        r.seed = s;
        r.id = m + "_seed" + std::to_string(s);
        compare_runs.push_back(r);
      }
    }
  }
  std::vector<std::string> ids;
  for (CompareRun& r : compare_runs) {
    ids.push_back(r.id);
    r.model_file = dir / "models" / (r.id + ".json");
    // One trace per test file: traces/<run>.csv for a single one, traces/<run>__<file stem>.csv else.
    for (const RowSpan& sp : runs.split.test) {
      r.trace_files.push_back(runs.split.test.size() == 1
                                  ? dir / "traces" / (r.id + ".csv")
                                  : dir / "traces" / (r.id + "__" + fs::path(runs.file(sp).source).stem().string() + ".csv"));
    }
    r.rdc_file = dir / "rdc" / (r.id + ".csv");
  }
  const json identity = compare_identity(runs, o);

  // Refuse before any work.
  if (fs::exists(dir) && !fs::is_directory(dir)) throw InputError(dir.string(), 0, "--out", "is not a folder");
  check_compare_outputs(dir, identity, ids, o.output.force);
  if (!o.output.json_path.empty() && o.output.json_path != "-" && !o.output.force &&
      fs::exists(o.output.json_path)) {
    // The --json copy follows compare.json's rule: replaced without --force only by the same comparison.
    json old;
    try {
      old = json::parse(read_file(o.output.json_path));
    } catch (const json::exception&) {
    }
    if (!old.is_object() || old.value("identity", json()) != identity) {
      check_can_write(o.output.json_path, Overwrite::kNo);
    }
  }
  for (CompareRun& r : compare_runs) check_reuse(c, r);
  // After the checks (a refusal comes before any work), and only if a net is to be trained.
  if (std::any_of(compare_runs.begin(), compare_runs.end(), [](const CompareRun& r) { return r.learned && !r.reused; })) {
    *o.log << "compare: calibrating the car's ACC law (trajectory objective, train rows) for the blends\n";
    const CalibrationResult cal = calibrate("acc", Objective::kTrajectory, runs);
    c.acc = AccLaw::params(cal.params.data());
  }
  CompareOutcome outcome;
  if (interrupt_requested()) {  // Ctrl-C during the loading or that calibration: nothing trained yet
    outcome.interrupted = true;
    outcome.interrupted_in = "the preparation";
    return outcome;
  }
  for (const char* sub : {"models", "traces", "rdc"}) {
    std::error_code ec;
    fs::create_directories(dir / sub, ec);
    if (ec) throw InputError((dir / sub).string(), 0, "--out", "cannot create the folder: " + ec.message());
  }

  std::size_t i = 0;
  for (CompareRun& r : compare_runs) {
    ++i;
    *o.log << "compare: [" << i << "/" << compare_runs.size() << "] " << r.id << "\n";
    if (r.learned) {
      if (!run_net(c, r)) {
        outcome.interrupted = outcome.during_training = true;
        outcome.interrupted_in = r.id;
        return outcome;
      }
    } else {
      run_physical(c, r);
    }
    const auto& cl = r.test.pooled.closed_loop;
    *o.log << "compare: " << r.id << ": test CL RMSE a/v/s " << fmt(cl.accel_rmse, 4) << " / "
              << fmt(cl.speed_rmse, 4) << " / " << fmt(cl.spacing_rmse, 3) << ", crash " << crash_text(r)
              << ", RDC phy % " << fmt(r.rdc.phy.dv_pct, 1) << "/" << fmt(r.rdc.phy.ds_pct, 1) << "/"
              << fmt(r.rdc.phy.dr_pct, 1) << "\n";
    if (interrupt_requested()) {
      outcome.interrupted = true;
      outcome.interrupted_in = r.id;
      return outcome;
    }
  }

  json runs_json = json::array();
  for (const CompareRun& r : compare_runs) runs_json.push_back(compare_run_json(r, dir));
  json settings = identity;
  settings["models"] = models;
  settings["seeds"] = seeds;
  settings["closed_loop_warmup_rows"] = c.warmup;
  json data = data_json(runs, runs.k * runs.dt());
  data.erase("accel_interval");
  json doc{{"command", "compare"},
           {"version", kCompareFormatVersion},
           {"data", data},
           {"accel_interval_s", runs.k * runs.dt()}};
  if (runs.files.size() == 1 && runs.split.protocol == SplitProtocol::kPerFile) {
    doc["split"] = {{"train_end", runs.split.train[0].hi}, {"val_end", runs.split.test[0].lo}, {"n", runs.split.test[0].hi}};
  } else {
    doc["split"] = compare_split_json(runs);
  }
  doc["identity"] = identity;
  doc["settings"] = settings;
  doc["runs"] = runs_json;
  doc["summary"] = compare_summary_json(compare_runs, runs);
  const std::string md = compare_markdown(compare_runs, CompareHeader{runs, o.arch, o.train, o.certify_budget_s, c.warmup});
  // compare.md first: compare.json is what marks the folder as a finished comparison.
  write_file_atomically(dir / "compare.md", md, Overwrite::kYes);
  write_file_atomically(dir / "compare.json", doc.dump(1) + "\n", Overwrite::kYes);
  *o.log << "compare: wrote " << (dir / "compare.md").string() << " and " << (dir / "compare.json").string()
         << "\n";
  if (!o.output.json_path.empty() && o.output.json_path != "-") {
    write_file_atomically(o.output.json_path, doc.dump(1) + "\n", Overwrite::kYes);
  }
  outcome.doc = std::move(doc);
  outcome.markdown = md;
  return outcome;
}

}  // namespace racer::cli
