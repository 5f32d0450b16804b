// racer-train evaluate: run a saved model as the follower's controller (closed loop, paper §6.1)
// on the test split of a trajectory, with the PyTorch reference's protocol, and report how it did.
#include <algorithm>
#include <cstdio>
#include <memory>
#include <string>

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

struct EvaluateOptions {
  DataOptions data;
  OutputOptions out;
  std::string model_path;
  std::string integrator = "paper";
  std::string envelope = "off";
  std::string trace_path;
};

int run_evaluate(const EvaluateOptions& o) {
  if (!o.out.json_path.empty() && o.out.json_path != "-") check_can_write(o.out.json_path, o.out.overwrite());
  if (!o.trace_path.empty()) check_can_write(o.trace_path, o.out.overwrite());
  ClosedLoopOptions eopt;
  eopt.integrator = parse_integrator(o.integrator);
  eopt.keep_trace = !o.trace_path.empty();

  const LoadedModel loaded = load_model(o.model_path);
  if (o.envelope == "model") eopt.envelope = EnvelopePolicy(Envelope::from_meta(loaded.meta, o.model_path));
  const Trajectory d = load_trajectory(o.data);
  const int k = target_steps(d, o.data.accel_interval_s);
  const std::vector<double> a = target_acceleration(d, k);
  const SplitRows split = chronological_split(d.size());
  const SplitMetrics m = evaluate_split(*loaded.model, d, a, k, "test", split.val_end, split.n, eopt);
  const ClosedLoopResult& cl = m.closed_loop;

  std::printf("model: %s (%s)\ndata:  %s, test rows [%zu, %zu), %d rows of true history, integrator %s\n\n",
              o.model_path.c_str(), loaded.model->kind().c_str(), d.source.c_str(), split.val_end, split.n, cl.warmup,
              cl.integrator.c_str());
  std::printf("  one-step accel RMSE      %s m/s^2\n", fmt(m.one_step_accel_rmse, 4).c_str());
  std::printf("  closed-loop accel RMSE   %s m/s^2\n", fmt(cl.accel_rmse, 4).c_str());
  std::printf("  closed-loop speed RMSE   %s m/s\n", fmt(cl.speed_rmse, 4).c_str());
  std::printf("  closed-loop spacing RMSE %s m\n", fmt(cl.spacing_rmse, 4).c_str());
  std::printf("  min spacing              %s m\n", fmt(cl.min_spacing, 3).c_str());
  if (cl.crash) {
    std::printf("  CRASH                    first at t = %s s (spacing <= 0; the simulation carried on)\n",
                fmt(cl.crash_time_s, 1).c_str());
  } else {
    std::printf("  crash                    no\n");
  }
  std::printf("  steps                    %zu\n", cl.steps);
  if (cl.envelope_policy) {
    const double calls = static_cast<double>(std::max<std::size_t>(cl.steps, 1));
    std::printf("  envelope policy          %s; current state clamped in %.1f %% of steps, outside the\n"
                "                           hand-over bounds (SUMO's driver layer would take over) in %.1f %%\n",
                cl.envelope.from_model ? "the model file's training envelope" : "no envelope in the model file (wide defaults)",
                100.0 * static_cast<double>(cl.envelope_clamped) / calls,
                100.0 * static_cast<double>(cl.envelope_handover) / calls);
  }
  if (cl.nonfinite_accel > 0) {
    std::printf("  WARNING: %zu steps had a non-finite acceleration, applied as 0\n", cl.nonfinite_accel);
  }
  if (!o.trace_path.empty()) {
    write_file_atomically(o.trace_path, trace_csv(cl.trace), o.out.overwrite());
    std::printf("trace: %s\n", o.trace_path.c_str());
  }
  nlohmann::json result = to_json(m);
  emit_json(o.out, {{"command", "evaluate"},
                    {"model", {{"file", o.model_path}, {"kind", loaded.model->kind()}}},
                    {"data", {{"source", d.source}, {"fingerprint", fingerprint(d)}, {"rows", d.size()}}},
                    {"accel_interval_s", k * d.dt},
                    {"result", result}});
  return 0;
}

const Subcommand kEvaluate{
    "evaluate",
    "Run a saved model as the follower's controller on the test split (closed loop) and report",
    [](CLI::App& app) {
      auto o = std::make_shared<EvaluateOptions>();
      add_data_options(app, o->data);
      app.add_option("--model", o->model_path, "Model file written by 'calibrate --save-dir' or 'train'")
          ->required()
          ->check(CLI::ExistingFile);
      app.add_option("--integrator", o->integrator,
                     "Closed-loop step: paper (explicit Euler, spacing moves with the old speeds; the\n"
                     "default, as the paper and the reference) or sumo (SUMO's default update)")
          ->check(CLI::IsMember({"paper", "sumo"}));
      app.add_option("--envelope", o->envelope,
                     "off (the paper's protocol, default) or model: feed the model through its file's\n"
                     "training envelope with racer-sumo's policy (s, v, r each clamped, vl = v + r), as in\n"
                     "SUMO, and count the steps where SUMO's driver layer would hand the car over")
          ->check(CLI::IsMember({"off", "model"}));
      app.add_option("--trace", o->trace_path,
                     "Write the per-step trace (simulated and true spacing, speed, acceleration, leader\n"
                     "speed) as CSV, for plots");
      add_output_options(app, o->out);
      app.footer(
          "Protocol: the last 10% of the rows (test split); the first max(10, model history) test rows\n"
          "are the true history, then the model drives: s += (vl - v) dt, v += a dt, reading its own\n"
          "simulated states. A crash is any simulated spacing <= 0.");
      return std::function<int()>([o] { return run_evaluate(*o); });
    },
    /*order=*/40};

}  // namespace
}  // namespace racer::cli
