// racer-train calibrate: fit the physical models (OVRV, IDM, Gipps) to one trajectory with Ceres,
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
#include "cli/cli_common.h"
#include "cli/subcommand.h"
#include "common/error.h"
#include "data/dataset.h"
#include "data/readers.h"
#include "eval/closed_loop.h"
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
};

struct Fit {
  CalibrationResult calibration;
  SplitMetrics train, test;
  std::string model_file;
};

std::string params_text(const CalibrationResult& r) {
  std::string out;
  for (std::size_t i = 0; i < r.names.size(); ++i) out += (i ? " " : "") + r.names[i] + "=" + fmt(r.params[i], 4);
  return out;
}

void print_table(const std::vector<Fit>& fits, const Trajectory& d, const SplitRows& split) {
  std::printf("data: %s (%zu rows, dt %.3f s); fitted on train rows [0, %zu), test rows [%zu, %zu)\n\n",
              d.source.c_str(), d.size(), d.dt, split.train_end, split.val_end, split.n);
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
  std::printf("%-17s | %-36s | %-36s\n", "", "train", "test");
  std::printf("%-6s %-10s | %7s %7s %7s %7s %5s | %7s %7s %7s %7s %5s\n", "model", "objective", "1-step", "CL a",
              "CL v", "CL s", "crash", "1-step", "CL a", "CL v", "CL s", "crash");
  for (const Fit& f : fits) {
    auto cols = [](const SplitMetrics& m) {
      char buf[128];
      std::snprintf(buf, sizeof buf, "%7s %7s %7s %7s %5s", fmt(m.one_step_accel_rmse, 3).c_str(),
                    fmt(m.closed_loop.accel_rmse, 3).c_str(), fmt(m.closed_loop.speed_rmse, 3).c_str(),
                    fmt(m.closed_loop.spacing_rmse, 3).c_str(), m.closed_loop.crash ? "YES" : "no");
      return std::string(buf);
    };
    std::printf("%-6s %-10s | %s | %s\n", f.calibration.kind.c_str(), to_string(f.calibration.objective).c_str(),
                cols(f.train).c_str(), cols(f.test).c_str());
  }
  std::printf("(RMSE: 1-step and closed-loop (CL) acceleration m/s^2, CL speed m/s, CL spacing m)\n");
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

  const Trajectory d = load_trajectory(o.data);
  const int k = target_steps(d, o.data.accel_interval_s);
  const std::vector<double> a = target_acceleration(d, k);
  const SplitRows split = chronological_split(d.size());
  const std::string fp = fingerprint(d);

  std::vector<Fit> fits;
  for (const auto& kind : kinds) {
    for (Objective obj : objectives) {
      Fit f{calibrate(kind, obj, d, a, k, 0, split.train_end, copt), {}, {}, {}};
      f.train = evaluate_split(*f.calibration.model, d, a, k, "train", 0, split.train_end, eopt);
      f.test = evaluate_split(*f.calibration.model, d, a, k, "test", split.val_end, split.n, eopt);
      fits.push_back(std::move(f));
    }
  }
  print_table(fits, d, split);

  const nlohmann::json data_json{{"source", d.source}, {"fingerprint", fp}, {"rows", d.size()}, {"dt", d.dt}};
  nlohmann::json results = nlohmann::json::array();
  for (Fit& f : fits) {
    nlohmann::json metrics{{"train", to_json(f.train)}, {"test", to_json(f.test)}};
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
            {"accel_interval_s", k * d.dt},
            {"train_rows", {0, split.train_end}},
            {"cost", f.calibration.cost},
            {"rmse", f.calibration.rmse},
            {"iterations", f.calibration.iterations},
            {"seconds", f.calibration.seconds}}},
          // The states the fit saw: racer-sumo feeds the law through them and hands over beyond.
          {"envelope", training_envelope(d, split.train_end)},
          {"metrics", metrics}};
      save_model(f.model_file, *f.calibration.model, meta, o.out.overwrite());
      std::printf("saved %s\n", f.model_file.c_str());
    }
    results.push_back({{"calibration", f.calibration.to_json()},
                       {"metrics", metrics},
                       {"model_file", f.model_file.empty() ? nlohmann::json(nullptr) : nlohmann::json(f.model_file)}});
  }
  emit_json(o.out, {{"command", "calibrate"},
                    {"data", data_json},
                    {"accel_interval_s", k * d.dt},
                    {"split", {{"train_end", split.train_end}, {"val_end", split.val_end}, {"n", split.n}}},
                    {"integrator", to_string(copt.integrator)},
                    {"results", results}});
  return 0;
}

const Subcommand kCalibrate{
    "calibrate",
    "Fit physical models (OVRV, IDM, Gipps) to a trajectory with Ceres and report their fit",
    [](CLI::App& app) {
      auto o = std::make_shared<CalibrateOptions>();
      add_data_options(app, o->data);
      app.add_option("--model", o->model,
                     "Which model: ovrv (paper §5.1, a = k1(s-eta-tau v) + k2 r), idm, gipps, or all")
          ->check(CLI::IsMember({"ovrv", "idm", "gipps", "all"}));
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
      add_output_options(app, o->out);
      app.footer(
          "Rows are split 80/10/10 in time order; models are fitted on the first 80% and the fit is\n"
          "reported on the train and the last 10% (test) rows, both as one-step and closed-loop\n"
          "RMSE. Example: racer-train calibrate data.csv --model all --save-dir models");
      return std::function<int()>([o] { return run_calibrate(*o); });
    },
    /*order=*/20};

}  // namespace
}  // namespace racer::cli
