// A whole `train` run: the model file and its metadata, no silent overwrite, Ctrl-C checkpoint and
// --resume ending in the same model as an uninterrupted run.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>
#include <filesystem>
#include <limits>
#include <sstream>

#include <unistd.h>

#include "common/error.h"
#include "data/dataset.h"
#include "eval/closed_loop.h"
#include "models/acc.h"
#include "models/net_monotone.h"
#include "models/physics_head.h"
#include "runtime/model_file.h"
#include "runtime/net_model.h"
#include "runtime/support_blend.h"
#include "net/net_eval.h"
#include "train/checkpoint.h"
#include "train/init.h"
#include "train/train_run.h"
#include "train/weight_vector.h"
#include "train/windows.h"
#include "train/net_loss.h"
#include "train_fixtures.h"

namespace racer {
namespace {

namespace fs = std::filesystem;

class TrainRun : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("racer_train_run_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    tr_ = test::ovrv_trajectory(900);
  }
  void TearDown() override { fs::remove_all(dir_); }

  TrainRunOptions options(const std::string& model, const std::string& file, int epochs = 3) const {
    TrainRunOptions o;
    o.model = model;
    o.arch.layers = 1;
    o.arch.hidden = 6;
    o.arch.seq_len = 4;
    o.arch.dense = 6;
    o.arch.merge = 6;
    o.train.max_epochs = epochs;
    o.train.threads = 1;
    o.out = dir_ / file;
    return o;
  }

  fs::path dir_;
  Trajectory tr_;
};

TEST_F(TrainRun, WritesALoadableModelWithItsMetadata) {
  TrainRunOptions o = options("racer", "racer.json");
  std::ostringstream log;
  o.log = &log;
  o.progress_every = 2;
  const TrainRunResult r = run_training(tr_, o);
  EXPECT_EQ(r.reason, StopReason::kMaxEpochs);
  ASSERT_TRUE(fs::exists(o.out));
  EXPECT_FALSE(fs::exists(checkpoint_path(o.out)));
  const LoadedModel m = load_model(o.out);
  EXPECT_EQ(m.model->kind(), "racer");
  EXPECT_EQ(m.model->history_length(), 4);
  const auto& meta = m.meta;
  EXPECT_EQ(meta["data"]["source"], tr_.source);
  EXPECT_EQ(meta["data"]["rows"], 900);
  EXPECT_EQ(meta["data"]["accel_interval"], 0.1);
  EXPECT_EQ(meta["data"]["fingerprint"].get<std::string>().empty(), false);
  EXPECT_EQ(meta["training"]["epochs"], 3);
  EXPECT_EQ(meta["training"]["loss"]["kind"], "racer");
  EXPECT_EQ(meta["training"]["loss"]["lambda"], nlohmann::json({1.0, 1.0, 1.0}));
  EXPECT_EQ(meta["training"]["spec"]["hidden"], 6);
  EXPECT_GT(meta["training"]["s_per_epoch"].get<double>(), 0.0);
  ASSERT_EQ(meta["history"].size(), 3u);
  EXPECT_TRUE(meta["history"][2]["val"].contains("rdc_r"));
  const double rmse = meta["metrics"]["onestep_accel_rmse_test"].get<double>();
  EXPECT_GT(rmse, 0.0);
  EXPECT_LT(rmse, 1.0);
  for (const char* how : {"phy", "total", "window"}) {
    const double pct = meta["metrics"]["rdc_test"][how]["viol_dv_pct"].get<double>();
    EXPECT_GE(pct, 0.0);
    EXPECT_LE(pct, 100.0);
  }
  // The loaded model predicts what the trainer's network predicts: the first test window.
  const auto& spec = network_of(*m.model)->spec();
  EXPECT_EQ(spec.seq_mean[0], meta["training"]["spec"]["seq_mean"][0].get<double>());
  // Progress: the first epoch and every second one, on separate lines (not a TTY).
  const std::string text = log.str();
  EXPECT_NE(text.find("epoch 1/3"), std::string::npos);
  EXPECT_NE(text.find("epoch 2/3"), std::string::npos);
  EXPECT_NE(text.find("rdc v"), std::string::npos);
  EXPECT_NE(text.find("ETA"), std::string::npos);
}

TEST_F(TrainRun, NeverOverwritesWithoutForce) {
  TrainRunOptions o = options("nn", "nn.json", 1);
  run_training(tr_, o);
  const std::string before = read_file(o.out);
  EXPECT_THROW(run_training(tr_, o), InputError);
  EXPECT_EQ(read_file(o.out), before);
  o.force = true;
  o.train.seed = 1;
  run_training(tr_, o);
  EXPECT_NE(read_file(o.out), before);
}

TEST_F(TrainRun, InterruptThenResumeGivesTheUninterruptedModel) {
  const TrainRunOptions straight = options("racer", "straight.json", 4);
  run_training(tr_, straight);

  TrainRunOptions o = options("racer", "resumed.json", 4);
  int polls = 0;
  o.should_stop = [&] { return ++polls == 17; };  // in the middle of epoch 2
  const TrainRunResult stopped = run_training(tr_, o);
  EXPECT_EQ(stopped.reason, StopReason::kInterrupted);
  EXPECT_FALSE(fs::exists(o.out));
  ASSERT_TRUE(fs::exists(checkpoint_path(o.out)));
  EXPECT_EQ(stopped.written, checkpoint_path(o.out));
  // Starting afresh over a checkpoint needs --force; a different seed cannot resume it.
  o.should_stop = nullptr;
  EXPECT_THROW(run_training(tr_, o), InputError);
  o.resume = true;
  o.train.seed = 9;
  EXPECT_THROW(run_training(tr_, o), InputError);
  o.train.seed = 0;
  const TrainRunResult resumed = run_training(tr_, o);
  EXPECT_EQ(resumed.reason, StopReason::kMaxEpochs);
  EXPECT_FALSE(fs::exists(checkpoint_path(o.out)));
  const LoadedModel a = load_model(straight.out), b = load_model(o.out);
  EXPECT_EQ(a.model->params_json(), b.model->params_json());
  EXPECT_EQ(a.meta["history"].size(), b.meta["history"].size());
  EXPECT_EQ(a.meta["history"][3]["val"]["total"], b.meta["history"][3]["val"]["total"]);
  EXPECT_EQ(a.meta["metrics"], b.meta["metrics"]);
}

// A racer-m checkpoint from before --select auto (closed-loop, then every model's default) resumed
// under the new default: an error that names the way to continue it, and that way works.
TEST_F(TrainRun, OldRacerMCheckpointUnderAutoSelectionSaysHowToContinue) {
  TrainRunOptions o = options("racer-m", "old.json", 3);
  o.selection = "closed-loop";
  int polls = 0;
  o.should_stop = [&] { return ++polls == 5; };
  ASSERT_EQ(run_training(tr_, o).reason, StopReason::kInterrupted);
  o.should_stop = nullptr;
  o.resume = true;
  o.selection = "auto";
  try {
    run_training(tr_, o);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("old.json.ckpt"), std::string::npos) << what;
    EXPECT_NE(what.find("--select closed-loop --resume"), std::string::npos) << what;
  }
  o.selection = "closed-loop";
  EXPECT_EQ(run_training(tr_, o).reason, StopReason::kMaxEpochs);
  EXPECT_EQ(load_model(o.out).meta["training"]["selection"], "closed-loop");
}

TEST_F(TrainRun, PastOnlyRacerHasTotalEqualToPhyRates) {
  const TrainRunOptions o = options("racer-past", "past.json", 2);
  const TrainRunResult r = run_training(tr_, o);
  EXPECT_EQ(r.meta["training"]["spec"]["seq_sees_current"], false);
  EXPECT_EQ(load_model(o.out).model->history_length(), 5);
  const auto& rdc = r.meta["metrics"]["rdc_test"];
  EXPECT_EQ(rdc["total"]["viol_dv_pct"], rdc["phy"]["viol_dv_pct"]);
  EXPECT_NEAR(rdc["total"]["max_dadv"].get<double>(), rdc["phy"]["max_dadv"].get<double>(), 1e-9);
  EXPECT_NEAR(rdc["total"]["min_dads"].get<double>(), rdc["phy"]["min_dads"].get<double>(), 1e-9);
}

TEST_F(TrainRun, MonotoneRacerStaysOnItsSignPatternAndHasNoViolations) {
  const TrainRunOptions o = options("racer-m", "mono.json", 3);
  const TrainRunResult r = run_training(tr_, o);
  EXPECT_EQ(r.meta["training"]["spec"]["monotone"], true);
  EXPECT_EQ(r.meta["training"]["spec"]["seq_sees_current"], false);
  // phy/total penalties are zero by construction; racer-m penalises the whole-window derivative.
  EXPECT_EQ(r.meta["training"]["loss"]["kind"], "racer");
  EXPECT_EQ(r.meta["training"]["loss"]["derivative"], "window");
  const LoadedModel m = load_model(o.out);
  ASSERT_EQ(m.model->kind(), "racer-m");
  const auto& net = *network_of(*m.model);
  EXPECT_FALSE(monotone_violation(net.weights()).has_value());
  // Projected Adam moved the constrained weights: they differ from the signed initial ones, and
  // some are strictly inside the feasible set.
  SeededRng rng(o.train.seed);
  NetSpec spec = net.spec();
  NetWeights init = init_weights(spec, rng);
  sign_initial_weights(init);
  EXPECT_GT(((net.weights().phy_W - init.phy_W).array().abs() > 1e-9).count(), 0);
  EXPECT_GT(((net.weights().out_W - init.out_W).array().abs() > 1e-9).count(), 0);
  EXPECT_GT((net.weights().phy_W.array().abs() > 1e-6).count(), 0);
  const auto& rdc = r.meta["metrics"]["rdc_test"];
  for (const char* d : {"phy", "total"})
    for (const char* k : {"viol_dv_pct", "viol_ds_pct", "viol_dr_pct"}) EXPECT_EQ(rdc[d][k], 0.0) << d << " " << k;
}

TEST_F(TrainRun, BareMonotoneRacerTrainsOnTheDataLossAlone) {
  TrainRunOptions o = options("racer-m", "mono0.json", 1);
  o.train.loss.lambda = {0, 0, 0};
  const TrainRunResult r = run_training(tr_, o);
  EXPECT_EQ(r.meta["training"]["loss"]["kind"], "mse");
  EXPECT_EQ(load_model(o.out).model->kind(), "racer-m");
}

TEST_F(TrainRun, ChangeReadingMonotoneRacerIsRationalForEveryPersistentChange) {
  const TrainRunOptions o = options("racer-mi", "mi.json", 3);
  const TrainRunResult r = run_training(tr_, o);
  const auto& spec_json = r.meta["training"]["spec"];
  EXPECT_EQ(spec_json["monotone"], true);
  EXPECT_EQ(spec_json["seq_input"], "increments");
  EXPECT_EQ(r.meta["training"]["loss"]["kind"], "mse");
  const LoadedModel m = load_model(o.out);
  ASSERT_EQ(m.model->kind(), "racer-mi");
  const auto& net = *network_of(*m.model);
  EXPECT_FALSE(monotone_violation(net.weights()).has_value());
  EXPECT_EQ(net.history_length(), net.spec().seq_len + 1);
  // The change statistics are the mean and (population) std of the changes between consecutive
  // train rows; checked for the follower speed and the relative speed.
  const SplitRows rows = chronological_split(tr_.size());
  for (const int f : {1, 3}) {
    std::vector<double> d;
    for (std::size_t i = 0; i + 1 < rows.train_end; ++i)
      d.push_back(f == 1 ? tr_.v[i + 1] - tr_.v[i] : tr_.r(i + 1) - tr_.r(i));
    double mean = 0, sq = 0;
    for (double x : d) mean += x;
    mean /= static_cast<double>(d.size());
    for (double x : d) sq += (x - mean) * (x - mean);
    const auto fi = static_cast<std::size_t>(f);
    EXPECT_NEAR(net.spec().inc_mean[fi], mean, 1e-12) << "feature " << f;
    EXPECT_NEAR(net.spec().inc_std[fi], std::sqrt(sq / static_cast<double>(d.size())), 1e-12) << "feature " << f;
    EXPECT_NEAR(spec_json["increment_std"][fi].get<double>(), net.spec().inc_std[fi], 1e-15);
  }
  // A persistent change of state (the window derivative) is the X_phy one: never violated.
  const auto& rdc = r.meta["metrics"]["rdc_test"];
  for (const char* d : {"phy", "window"})
    for (const char* k : {"viol_dv_pct", "viol_ds_pct", "viol_dr_pct"}) EXPECT_EQ(rdc[d][k], 0.0) << d << " " << k;
}

TEST_F(TrainRun, PhysicsRacerOnOvrvCorrectsTheTrajectoryCalibratedOvrvAndStaysRational) {
  TrainRunOptions o = options("racer-phys", "phys.json", 3);
  o.physics = "ovrv";
  o.correction_bound = 0.7;
  const TrainRunResult r = run_training(tr_, o);
  const auto& t = r.meta["training"];
  // The physics is the trajectory-calibrated OVRV of the train rows: on noise-free OVRV data the law.
  const auto& head = t["physics"]["head"];
  EXPECT_EQ(t["physics"]["objective"], "trajectory");
  EXPECT_NEAR(head["k1"].get<double>(), 0.2, 1e-3);
  EXPECT_NEAR(head["k2"].get<double>(), 0.4, 1e-3);
  EXPECT_NEAR(head["tau"].get<double>(), 1.2, 1e-2);
  EXPECT_EQ(head["bound"], 0.7);
  // The envelope it fades outside of is the train rows', and it is the model's own: no
  // meta.envelope, so the SUMO controller does not clamp what the physics must see.
  const nlohmann::json env = training_envelope(make_runs({tr_}, 0.1));
  EXPECT_EQ(head["envelope"]["s"], env["s"]);
  EXPECT_EQ(head["envelope"]["v"], env["v"]);
  EXPECT_EQ(head["envelope"]["r"], env["r"]);
  EXPECT_FALSE(r.meta.contains("envelope"));
  EXPECT_EQ(t["spec"]["physics"], head);  // part of the checkpoint identity
  EXPECT_EQ(t["spec"]["seq_input"], "increments");
  EXPECT_EQ(t["spec"]["seq_sees_current"], false);
  EXPECT_EQ(t["loss"]["kind"], "mse");  // nothing left to penalise
  // ... but its correction is anchored at the physics' equilibrium, by default with weight 1.
  EXPECT_EQ(t["loss"]["equilibrium_weight"], 1.0);
  EXPECT_EQ(t["selection"], "closed-loop");
  const LoadedModel m = load_model(o.out);
  ASSERT_EQ(m.model->kind(), "racer-phys");
  const auto& net = *network_of(*m.model);
  ASSERT_TRUE(net.spec().physics.has_value());
  EXPECT_FALSE(physics_head_violation(*net.spec().physics).has_value());
  EXPECT_EQ(net.history_length(), net.spec().seq_len + 2);
  // Rational in the current state and in every persistent change: no violation anywhere.
  const auto& rdc = r.meta["metrics"]["rdc_test"];
  for (const char* d : {"phy", "total", "window"})
    for (const char* k : {"viol_dv_pct", "viol_ds_pct", "viol_dr_pct"}) EXPECT_EQ(rdc[d][k], 0.0) << d << " " << k;
  o.correction_bound = -1;
  o.out = dir_ / "bad.json";
  EXPECT_THROW(run_training(tr_, o), InputError);
  o.correction_bound = 0.7;
  o.equilibrium_weight = -1;
  EXPECT_THROW(run_training(tr_, o), InputError);
  // 0 turns the anchor off, and the record says nothing of it (as for every other kind).
  o.equilibrium_weight = 0;
  o.out = dir_ / "no_anchor.json";
  EXPECT_FALSE(run_training(tr_, o).meta["training"]["loss"].contains("equilibrium_weight"));
  TrainRunOptions other = options("racer-m", "m.json", 1);
  EXPECT_FALSE(run_training(tr_, other).meta["training"]["loss"].contains("equilibrium_weight"));
}

// racer-phys starts as exactly its calibrated physics and that untrained model (epoch 0) competes in
// the selection. On noise-free OVRV data the trajectory calibration recovers the law, so no
// correction can drive the validation rows better: the kept model must be the physics, to the
// last bit of the correction (c = 0). Training still moves every layer, the ones below the zeroed
// merge layer included (a zero output layer, held at 0 by its sign projection, left them unmoved).
TEST_F(TrainRun, PhysicsRacerStartsAsItsPhysicsAndKeepsItWhereNoCorrectionHelps) {
  TrainRunOptions o = options("racer-phys", "phys0.json", 4);
  o.physics = "ovrv";  // the law of the data, so no correction can help
  const TrainRunResult r = run_training(tr_, o);
  const auto& t = r.meta["training"];
  ASSERT_TRUE(t.contains("initial"));
  EXPECT_EQ(t["initial"]["epoch"], 0);
  EXPECT_EQ(t["initial"]["score"].get<double>(), r.state.best_val);
  EXPECT_EQ(t["best_epoch"], 0);
  EXPECT_EQ(r.state.history.size(), 4u);  // epochs 1-4 were trained and scored, none better
  for (const EpochRecord& e : r.state.history) EXPECT_GT(e.score, r.state.best_val) << "epoch " << e.epoch;

  const LoadedModel m = load_model(o.out);
  const auto& net = *network_of(*m.model);
  const Runs runs = make_runs({tr_}, 0.1);
  const SplitWindows test = split_windows(runs, runs.split.test, "test", net.spec(), nullptr);
  const Eigen::VectorXd a = net_predict(net.spec(), net.weights(), test.batch);
  for (Eigen::Index i = 0; i < a.size(); ++i) {
    const auto& x = test.batch.phy;
    ASSERT_NEAR(a(i), physics_acceleration(*net.spec().physics, x(i, 0), x(i, 1), x(i, 2)), 1e-12) << i;
  }
  // Every weight group moved between the kept (initial) weights and the last epoch's.
  NetWeights first = zero_weights(net.spec()), last = zero_weights(net.spec());
  unflatten(r.state.best_params, first);
  unflatten(r.state.params, last);
  EXPECT_GT((first.lstm[0].W_ih - last.lstm[0].W_ih).norm(), 0.0);
  EXPECT_GT((first.phy_W - last.phy_W).norm(), 0.0);
  EXPECT_GT((first.seq_W - last.seq_W).norm(), 0.0);
  EXPECT_GT((first.merge_W - last.merge_W).norm(), 0.0);
  EXPECT_GT((first.out_W - last.out_W).norm(), 0.0);
  EXPECT_EQ(first.merge_W.norm(), 0.0);  // the start: a zero merge layer, so c = out_b = 0
  EXPECT_GT(first.out_W.norm(), 0.0);

  // The epoch-0 record survives a checkpoint.
  const TrainState back = checkpoint_from_json(checkpoint_to_json(nlohmann::json::object(), r.state), "ck",
                                              nlohmann::json::object(), r.state.params.size());
  ASSERT_TRUE(back.initial.has_value());
  EXPECT_EQ(back.initial->score, r.state.initial->score);
  EXPECT_EQ(back.initial->val.total, r.state.initial->val.total);
  EXPECT_EQ(back.best_epoch, 0);
  EXPECT_EQ(back.best_params, r.state.best_params);
}

TEST_F(TrainRun, StreamingRacerLearnsOnStreamsAndIsRationalForAnyState) {
  TrainRunOptions o = options("racer-s", "s.json", 3);
  o.train.stream.steps = 50;
  o.train.stream.starts = 4;
  const TrainRunResult r = run_training(tr_, o);
  const auto& t = r.meta["training"];
  EXPECT_EQ(t["spec"]["streaming"], true);
  EXPECT_EQ(t["spec"]["monotone"], true);
  EXPECT_EQ(t["spec"]["seq_sees_current"], false);
  EXPECT_EQ(t["stream"], nlohmann::json({{"steps", 50}, {"starts", 4}}));
  EXPECT_EQ(t["loss"]["kind"], "racer");
  EXPECT_EQ(t["loss"]["derivative"], "window");
  // The validation loss is a stream's MSE: the streams' data term is what training lowers.
  EXPECT_LT(r.state.history.back().train.mse, r.state.history.front().train.mse);
  const LoadedModel m = load_model(o.out);
  ASSERT_EQ(m.model->kind(), "racer-s");
  EXPECT_TRUE(m.model->recurrent());
  const auto& net = *network_of(*m.model);
  EXPECT_FALSE(monotone_violation(net.weights()).has_value());
  // The recorded one-step error is the streamed (teacher-forced) one of the evaluator.
  const SplitRows rows = chronological_split(tr_.size());
  const NetModel reference("racer-s", net.spec(), net.weights(), NetPrecision::kDouble);
  const std::vector<double> a = target_acceleration(tr_, 1);
  EXPECT_NEAR(r.meta["metrics"]["onestep_accel_rmse_test"].get<double>(),
              one_step_accel_rmse(reference, tr_, a, rows.val_end, rows.n, 1, net.history_length()), 1e-12);
  for (const char* d : {"phy", "total"})
    for (const char* k : {"viol_dv_pct", "viol_ds_pct", "viol_dr_pct"})
      EXPECT_EQ(r.meta["metrics"]["rdc_test"][d][k], 0.0) << d << " " << k;
  // A stream longer than the train rows is refused before any training.
  o.train.stream.steps = 5000;
  o.force = true;
  try {
    run_training(tr_, o);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "--stream-steps");
  }
}

TEST_F(TrainRun, LevelReadingSpecsKeepTheIdentityOfOlderCheckpoints) {
  // A checkpoint resumes only if the run identity (with spec_to_json) is unchanged; racer-mi's
  // fields must not appear in other kinds' specs, or every older checkpoint would be refused.
  const TrainRunOptions o = options("nn", "nn_ident.json", 1);
  const TrainRunResult r = run_training(tr_, o);
  const auto& spec_json = r.meta["training"]["spec"];
  for (const char* key : {"seq_input", "increment_mean", "increment_std", "physics", "streaming"})
    EXPECT_FALSE(spec_json.contains(key)) << key;
  EXPECT_FALSE(r.meta["training"].contains("stream"));
  EXPECT_TRUE(spec_json.contains("seq_mean"));
}

TEST_F(TrainRun, RacerCanPenaliseTheWindowDerivative) {
  TrainRunOptions o = options("racer", "racer_w.json", 2);
  o.train.loss.derivative = RdcDerivative::kWindow;
  const TrainRunResult r = run_training(tr_, o);
  EXPECT_EQ(r.meta["training"]["loss"]["derivative"], "window");
}

TEST_F(TrainRun, MetaRecordsTheTrainingEnvelope) {
  const TrainRunOptions o = options("nn", "env.json", 1);
  const TrainRunResult r = run_training(tr_, o);
  const SplitRows rows = chronological_split(tr_.size());
  double s_lo = 1e300, s_hi = -1e300, r_lo = 1e300, r_hi = -1e300;
  for (std::size_t i = 0; i < rows.train_end; ++i) {
    s_lo = std::min(s_lo, tr_.s[i]);
    s_hi = std::max(s_hi, tr_.s[i]);
    r_lo = std::min(r_lo, tr_.r(i));
    r_hi = std::max(r_hi, tr_.r(i));
  }
  const LoadedModel m = load_model(o.out);
  const auto& env = m.meta["envelope"];
  EXPECT_EQ(env["s"][0].get<double>(), s_lo);
  EXPECT_EQ(env["s"][1].get<double>(), s_hi);
  EXPECT_EQ(env["r"][0].get<double>(), r_lo);
  EXPECT_EQ(env["r"][1].get<double>(), r_hi);
  EXPECT_LT(env["v"][0].get<double>(), env["v"][1].get<double>());
}

// The car's ACC law, calibrated once, is what PINN is pulled toward, what racer-phys corrects and
// what the blend falls back on; racer-phys's correction of it is bounded, rational and, with
// c = 0, exactly the law.
TEST_F(TrainRun, PinnAndPhysicsRacerAreBuiltOnTheCarsAccLaw) {
  const TrainRunResult pinn = run_training(tr_, options("pinn", "pinn_acc.json", 1));
  const auto& pt = pinn.meta["training"];
  EXPECT_EQ(pt["pinn_physics"]["law"], "acc");
  EXPECT_EQ(pt["pinn_physics"]["fit"]["objective"], "trajectory");
  EXPECT_EQ(pt["pinn_physics"]["fit"]["params"], pt["blend"]["physics"]["params"]);  // one calibration
  // Its physics term is the MSE to that law: recomputed from the saved (epoch 1) weights on the
  // validation windows, against the law's accelerations there.
  ASSERT_EQ(pt["best_epoch"], 1);
  const AccParams law = acc_params_from_json(pt["pinn_physics"]["fit"]["params"], JsonFields{"pinn_acc.json", "pinn_physics"});
  const PhysicsTarget target = [law](double s, double v, double r) { return acc_acceleration(law, s, v, r); };
  const LoadedModel pm = load_model(dir_ / "pinn_acc.json");
  const NetModel& pnet = *network_of(*pm.model);
  const Runs pruns = make_runs({tr_}, 0.1);
  const SplitWindows val = split_windows(pruns, pruns.split.val, "validation", pnet.spec(), &target);
  const Eigen::VectorXd pred = net_predict(pnet.spec(), pnet.weights(), val.batch);
  const double mse_law = (pred - val.batch.target_physics).squaredNorm() / static_cast<double>(pred.size());
  EXPECT_NEAR(pinn.meta["history"][0]["val"]["mse_physics"].get<double>(), mse_law, 1e-9 * (1 + mse_law));

  TrainRunOptions o = options("racer-phys", "phys_acc.json", 2);
  o.correction_bound = 0.7;
  const TrainRunResult r = run_training(tr_, o);
  const auto& t = r.meta["training"];
  const auto& head = t["physics"]["head"];
  EXPECT_EQ(head["law"], "acc");
  EXPECT_EQ(head["bound"], 0.7);
  EXPECT_EQ(head["params"], t["blend"]["physics"]["params"]);
  EXPECT_FALSE(head.contains("ramp"));  // no fade of its own: the blend's support fades it
  EXPECT_FALSE(r.meta.contains("envelope"));  // the head must see the true state
  const LoadedModel m = load_model(o.out);
  ASSERT_EQ(m.model->kind(), "racer-phys");
  ASSERT_TRUE(m.model->learned());  // blended
  const auto& net = *network_of(*m.model);
  ASSERT_TRUE(net.spec().physics.has_value());
  const PhysicsHead& h = *net.spec().physics;
  EXPECT_EQ(h.law, PhysicsLaw::kAcc);
  EXPECT_FALSE(physics_head_violation(h).has_value());
  const auto& rdc = r.meta["metrics"]["rdc_test"];
  for (const char* d : {"phy", "total", "window"})
    for (const char* k : {"viol_dv_pct", "viol_ds_pct", "viol_dr_pct"}) EXPECT_EQ(rdc[d][k], 0.0) << d << " " << k;
  // c = 0 (the start: a zero merge layer and output bias) is the ACC law itself, at every test row.
  NetWeights zero = zero_weights(net.spec());
  const Runs runs = make_runs({tr_}, 0.1);
  const SplitWindows test = split_windows(runs, runs.split.test, "test", net.spec(), nullptr);
  const Eigen::VectorXd a = net_predict(net.spec(), zero, test.batch);
  for (Eigen::Index i = 0; i < a.size(); ++i) {
    const auto& x = test.batch.phy;
    ASSERT_NEAR(a(i), acc_acceleration(h.acc, x(i, 1), x(i, 0), x(i, 2)), 1e-12) << i;
  }
  // The paper's law stays one option away, and only for the kinds built on a law.
  o.physics = "idm";
  o.out = dir_ / "bad.json";
  EXPECT_THROW(run_training(tr_, o), InputError);
}

TEST_F(TrainRun, PinnOnOvrvUsesTheCalibratedOvrv) {
  TrainRunOptions o = options("pinn", "pinn.json", 1);
  o.physics = "ovrv";
  const TrainRunResult r = run_training(tr_, o);
  // Noise-free OVRV data with an Euler-consistent target: the accel calibration recovers the law.
  const auto& ovrv = r.meta["training"]["pinn_physics"];
  EXPECT_EQ(ovrv["law"], "ovrv");
  EXPECT_NEAR(ovrv["k1"].get<double>(), 0.2, 1e-4);
  EXPECT_NEAR(ovrv["k2"].get<double>(), 0.4, 1e-4);
  EXPECT_NEAR(ovrv["tau"].get<double>(), 1.2, 1e-3);
  EXPECT_EQ(r.meta["training"]["loss"]["alpha"], 0.7);
  EXPECT_GT(r.meta["history"][0]["val"]["mse_physics"].get<double>(), 0.0);
}

TEST_F(TrainRun, RejectsBadSettings) {
  TrainRunOptions o = options("svm", "x.json");
  EXPECT_THROW(run_training(tr_, o), InputError);
  o = options("nn", "x.json");
  o.train.batch = 0;
  EXPECT_THROW(run_training(tr_, o), InputError);
  o = options("nn", "x.json");
  o.arch.hidden = 0;
  EXPECT_THROW(run_training(tr_, o), InputError);
  o = options("nn", "x.json");
  o.resume = true;  // nothing to resume
  EXPECT_THROW(run_training(tr_, o), InputError);
  EXPECT_FALSE(fs::exists(dir_ / "x.json"));
}

}  // namespace
}  // namespace racer

namespace racer {
namespace {

// Closed-loop model selection keeps the epoch whose weights drive the validation rows best, and
// that score is the evaluator's own number for those weights; val-loss selection keeps the
// reference's rule.
TEST(TrainRunSelection, ClosedLoopKeepsTheEpochWithTheLowestValidationSpacingError) {
  const fs::path dir = fs::temp_directory_path() / ("racer_select_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const Trajectory tr = test::ovrv_trajectory(900);
  TrainRunOptions o;
  o.model = "racer";
  o.arch.layers = 1;
  o.arch.hidden = 6;
  o.arch.seq_len = 4;
  o.arch.dense = 6;
  o.arch.merge = 6;
  o.train.max_epochs = 6;
  o.train.patience = 100;
  o.train.threads = 1;
  o.out = dir / "cl.json";
  ASSERT_EQ(o.selection, "auto");  // the default, which is closed-loop for racer
  const TrainRunResult r = run_training(tr, o);
  ASSERT_EQ(r.state.history.size(), 6u);
  double best = std::numeric_limits<double>::infinity();
  int best_epoch = 0;
  for (const auto& e : r.state.history) {
    ASSERT_TRUE(std::isfinite(e.score)) << "epoch " << e.epoch;
    if (e.score < best) best = e.score, best_epoch = e.epoch;
  }
  EXPECT_EQ(r.state.best_epoch, best_epoch);
  EXPECT_DOUBLE_EQ(r.state.best_val, best);
  EXPECT_EQ(r.meta.at("training").at("selection"), "closed-loop");

  // The saved model, evaluated on the validation rows, scores exactly the selected epoch's number.
  const LoadedModel saved = load_model(o.out);
  const int k = target_steps(tr, 0.1);
  const std::vector<double> a = target_acceleration(tr, k);
  const SplitRows rows = chronological_split(tr.size());
  EXPECT_NEAR(closed_loop(*saved.model, tr, a, rows.train_end, rows.val_end).spacing_rmse, best, 1e-9);

  o.selection = "val-loss";
  o.out = dir / "vl.json";
  const TrainRunResult v = run_training(tr, o);
  for (const auto& e : v.state.history) EXPECT_TRUE(std::isnan(e.score));
  double best_loss = std::numeric_limits<double>::infinity();
  for (const auto& e : v.state.history) best_loss = std::min(best_loss, e.val.total);
  EXPECT_DOUBLE_EQ(v.state.best_val, best_loss);

  o.selection = "newest";
  o.out = dir / "bad.json";
  EXPECT_THROW(run_training(tr, o), InputError);
  EXPECT_FALSE(fs::exists(o.out));

  // auto: racer-m trained one-step keeps its lowest-val-loss epoch; with rollouts, closed-loop.
  o.model = "racer-m";
  o.selection = "auto";
  o.out = dir / "m.json";
  const TrainRunResult m = run_training(tr, o);
  EXPECT_EQ(m.meta.at("training").at("selection"), "val-loss");
  for (const auto& e : m.state.history) EXPECT_TRUE(std::isnan(e.score));
  double best_m = std::numeric_limits<double>::infinity();
  for (const auto& e : m.state.history) best_m = std::min(best_m, e.val.total);
  EXPECT_DOUBLE_EQ(m.state.best_val, best_m);
  fs::remove_all(dir);
}

TEST(TrainRunSelection, AutoResolvesPerModelAndExplicitChoicesStand) {
  for (const char* model : {"nn", "pinn", "racer", "racer-past", "racer-mi"}) {
    EXPECT_EQ(resolve_selection("auto", model, 0), "closed-loop") << model;
    EXPECT_EQ(resolve_selection("auto", model, 80), "closed-loop") << model;
  }
  EXPECT_EQ(resolve_selection("auto", "racer-m", 0), "val-loss");
  EXPECT_EQ(resolve_selection("auto", "racer-m", 80), "closed-loop");
  EXPECT_EQ(resolve_selection("closed-loop", "racer-m", 0), "closed-loop");
  EXPECT_EQ(resolve_selection("val-loss", "racer", 80), "val-loss");
  try {
    resolve_selection("best", "nn", 0);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("--select"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace racer
