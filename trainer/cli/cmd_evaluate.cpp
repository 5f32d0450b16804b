// racer-train evaluate: run a saved model as the follower's controller (closed loop, paper §6.1)
// on the test split of a trajectory, with the PyTorch reference's protocol, and report how it did.
#include <algorithm>
#include <cstdio>
#include <filesystem>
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

// Where span i's trace goes: the --trace path itself for one span, else <stem>_<file stem><ext>.
std::filesystem::path trace_path_for(const std::string& trace, const Runs& runs, const RowSpan& span, std::size_t spans) {
  const std::filesystem::path t(trace);
  if (spans == 1) return t;
  const std::string file_stem = std::filesystem::path(runs.file(span).source).stem().string();
  return t.parent_path() / (t.stem().string() + "_" + file_stem + t.extension().string());
}

// --envelope model: whose envelope fed the model and how often it acted (m.closed_loop pooled
// over every test file when there are several).
void print_envelope(const ClosedLoopResult& cl, const std::string& kind) {
  if (cl.envelope_not_needed) {
    std::printf("  envelope policy          not applied: the model is defined everywhere (a law, or a blend with\n"
                "                           its car's physics where its data ends), fed the true state as in SUMO\n");
  }
  if (!cl.envelope_policy) return;
  const double calls = static_cast<double>(std::max<std::size_t>(cl.steps, 1));
  // racer-phys stores no envelope on purpose (train_run.cpp): it fades to its OVRV by itself
  // outside its training envelope, so the wide defaults are what racer-sumo feeds it through too.
  const char* whose = cl.envelope.from_model ? "the model file's training envelope"
                      : kind == "racer-phys"
                          ? "none in a racer-phys file (it falls back to its physics itself): wide defaults"
                          : "no envelope in the model file (wide defaults)";
  std::printf("  envelope policy          %s; current state clamped in %.1f %% of steps, outside the\n"
              "                           hand-over bounds (SUMO's driver layer would take over) in %.1f %%\n",
              whose, 100.0 * static_cast<double>(cl.envelope_clamped) / calls,
              100.0 * static_cast<double>(cl.envelope_handover) / calls);
}

void print_one(const SplitMetrics& m, const std::string& kind) {
  const ClosedLoopResult& cl = m.closed_loop;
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
  print_envelope(cl, kind);
  if (cl.nonfinite_accel > 0) {
    std::printf("  WARNING: %zu steps had a non-finite acceleration, applied as 0\n", cl.nonfinite_accel);
  }
}

// Several test spans: one row per file and the pooled figures.
void print_table(const SpansMetrics& m, const std::string& kind) {
  std::printf("%-44s %12s %8s %8s %8s %8s %7s %s\n", "test file", "rows", "1-step a", "CL a", "CL v", "CL s",
              "min s", "crash");
  auto row = [](const std::string& name, const std::string& rows, const SplitMetrics& x) {
    const ClosedLoopResult& cl = x.closed_loop;
    std::printf("%-44s %12s %8s %8s %8s %8s %7s %s\n", name.c_str(), rows.c_str(), fmt(x.one_step_accel_rmse, 4).c_str(),
                fmt(cl.accel_rmse, 4).c_str(), fmt(cl.speed_rmse, 4).c_str(), fmt(cl.spacing_rmse, 3).c_str(),
                fmt(cl.min_spacing, 2).c_str(), cl.crash ? ("YES t=" + fmt(cl.crash_time_s, 1) + "s").c_str() : "no");
  };
  for (const SplitMetrics& x : m.per_span) {
    row(std::filesystem::path(x.source).filename().string(),
        "[" + std::to_string(x.lo) + ", " + std::to_string(x.hi) + ")", x);
  }
  row("pooled (all test rows)", std::to_string(m.pooled.closed_loop.steps) + " steps", m.pooled);
  std::printf("(RMSE: one-step and closed-loop (CL) acceleration m/s^2, CL speed m/s, CL spacing m; pooled = over\n"
              " the simulated rows of every file together; each file's closed loop starts from its own true state)\n");
  print_envelope(m.pooled.closed_loop, kind);
  for (const SplitMetrics& x : m.per_span) {
    if (x.closed_loop.nonfinite_accel > 0) {
      std::printf("WARNING: %s: %zu steps had a non-finite acceleration, applied as 0\n", x.source.c_str(),
                  x.closed_loop.nonfinite_accel);
    }
  }
}

int run_evaluate(const EvaluateOptions& o) {
  if (!o.out.json_path.empty() && o.out.json_path != "-") check_can_write(o.out.json_path, o.out.overwrite());
  ClosedLoopOptions eopt;
  eopt.integrator = parse_integrator(o.integrator);
  eopt.keep_trace = !o.trace_path.empty();

  const LoadedModel loaded = load_model(o.model_path);
  if (o.envelope == "model") eopt.envelope = EnvelopePolicy(Envelope::from_meta(loaded.meta, o.model_path));
  const Runs runs = load_runs(o.data, /*need_train=*/false);
  const std::vector<RowSpan>& spans = runs.split.test;
  if (!o.trace_path.empty()) {
    for (const RowSpan& sp : spans) check_can_write(trace_path_for(o.trace_path, runs, sp, spans.size()), o.out.overwrite());
  }
  const SpansMetrics m = evaluate_spans(*loaded.model, runs, spans, "test", eopt);
  const ClosedLoopResult& cl = m.pooled.closed_loop;

  std::printf("model: %s (%s)\n", o.model_path.c_str(), loaded.model->kind().c_str());
  if (spans.size() == 1) {
    std::printf("data:  %s, test rows [%zu, %zu), %d rows of true history, integrator %s\n\n",
                runs.file(spans[0]).source.c_str(), spans[0].lo, spans[0].hi, cl.warmup, cl.integrator.c_str());
    print_one(m.pooled, loaded.model->kind());
  } else {
    std::printf("data:  %s; protocol %s, %d rows of true history per file, integrator %s\n\n", describe(runs).c_str(),
                to_string(runs.split.protocol).c_str(), cl.warmup, cl.integrator.c_str());
    print_table(m, loaded.model->kind());
  }
  if (!o.trace_path.empty()) {
    for (std::size_t i = 0; i < spans.size(); ++i) {
      const auto path = trace_path_for(o.trace_path, runs, spans[i], spans.size());
      write_file_atomically(path, trace_csv(m.per_span[i].closed_loop.trace), o.out.overwrite());
      std::printf("trace: %s\n", path.string().c_str());
    }
  }
  nlohmann::json doc{{"command", "evaluate"},
                     {"model", {{"file", o.model_path}, {"kind", loaded.model->kind()}}},
                     {"data", {{"source", describe(runs)}, {"fingerprint", fingerprint(runs)}, {"rows", runs.rows()}}},
                     {"accel_interval_s", runs.k * runs.dt()},
                     {"result", to_json(m.pooled)}};
  if (spans.size() > 1) {
    doc["protocol"] = to_string(runs.split.protocol);
    nlohmann::json per_file = nlohmann::json::array();
    for (const SplitMetrics& x : m.per_span) per_file.push_back(to_json(x));
    doc["per_file"] = std::move(per_file);
  }
  emit_json(o.out, doc);
  return 0;
}

const Subcommand kEvaluate{
    "evaluate",
    "Run a saved model as the follower's controller on the test rows of one or more files (closed loop)",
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
          "Protocol: the last 10% of the rows of every file (test split), or every row of the\n"
          "--test-files; in each file the first max(10, model history) test rows are the true history,\n"
          "then the model drives: s += (vl - v) dt, v += a dt, reading its own simulated states. A crash\n"
          "is any simulated spacing <= 0. Several test files: one row per file and the pooled figures\n"
          "(over all their simulated rows), one --trace file per test file (<trace>_<file>.csv).");
      return std::function<int()>([o] { return run_evaluate(*o); });
    },
    /*order=*/40};

}  // namespace
}  // namespace racer::cli
