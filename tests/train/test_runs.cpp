// Several runs of one car (data/dataset.h): windows, normalisation, rollouts and calibration never
// read across a file boundary, and with leave-runs-out nothing of a held-out test file reaches
// training, validation, the normalisation or the calibrated physics; nor does a whole validation
// run (--val-files) reach training, the normalisation or the physics.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include <unistd.h>

#include "calibrate/calibrate.h"
#include "common/error.h"
#include "data/dataset.h"
#include "eval/closed_loop.h"
#include "models/ovrv.h"
#include "runtime/model_file.h"
#include "runtime/net_test_util.h"
#include "train/rollout_loss.h"
#include "train/train_run.h"
#include "train/windows.h"
#include "train_fixtures.h"

namespace racer {
namespace {

namespace fs = std::filesystem;

// File f of a car: an OVRV follower whose spacing is shifted by 1000 f m, so every row tells which
// file it came from (a window or change crossing files would mix two bands).
Trajectory run_of(std::size_t f, std::size_t n, std::uint64_t seed) {
  Trajectory tr = test::ovrv_trajectory(n, seed);
  for (double& s : tr.s) s += 1000.0 * static_cast<double>(f);
  tr.source = "run" + std::to_string(f);
  return tr;
}
std::size_t band(double s) { return static_cast<std::size_t>(s / 1000.0); }

std::vector<Trajectory> three_runs() { return {run_of(0, 700, 1), run_of(1, 431, 2), run_of(2, 913, 3)}; }

TEST(Runs, PerFileSplitIsEightyTenTenInsideEveryFile) {
  const Runs runs = make_runs(three_runs(), 0.1);
  ASSERT_EQ(runs.split.train.size(), 3u);
  for (std::size_t f = 0; f < 3; ++f) {
    const SplitRows want = chronological_split(runs.files[f].size());
    EXPECT_EQ(runs.split.train[f].file, f);
    EXPECT_EQ(runs.split.train[f].lo, 0u);
    EXPECT_EQ(runs.split.train[f].hi, want.train_end);
    EXPECT_EQ(runs.split.val[f].lo, want.train_end);
    EXPECT_EQ(runs.split.val[f].hi, want.val_end);
    EXPECT_EQ(runs.split.test[f].lo, want.val_end);
    EXPECT_EQ(runs.split.test[f].hi, runs.files[f].size());
  }
  // One file, split per file: the fingerprint of the file itself (older model files still match).
  EXPECT_EQ(fingerprint(make_runs({runs.files[0]}, 0.1)), fingerprint(runs.files[0]));
  EXPECT_NE(fingerprint(runs), fingerprint(make_runs(three_runs(), 0.1, {false, false, true})));
}

// The acceptance test of the per-file split: every window of every split is rows of ONE file, in
// that file's own span of the split. Were the files concatenated before windowing, the windows
// straddling a boundary would mix two spacing bands and fail here.
TEST(Runs, PerFileSplitNeverLetsAWindowCrossFiles) {
  for (const bool increments : {false, true}) {
    const Runs runs = make_runs(three_runs(), 0.3);  // k = 3: the target reaches 3 rows ahead too
    NetSpec spec;
    spec.seq_len = 10;
    spec.seq_increments = increments;
    const TrainingData d = prepare_training_data(runs, spec, nullptr);
    const int h = spec.history_length();
    const std::pair<const SplitWindows*, const std::vector<RowSpan>*> splits[] = {
        {&d.train, &runs.split.train}, {&d.val, &runs.split.val}, {&d.test, &runs.split.test}};
    for (const auto& [w, spans] : splits) {
      std::size_t expected = 0;
      for (const RowSpan& sp : *spans) expected += sp.size() - static_cast<std::size_t>(h) + 1 - 3;
      ASSERT_EQ(w->ends.size(), expected);  // every complete window of every span, nothing more
      ASSERT_EQ(w->batch.seq.rows(), static_cast<Eigen::Index>(expected));
      for (std::size_t i = 0; i < w->ends.size(); ++i) {
        const WindowEnd e = w->ends[i];
        const RowSpan& sp = *std::find_if(spans->begin(), spans->end(), [&](const RowSpan& x) { return x.file == e.file; });
        ASSERT_GE(e.row + 1, sp.lo + static_cast<std::size_t>(h)) << "window starts before its span";
        ASSERT_LT(e.row + 3, sp.hi) << "the target reaches past its span";
        const Trajectory& tr = runs.files[e.file];
        for (int j = 0; j < h; ++j) {
          const double s = w->batch.seq(static_cast<Eigen::Index>(i), 4 * j);
          ASSERT_EQ(band(s), e.file) << "window " << i << " mixes files";
          ASSERT_EQ(s, tr.s[e.row + 1 - static_cast<std::size_t>(h) + static_cast<std::size_t>(j)]);
        }
        ASSERT_DOUBLE_EQ(w->batch.target(static_cast<Eigen::Index>(i)), (tr.v[e.row + 3] - tr.v[e.row]) / 0.3);
      }
    }
    // The spacing statistics are over all train rows of the three files; the change statistics
    // over consecutive rows of one file only (a change from one file's last row to the next file's
    // first would be ~1000 m and blow up the std).
    double sum = 0;
    std::size_t n = 0;
    for (const RowSpan& sp : runs.split.train)
      for (std::size_t i = sp.lo; i < sp.hi; ++i, ++n) sum += runs.files[sp.file].s[i];
    EXPECT_NEAR(spec.seq_mean[0], sum / static_cast<double>(n), 1e-9);
    if (increments) {
      EXPECT_LT(spec.inc_std[0], 1.0);
    }
  }
}

TEST(Runs, RolloutsStayInsideOneFile) {
  const Runs runs = make_runs(three_runs(), 0.1);
  RolloutSet set;
  for (const RowSpan& sp : runs.split.train) set.append(runs.files[sp.file].s, runs.files[sp.file].v, runs.files[sp.file].vl, sp.lo, sp.hi);
  const int h = 11, K = 40;
  for (std::uint64_t seed = 0; seed < 20; ++seed) {
    for (const std::size_t i0 : draw_rollout_starts(set, h, K, 16, seed, 1, 0)) {
      ASSERT_TRUE(set.valid_start(i0, h, K));
      // The window and the K steps: one spacing band.
      const std::size_t b = band(set.s[i0 + 1 - h]);
      for (std::size_t j = i0 + 1 - h; j <= i0 + K; ++j) ASSERT_EQ(band(set.s[j]), b) << "start " << i0;
    }
  }
  // A start whose window or steps would cross into the next file is not valid.
  const std::size_t end0 = runs.split.train[0].hi;
  EXPECT_FALSE(set.valid_start(end0 - 1 - K + 1, h, K));
  EXPECT_TRUE(set.valid_start(end0 - 1 - K, h, K));
  EXPECT_FALSE(set.valid_start(end0 + h - 2, h, K));
}

TEST(Runs, TrajectoryCalibrationRunsOneClosedLoopPerFile) {
  // Two runs of one OVRV law: started from each file's own true state, the law reproduces both
  // exactly. One closed loop through both would carry the first run's end state into the second
  // (a jump in spacing and speed) and no parameters would fit.
  const OvrvParams law{0.2, 0.4, 4.0, 1.2};
  const Trajectory a = test::ovrv_trajectory(800, 4, law), b = test::ovrv_trajectory(600, 5, law);
  const Runs runs = make_runs({a, b}, 0.1);
  const CalibrationResult fit = calibrate("ovrv", Objective::kTrajectory, runs);
  EXPECT_EQ(fit.residuals, (runs.split.train[0].size() - 10) + (runs.split.train[1].size() - 10));
  EXPECT_LT(fit.rmse, 1e-3);
  EXPECT_NEAR(fit.params[0], law.k1, 1e-3);
  EXPECT_NEAR(fit.params[3], law.tau, 1e-2);
}

// Leave runs out: replacing the held-out file by wholly different data changes nothing that
// training sees: not the windows, not the normalisation, not the PINN's calibrated OVRV, not the
// closed-loop selection, not the trained weights; only the test figures move.
TEST(Runs, LeaveRunsOutNeverLetsATestFileReachTrainingOrNormalisation) {
  const std::vector<bool> held{false, true, false};
  std::vector<Trajectory> one = three_runs(), other = three_runs();
  other[1] = test::ovrv_trajectory(517, 99, OvrvParams{0.05, 0.9, 9.0, 2.5});  // another length, law and band
  for (double& s : other[1].s) s += 1000.0;
  other[1].source = one[1].source;
  const Runs r1 = make_runs(one, 0.1, held), r2 = make_runs(other, 0.1, held);
  ASSERT_EQ(r1.split.test.size(), 1u);
  EXPECT_EQ(r1.split.test[0].file, 1u);
  EXPECT_EQ(r1.split.test[0].lo, 0u);
  EXPECT_EQ(r1.split.test[0].hi, 431u);  // every row of the test file
  for (const auto* spans : {&r1.split.train, &r1.split.val})
    for (const RowSpan& sp : *spans) EXPECT_NE(sp.file, 1u);
  EXPECT_EQ(r1.split.train[0].hi, 630u);  // 90 % of 700 trains, the rest validates
  EXPECT_EQ(r1.split.val[0].hi, 700u);

  NetSpec s1, s2;
  s1.seq_len = s2.seq_len = 5;
  const TrainingData d1 = prepare_training_data(r1, s1, nullptr), d2 = prepare_training_data(r2, s2, nullptr);
  EXPECT_EQ(s1.seq_mean, s2.seq_mean);
  EXPECT_EQ(s1.seq_std, s2.seq_std);
  EXPECT_EQ(s1.phy_std, s2.phy_std);
  EXPECT_EQ(d1.train.batch.seq, d2.train.batch.seq);
  EXPECT_EQ(d1.val.batch.seq, d2.val.batch.seq);
  EXPECT_NE(d1.test.batch.seq.rows(), d2.test.batch.seq.rows());
  for (const WindowEnd& e : d1.train.ends) EXPECT_NE(e.file, 1u);

  const fs::path dir = fs::temp_directory_path() / ("racer_runs_" + std::to_string(getpid()));
  fs::create_directories(dir);
  auto train = [&](const Runs& runs, const std::string& name) {
    TrainRunOptions o;
    // Off: the files' spacings are offset by 1000 m per run to tell them apart, where no ACC law is
    // identified; this test is about the rows training reads.
    o.blend = false;
    o.model = "pinn";  // the OVRV it blends with is calibrated on the train rows too
    o.physics = "ovrv";
    o.arch = test::small_spec(1, 6, 5, 6, 6, true);
    o.train.max_epochs = 3;
    o.train.patience = 10;
    o.train.threads = 1;
    o.selection = "closed-loop";  // on the validation rows
    o.out = dir / name;
    o.force = true;
    return run_training(runs, o);
  };
  const TrainRunResult a = train(r1, "a.json"), b = train(r2, "b.json");
  const LoadedModel ma = load_model(dir / "a.json"), mb = load_model(dir / "b.json");
  EXPECT_EQ(ma.model->params_json(), mb.model->params_json());
  EXPECT_EQ(a.meta["training"]["pinn_physics"], b.meta["training"]["pinn_physics"]);
  EXPECT_EQ(a.meta["envelope"], b.meta["envelope"]);
  // Every epoch's train and validation loss and closed-loop score (its wall time aside).
  auto without_times = [](nlohmann::json h) {
    for (auto& e : h) e.erase("seconds");
    return h;
  };
  EXPECT_EQ(without_times(a.meta["history"]), without_times(b.meta["history"]));
  EXPECT_NE(a.meta["metrics"]["onestep_accel_rmse_test"], b.meta["metrics"]["onestep_accel_rmse_test"]);
  EXPECT_EQ(a.meta["data"]["protocol"], "leave-runs-out");
  EXPECT_EQ(a.meta["data"]["files"][1]["role"], "test");
  fs::remove_all(dir);
}

// Whole validation runs: they validate on every row (one span from row 0, one closed loop each),
// the other non-test files train on every row, and nothing of a validation run reaches training:
// replacing it by wholly different data leaves the train windows, the normalisation, the
// calibrated physics of racer-phys, its envelope and every epoch's training loss bit-identical,
// while the validation windows (what selects the model) are the new file's.
TEST(Runs, ValidationRunsNeverReachTrainingOrNormalisation) {
  const std::vector<bool> test{false, false, true}, val{true, false, false};
  std::vector<Trajectory> one = three_runs(), other = three_runs();
  other[0] = test::ovrv_trajectory(655, 77, OvrvParams{0.05, 0.9, 9.0, 2.5});  // another length, law and band
  for (double& s : other[0].s) s += 3000.0;
  other[0].source = one[0].source;
  const Runs r1 = make_runs(one, 0.1, test, true, val), r2 = make_runs(other, 0.1, test, true, val);
  ASSERT_EQ(r1.split.val.size(), 1u);
  EXPECT_EQ(r1.split.val[0].file, 0u);
  EXPECT_EQ(r1.split.val[0].lo, 0u);
  EXPECT_EQ(r1.split.val[0].hi, 700u);  // every row of the validation run
  ASSERT_EQ(r1.split.train.size(), 1u);
  EXPECT_EQ(r1.split.train[0].file, 1u);
  EXPECT_EQ(r1.split.train[0].lo, 0u);
  EXPECT_EQ(r1.split.train[0].hi, 431u);  // every row of the run that trains, no 90/10 cut
  ASSERT_EQ(r1.split.test.size(), 1u);
  EXPECT_EQ(r1.split.test[0].file, 2u);
  EXPECT_EQ(file_role(r1.split, 0), "validation");
  EXPECT_EQ(file_role(r1.split, 1), "train");
  EXPECT_EQ(file_role(r1.split, 2), "test");
  EXPECT_NE(fingerprint(r1), fingerprint(make_runs(one, 0.1, test)));  // the split is part of the data's identity
  EXPECT_NE(describe(r1).find("(1 held out for test, 1 for validation)"), std::string::npos) << describe(r1);

  NetSpec s1, s2;
  s1.seq_len = s2.seq_len = 5;
  s1.seq_increments = s2.seq_increments = true;
  const TrainingData d1 = prepare_training_data(r1, s1, nullptr), d2 = prepare_training_data(r2, s2, nullptr);
  EXPECT_EQ(s1.seq_mean, s2.seq_mean);
  EXPECT_EQ(s1.seq_std, s2.seq_std);
  EXPECT_EQ(s1.inc_std, s2.inc_std);
  EXPECT_EQ(d1.train.batch.seq, d2.train.batch.seq);
  for (const WindowEnd& e : d1.train.ends) EXPECT_EQ(e.file, 1u);
  for (const WindowEnd& e : d1.val.ends) EXPECT_EQ(e.file, 0u);
  EXPECT_NE(d1.val.batch.seq.rows(), d2.val.batch.seq.rows());  // the validation windows are the new run's
  EXPECT_EQ(training_envelope(r1), training_envelope(r2));
  const CalibrationResult c1 = calibrate("ovrv", Objective::kTrajectory, r1),
                          c2 = calibrate("ovrv", Objective::kTrajectory, r2);
  EXPECT_EQ(c1.params, c2.params);

  const fs::path dir = fs::temp_directory_path() / ("racer_val_runs_" + std::to_string(getpid()));
  fs::create_directories(dir);
  auto train = [&](const Runs& runs, const std::string& name) {
    TrainRunOptions o;
    // Off: the files' spacings are offset by 1000 m per run to tell them apart, where no ACC law is
    // identified; this test is about the rows training reads.
    o.blend = false;
    o.model = "racer-phys";  // its physics is calibrated on the train rows, its gate on their envelope
    o.arch = test::small_spec(1, 6, 5, 6, 6, false);
    o.train.max_epochs = 3;
    o.train.patience = 10;
    o.train.threads = 1;
    o.out = dir / name;
    o.force = true;
    return run_training(runs, o);
  };
  const TrainRunResult a = train(r1, "a.json"), b = train(r2, "b.json");
  EXPECT_EQ(a.meta["training"]["physics"], b.meta["training"]["physics"]);
  ASSERT_EQ(a.state.history.size(), b.state.history.size());
  for (std::size_t i = 0; i < a.state.history.size(); ++i) {
    EXPECT_EQ(a.state.history[i].train.total, b.state.history[i].train.total) << "epoch " << i + 1;
    EXPECT_NE(a.state.history[i].score, b.state.history[i].score) << "epoch " << i + 1;  // selected on its own run
  }
  EXPECT_EQ(a.state.params, b.state.params);  // the last epoch's weights: training never read the validation run
  EXPECT_EQ(a.meta["data"]["files"][0]["role"], "validation");
  fs::remove_all(dir);
}

TEST(Runs, BadValidationRunsAreInputErrorsNamingTheFileOrOption) {
  const std::vector<Trajectory> files = three_runs();
  auto refused = [&](const std::vector<bool>& test, const std::vector<bool>& val, const std::string& file,
                     const std::string& what) {
    try {
      make_runs(files, 0.1, test, true, val);
      ADD_FAILURE() << "accepted: " << what;
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), file) << e.what();
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  refused({false, true, false}, {false, true, false}, "run1", "also a test file");
  refused({false, false, true}, {true, true, false}, "", "leave at least one run to train on");
  refused({}, {true, false, false}, "", "needs --test-files");
  refused({false, false, true}, {false, false, false}, "", "none of the data files is a validation file");
  // evaluate trains nothing: a validation run next to the test runs is no error there.
  EXPECT_NO_THROW(make_runs(files, 0.1, {false, true, true}, /*need_train=*/false, {true, false, false}));
  // A validation run too short for one window is named.
  std::vector<Trajectory> with_short = files;
  with_short[0] = run_of(0, 9, 2);  // fewer rows than the 10-row window
  with_short[0].source = "short_val.csv";
  NetSpec spec;
  spec.seq_len = 10;
  try {
    prepare_training_data(make_runs(with_short, 0.1, {false, false, true}, true, {true, false, false}), spec, nullptr);
    ADD_FAILURE() << "a validation run without a window accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "short_val.csv");
    EXPECT_NE(std::string(e.what()).find("too short"), std::string::npos) << e.what();
  }
}

TEST(Runs, BadSetsAreInputErrorsNamingTheFile) {
  std::vector<Trajectory> files = three_runs();
  Trajectory slow = files[2];
  slow.dt = 1.0;
  slow.source = "one_hz.csv";
  for (std::size_t i = 0; i < slow.t.size(); ++i) slow.t[i] = static_cast<double>(i);
  try {
    make_runs({files[0], slow}, 1.0);
    ADD_FAILURE() << "mixed time steps accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "one_hz.csv");
    EXPECT_NE(std::string(e.what()).find("time step"), std::string::npos) << e.what();
  }
  EXPECT_THROW(make_runs(files, 0.1, {true, true, true}), InputError);    // nothing left to train on
  EXPECT_THROW(make_runs(files, 0.1, {false, false, false}), InputError);  // --test-files matched none
  EXPECT_NO_THROW(make_runs(files, 0.1, {true, true, true}, /*need_train=*/false));  // evaluate
  // A file too short for a window in one of its splits: named.
  files[1] = run_of(1, 40, 2);
  files[1].source = "short.csv";
  NetSpec spec;
  spec.seq_len = 10;
  try {
    prepare_training_data(make_runs(files, 0.1), spec, nullptr);
    ADD_FAILURE() << "a file without a window accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "short.csv");
    EXPECT_NE(std::string(e.what()).find("too short"), std::string::npos) << e.what();
  }
}

TEST(Runs, PooledClosedLoopIsOverEveryFilesRows) {
  const Runs runs = make_runs(three_runs(), 0.1);
  const OvrvModel law(OvrvParams{0.15, 0.35, 4.0, 1.1});  // not the data's law: a nonzero error
  const SpansMetrics m = evaluate_spans(law, runs, runs.split.test, "test");
  ASSERT_EQ(m.per_span.size(), 3u);
  double sq = 0;
  std::size_t n = 0;
  for (const SplitMetrics& x : m.per_span) {
    EXPECT_EQ(x.source, runs.files[&x - m.per_span.data()].source);
    sq += x.closed_loop.spacing_rmse * x.closed_loop.spacing_rmse * static_cast<double>(x.closed_loop.steps);
    n += x.closed_loop.steps;
  }
  EXPECT_EQ(m.pooled.closed_loop.steps, n);
  EXPECT_NEAR(m.pooled.closed_loop.spacing_rmse, std::sqrt(sq / static_cast<double>(n)), 1e-12);
  EXPECT_GT(m.pooled.closed_loop.spacing_rmse, 0.0);
  EXPECT_EQ(closed_loop_spans(law, runs, runs.split.test).spacing_rmse, m.pooled.closed_loop.spacing_rmse);
}

}  // namespace
}  // namespace racer
