// racer-train calibrate: fit the physical models (OVRV, IDM, Gipps, ACC) to one or several runs with Ceres,
// with the one-step acceleration objective, the closed-loop trajectory objective or both; report
// the parameters and the fit on the train and test splits; optionally save the model files.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "calibrate/calibrate.h"
#include "calibrate/sumo_vtype.h"
#include "common/atomic_file.h"
#include "cli/cli_common.h"
#include "cli/subcommand.h"
#include "common/error.h"
#include "data/dataset.h"
#include "data/readers.h"
#include "eval/closed_loop.h"
#include "eval/envelope.h"
#include "runtime/model_file.h"

namespace racer::cli {
namespace {

struct CalibrateOptions {
  DataOptions data;
  OutputOptions out;
  std::string model = "ovrv";
  std::string objective = "both";
  std::string save_dir;
  std::string integrator = "paper";
  std::string sumo_vtypes;  // additional file with the fits SUMO has a law for
};

struct Fit {
  CalibrationResult calibration;
  SpansMetrics train, test;
  std::string model_file;
};

std::string params_text(const CalibrationResult& r) {
  std::string out;
  for (std::size_t i = 0; i < r.names.size(); ++i) out += (i ? " " : "") + r.names[i] + "=" + fmt(r.params[i], 4);
  return out;
}

std::string rows_text(const std::vector<RowSpan>& spans) {
  if (spans.size() == 1) return "rows [" + std::to_string(spans[0].lo) + ", " + std::to_string(spans[0].hi) + ")";
  std::size_t n = 0;
  for (const RowSpan& sp : spans) n += sp.size();
  return std::to_string(n) + " rows of " + std::to_string(spans.size()) + " files";
}

void print_table(const std::vector<Fit>& fits, const Runs& runs) {
  const DataSplit& split = runs.split;
  if (runs.files.size() == 1) {
    std::printf("data: %s (%zu rows, dt %.3f s); fitted on train %s, test %s\n\n", runs.files[0].source.c_str(),
                runs.rows(), runs.dt(), rows_text(split.train).c_str(), rows_text(split.test).c_str());
  } else {
    std::printf("data: %s (%zu rows, dt %.3f s), protocol %s; fitted on the train %s, test %s\n\n",
                describe(runs).c_str(), runs.rows(), runs.dt(), to_string(split.protocol).c_str(),
                rows_text(split.train).c_str(), rows_text(split.test).c_str());
  }
  int width = 10;
  for (const Fit& f : fits) width = std::max(width, static_cast<int>(params_text(f.calibration).size()));
  std::printf("%-6s %-10s  %-*s  %-13s %6s %8s\n", "model", "objective", width, "parameters", "fit RMSE", "iters",
              "time s");
  for (const Fit& f : fits) {
    const auto& r = f.calibration;
    const std::string rmse = fmt(r.rmse, 4) + (r.objective == Objective::kAccel ? " m/s2" : " m");
    std::printf("%-6s %-10s  %-*s  %-13s %6d %8s\n", r.kind.c_str(), to_string(r.objective).c_str(), width,
                params_text(r).c_str(), rmse.c_str(), r.iterations, fmt(r.seconds, 3).c_str());
  }
  std::printf("(fit RMSE: the objective's own residual on the train rows; iters: Ceres iterations, all starts)\n\n");
  auto cols = [](const SplitMetrics& m) {
    char buf[128];
    std::snprintf(buf, sizeof buf, "%7s %7s %7s %7s %5s", fmt(m.one_step_accel_rmse, 3).c_str(),
                  fmt(m.closed_loop.accel_rmse, 3).c_str(), fmt(m.closed_loop.speed_rmse, 3).c_str(),
                  fmt(m.closed_loop.spacing_rmse, 3).c_str(), m.closed_loop.crash ? "YES" : "no");
    return std::string(buf);
  };
  std::printf("%-17s | %-36s | %-36s\n", "", "train", "test");
  std::printf("%-6s %-10s | %7s %7s %7s %7s %5s | %7s %7s %7s %7s %5s\n", "model", "objective", "1-step", "CL a",
              "CL v", "CL s", "crash", "1-step", "CL a", "CL v", "CL s", "crash");
  for (const Fit& f : fits) {
    std::printf("%-6s %-10s | %s | %s\n", f.calibration.kind.c_str(), to_string(f.calibration.objective).c_str(),
                cols(f.train.pooled).c_str(), cols(f.test.pooled).c_str());
  }
  std::printf("(RMSE: 1-step and closed-loop (CL) acceleration m/s^2, CL speed m/s, CL spacing m%s)\n",
              runs.files.size() > 1 ? "; over the rows of every file together, one closed loop per file" : "");
  if (split.test.size() > 1) {
    std::printf("\ntest, per file:\n%-6s %-10s  %-44s | %7s %7s %7s %7s %5s\n", "model", "objective", "file", "1-step",
                "CL a", "CL v", "CL s", "crash");
    for (const Fit& f : fits)
      for (const SplitMetrics& m : f.test.per_span) {
        std::printf("%-6s %-10s  %-44s | %s\n", f.calibration.kind.c_str(), to_string(f.calibration.objective).c_str(),
                    std::filesystem::path(m.source).filename().string().c_str(), cols(m).c_str());
      }
  }
}

nlohmann::json spans_json(const std::vector<RowSpan>& spans, const Runs& runs) {
  nlohmann::json j = nlohmann::json::array();
  for (const RowSpan& sp : spans) j.push_back({{"source", runs.file(sp).source}, {"rows", {sp.lo, sp.hi}}});
  return j;
}

nlohmann::json metrics_json(const SpansMetrics& m) {
  nlohmann::json j = to_json(m.pooled);
  if (m.per_span.size() > 1) {
    nlohmann::json per = nlohmann::json::array();
    for (const SplitMetrics& x : m.per_span) per.push_back(to_json(x));
    j["per_file"] = std::move(per);
  }
  return j;
}

int run_calibrate(const CalibrateOptions& o) {
  const std::vector<std::string> kinds =
      o.model == "all" ? physical_model_kinds() : std::vector<std::string>{o.model};
  std::vector<Objective> objectives;
  if (o.objective == "both") {
    objectives = {Objective::kAccel, Objective::kTrajectory};
  } else {
    objectives = {parse_objective(o.objective)};
  }
  CalibrationOptions copt;
  copt.integrator = parse_integrator(o.integrator);
  ClosedLoopOptions eopt;
  eopt.integrator = copt.integrator;

  // Refuse before the work, not after it, if an output exists.
  auto model_path = [&](const std::string& kind, Objective obj) {
    return (std::filesystem::path(o.save_dir) / (kind + "_" + to_string(obj) + ".json")).string();
  };
  if (!o.out.json_path.empty() && o.out.json_path != "-") check_can_write(o.out.json_path, o.out.overwrite());
  if (!o.save_dir.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(o.save_dir, ec);
    if (ec) throw InputError(o.save_dir, 0, "--save-dir", "cannot create the folder: " + ec.message());
    for (const auto& kind : kinds) {
      for (Objective obj : objectives) check_can_write(model_path(kind, obj), o.out.overwrite());
    }
  }

  if (!o.sumo_vtypes.empty()) {
    check_can_write(o.sumo_vtypes, o.out.overwrite());
    if (std::none_of(kinds.begin(), kinds.end(), has_sumo_vtype)) {
      throw InputError("", 0, "--sumo-vtypes", "SUMO has a car-following law of its own only for acc and idm, not " + o.model);
    }
  }
  const Runs runs = load_runs(o.data);
  const int k = runs.k;

  std::vector<Fit> fits;
  for (const auto& kind : kinds) {
    for (Objective obj : objectives) {
      Fit f{calibrate(kind, obj, runs, copt), {}, {}, {}};
      f.train = evaluate_spans(*f.calibration.model, runs, runs.split.train, "train", eopt);
      f.test = evaluate_spans(*f.calibration.model, runs, runs.split.test, "test", eopt);
      fits.push_back(std::move(f));
    }
  }
  print_table(fits, runs);

  nlohmann::json data_json{{"source", describe(runs)}, {"fingerprint", fingerprint(runs)}, {"rows", runs.rows()},
                           {"dt", runs.dt()}};
  if (runs.files.size() > 1 || runs.split.protocol != SplitProtocol::kPerFile) {
    data_json["protocol"] = to_string(runs.split.protocol);
    data_json["train_rows"] = spans_json(runs.split.train, runs);
    data_json["test_rows"] = spans_json(runs.split.test, runs);
  }
  // One file keeps the [0, train_end) form of the model files made before several runs existed.
  const nlohmann::json train_rows = runs.split.train.size() == 1
                                        ? nlohmann::json{runs.split.train[0].lo, runs.split.train[0].hi}
                                        : spans_json(runs.split.train, runs);
  nlohmann::json results = nlohmann::json::array();
  for (Fit& f : fits) {
    nlohmann::json metrics{{"train", metrics_json(f.train)}, {"test", metrics_json(f.test)}};
    if (!o.save_dir.empty()) {
      f.model_file = model_path(f.calibration.kind, f.calibration.objective);
      nlohmann::json calib = f.calibration.to_json();
      calib.erase("starts");
      const nlohmann::json meta{
          {"created_by", "racer-train calibrate 0.1.0"},
          {"data", data_json},
          {"training",
           {{"method", "ceres"},
            {"objective", to_string(f.calibration.objective)},
            {"integrator", to_string(copt.integrator)},
            {"accel_interval_s", k * runs.dt()},
            {"train_rows", train_rows},
            {"cost", f.calibration.cost},
            {"rmse", f.calibration.rmse},
            {"iterations", f.calibration.iterations},
            {"seconds", f.calibration.seconds}}},
          // The states the fit saw: racer-sumo feeds the law through them and hands over beyond.
          {"envelope", training_envelope(runs)},
          {"metrics", metrics}};
      save_model(f.model_file, *f.calibration.model, meta, o.out.overwrite());
      std::printf("saved %s\n", f.model_file.c_str());
    }
    results.push_back({{"calibration", f.calibration.to_json()},
                       {"metrics", metrics},
                       {"model_file", f.model_file.empty() ? nlohmann::json(nullptr) : nlohmann::json(f.model_file)}});
  }
  if (!o.sumo_vtypes.empty()) {
    std::string vtypes;
    for (const Fit& f : fits) {
      if (!has_sumo_vtype(f.calibration.kind)) continue;
      const std::string id = f.calibration.kind + "_" + to_string(f.calibration.objective);
      vtypes += "    " + sumo_vtype_xml(f.calibration.kind, f.calibration.model->params_json(), id) + "\n";
    }
    write_file_atomically(o.sumo_vtypes,
                          sumo_additional_xml(vtypes, "racer-train calibrate on " + describe(runs) +
                                                          " (fingerprint " + fingerprint(runs) + ")"),
                          o.out.overwrite());
    std::printf("saved %s (SUMO vTypes: use them in a route file's vehicles or with --additional-files)\n",
                o.sumo_vtypes.c_str());
  }
  nlohmann::json doc{{"command", "calibrate"},
                     {"data", data_json},
                     {"accel_interval_s", k * runs.dt()},
                     {"integrator", to_string(copt.integrator)},
                     {"results", results}};
  if (runs.files.size() == 1 && runs.split.protocol == SplitProtocol::kPerFile) {
    const RowSpan& te = runs.split.test[0];
    doc["split"] = {{"train_end", runs.split.train[0].hi}, {"val_end", te.lo}, {"n", te.hi}};
  }
  emit_json(o.out, doc);
  return 0;
}

const Subcommand kCalibrate{
    "calibrate",
    "Fit physical models (OVRV, IDM, Gipps, ACC) to one or several runs with Ceres and report their fit",
    [](CLI::App& app) {
      auto o = std::make_shared<CalibrateOptions>();
      add_data_options(app, o->data);
      app.add_option("--model", o->model,
                     "Which model: ovrv (paper §5.1, a = k1(s-eta-tau v) + k2 r), idm, gipps, acc (a\n"
                     "constant-time-gap ACC with a set speed and collision avoidance, under plausibility\n"
                     "bounds from the data; models/acc.h), or all")
          ->check(CLI::IsMember({"ovrv", "idm", "gipps", "acc", "all"}));
      app.add_option("--objective", o->objective,
                     "accel: least squares of the one-step acceleration (the paper's);\n"
                     "trajectory: least squares of the spacing error of one closed-loop run over the\n"
                     "training rows (Punzo & Montanino); both (default): fit and report each")
          ->check(CLI::IsMember({"accel", "trajectory", "both"}));
      app.add_option("--save-dir", o->save_dir,
                     "Save each fit as a model file <DIR>/<model>_<objective>.json (for 'evaluate'\n"
                     "and the SUMO controller)");
      app.add_option("--integrator", o->integrator,
                     "Closed-loop step: paper (explicit Euler, spacing moves with the old speeds; the\n"
                     "default) or sumo (SUMO's default update, positions move with the new speeds)")
          ->check(CLI::IsMember({"paper", "sumo"}));
      app.add_option("--sumo-vtypes", o->sumo_vtypes,
                     "Also write the acc and idm fits as SUMO vTypes (carFollowModel ACC / IDM with the\n"
                     "calibrated parameters) into this additional file, ids <model>_<objective>");
      add_output_options(app, o->out);
      app.footer(
          "Rows are split 80/10/10 in time order in every file; models are fitted on the first 80% of\n"
          "all files together and the fit is reported on the train and the last 10% (test) rows, both\n"
          "as one-step and closed-loop RMSE (one closed loop per file). With --test-files the models are\n"
          "fitted on the other files (their first 90%) and reported on every row of the test files.\n"
          "Example: racer-train calibrate data.csv --model all --save-dir models");
      return std::function<int()>([o] { return run_calibrate(*o); });
    },
    /*order=*/20};

}  // namespace
}  // namespace racer::cli
