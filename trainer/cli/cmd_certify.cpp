// racer-train certify: prove the rational driving constraints (da/dv <= 0, da/ds >= 0, da/dr >= 0)
// of a saved model over a whole box of states, or refute them with a checked counterexample
// (certify/certify.h). Exit codes: 0 all proved, 3 some refuted, 4 none refuted but some unknown,
// 2 bad input.
#include <cstdio>
#include <memory>
#include <string>

#include "certify/certify.h"
#include "cli/cli_common.h"
#include "cli/subcommand.h"
#include "common/error.h"
#include "runtime/model_file.h"
#include "train/progress.h"

namespace racer::cli {
namespace {

struct CertifyCliOptions {
  OutputOptions out;
  std::string model_path;
  std::string box;  // empty: the box the runtime feeds the model (runtime_state_box)
  std::string history = "any";
  std::string derivative = "both";
  double budget_s = 50;
  std::size_t max_boxes = 200000;
  std::uint64_t seed = 0;
  int samples = 4096;
};

void print_report(const CertifyReport& rep) {
  std::printf("claim: %s\n\n", rep.claim.c_str());
  std::printf("  %-10s %-10s %-8s %14s %14s %9s %9s %8s\n", "constraint", "derivative", "status", "bound",
              "box bound", "proved %", "boxes", "time s");
  for (const auto& v : rep.verdicts) {
    std::printf("  %-10s %-10s %-8s %14s %14s %9s %9zu %8s\n", v.constraint.c_str(), v.derivative.c_str(),
                to_string(v.status), fmt(v.bound, 6).c_str(), fmt(v.box_bound, 6).c_str(),
                fmt(100 * v.proved_fraction, 2).c_str(), v.boxes, fmt(v.seconds, 2).c_str());
  }
  std::printf("\n  bound: the certified bound over the proved part (max da/dv, min da/ds, min da/dr);\n"
              "  box bound: a sound bound of the same side over the whole box, proved or not.\n");
  for (const auto& v : rep.verdicts) {
    const bool centre_fails = v.constraint == "da/dv<=0" ? v.centre_bound > 0 : v.centre_bound < 0;
    if (v.status == ConstraintVerdict::kUnknown && centre_fails) {
      std::printf("  %s (%s): even at the box's centre state alone the bound is %.6g, so splitting the box\n"
                  "    cannot prove it: the history bound is the limit (try %s).\n",
                  v.constraint.c_str(), v.derivative.c_str(), v.centre_bound,
                  rep.options.history == HistoryClaim::kAny ? "--history box, or a smaller box with it"
                                                            : "a smaller box");
    }
  }
  for (const auto& v : rep.verdicts) {
    if (!v.counterexample) continue;
    const auto& c = *v.counterexample;
    std::printf("\ncounterexample to %s (%s): s = %s m, v = %s m/s, r = %s m/s\n", v.constraint.c_str(),
                v.derivative.c_str(), fmt(c.s, 4).c_str(), fmt(c.v, 4).c_str(), fmt(c.r, 4).c_str());
    std::printf("  derivative %.6g (autodiff), %.6g (finite difference%s)\n", c.derivative, c.fd_derivative,
                c.fd_agrees ? "" : "; WARNING: it does not confirm the violation");
    std::printf("  window [s, v, vl], oldest first:");
    for (const auto& r : c.window) std::printf(" [%s, %s, %s]", fmt(r[0], 3).c_str(), fmt(r[1], 3).c_str(), fmt(r[2], 3).c_str());
    std::printf("\n");
  }
  if (rep.fp32) {
    const Fp32PathVerdict& f = *rep.fp32;
    std::printf("\nfp32 path (what SUMO and evaluate run): %s\n  %s\n  %zu neighbouring pairs compared, worst step "
                "against a sign %.3g m/s^2\n",
                to_string(f.status), f.argument.c_str(), f.pairs, f.worst_wrong_way);
    if (f.counterexample) {
      const auto& c = *f.counterexample;
      std::printf("  %s %.9g -> %.9g: a %.9g -> %.9g m/s^2 at the window [s, v, vl], oldest first:", c.coordinate.c_str(),
                  c.from, c.to, c.a_from, c.a_to);
      for (const auto& r : c.window) std::printf(" [%s, %s, %s]", fmt(r[0], 3).c_str(), fmt(r[1], 3).c_str(), fmt(r[2], 3).c_str());
      std::printf("\n");
    }
  }
  std::printf("\n%zu boxes, %s s\n", rep.boxes, fmt(rep.seconds, 2).c_str());
}

int run_certify(const CertifyCliOptions& o) {
  if (!o.out.json_path.empty() && o.out.json_path != "-") check_can_write(o.out.json_path, o.out.overwrite());
  const LoadedModel loaded = load_model(o.model_path);
  CertifyOptions copt;
  const StateBox runtime = runtime_state_box(*loaded.model, loaded.meta, o.model_path);
  copt.box = o.box.empty() ? runtime : parse_state_box(o.box, runtime);
  copt.history = o.history == "box" ? HistoryClaim::kBox : HistoryClaim::kAny;
  copt.derivatives = o.derivative == "total" ? DerivativeSet::kTotal
                     : o.derivative == "phy" ? DerivativeSet::kPhy
                                             : DerivativeSet::kBoth;
  copt.budget_s = o.budget_s;
  copt.max_boxes = o.max_boxes;
  copt.seed = o.seed;
  copt.search_samples = o.samples;
  const bool tty = stderr_is_tty();
  if (tty) {
    copt.progress = [](const CertifyProgress& p) {
      std::fprintf(stderr, "\rcertify: %zu boxes, %zu queued, %d constraints open, %.1f s   ", p.boxes, p.open,
                   p.open_constraints, p.seconds);
      std::fflush(stderr);
    };
  }

  const CertifyReport rep = certify(*loaded.model, copt);
  if (tty) std::fprintf(stderr, "\r%70s\r", "");
  std::printf("model: %s (%s)\n", o.model_path.c_str(), rep.kind.c_str());
  print_report(rep);
  nlohmann::json doc = rep.to_json();
  doc["command"] = "certify";
  doc["model"] = {{"file", o.model_path}, {"kind", rep.kind}};
  emit_json(o.out, doc);
  if (rep.all_proved()) return 0;
  return rep.any_refuted() ? 3 : 4;
}

const Subcommand kCertify{
    "certify",
    "Prove (or refute, with a counterexample) da/dv<=0, da/ds>=0, da/dr>=0 over a box of states",
    [](CLI::App& app) {
      auto o = std::make_shared<CertifyCliOptions>();
      app.add_option("model", o->model_path, "Model file (ovrv or a network: nn, pinn, racer, racer-past, ...)")
          ->required()
          ->check(CLI::ExistingFile);
      app.add_option("--box", o->box,
                     "Box of current states, e.g. s=2:120,v=0:40,r=-10:10 (m, m/s, m/s); coordinates not\n"
                     "given keep the default: the box the runtime feeds the model (its envelope from the\n"
                     "model file, or s=0.5:150,v=0:45,r=-20:20 where it has none)");
      app.add_option("--history", o->history,
                     "any: the claim covers every history (default); box: histories whose rows all lie in\n"
                     "the box (a weaker claim, tighter bounds)")
          ->check(CLI::IsMember({"any", "box"}))
          ->capture_default_str();
      app.add_option("--derivative", o->derivative,
                     "total (w.r.t. the current state, X_phy and the window's current row), phy (X_phy\n"
                     "only) or both")
          ->check(CLI::IsMember({"total", "phy", "both"}))
          ->capture_default_str();
      app.add_option("--budget", o->budget_s, "Wall-clock budget in seconds (search + branch-and-bound)")
          ->check(CLI::PositiveNumber)
          ->capture_default_str();
      app.add_option("--max-boxes", o->max_boxes, "Largest number of boxes to evaluate")
          ->check(CLI::PositiveNumber)
          ->capture_default_str();
      app.add_option("--samples", o->samples, "Samples of the counterexample search")
          ->check(CLI::PositiveNumber)
          ->capture_default_str();
      app.add_option("--seed", o->seed, "Seed of the counterexample search")->capture_default_str();
      add_output_options(app, o->out);
      app.footer(
          "Exit codes: 0 all requested constraints proved, 3 some refuted (a counterexample is shown),\n"
          "4 none refuted but some unknown (budget exhausted), 2 bad input.\n"
          "A proof is interval bound propagation with outward rounding plus branch-and-bound on the\n"
          "box; a counterexample is checked with the exact autodiff and a central finite difference.\n"
          "Networks: the fp32 path that runs is checked too (rational by construction for racer-m,\n"
          "racer-s and racer-phys: monotone operations as rounded; a step against a sign refutes it).");
      return std::function<int()>([o] { return run_certify(*o); });
    },
    /*order=*/45};

}  // namespace
}  // namespace racer::cli
