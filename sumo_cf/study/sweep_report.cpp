#include "study/sweep_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <set>
#include <sstream>

#include "common/atomic_file.h"
#include "measure/envelope_check.h"
#include "measure/run_metrics.h"
#include "measure/string_stability.h"
#include "runtime/model_file.h"
#include "sim/user_scenario.h"

namespace racer::sumo {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string fixed(double x, int digits) {
  if (!std::isfinite(x)) return "n/a";
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, x);
  return buf;
}

std::size_t metric_index(const std::string& name) {
  const auto& names = run_metric_names();
  return static_cast<std::size_t>(std::find(names.begin(), names.end(), name) - names.begin());
}

// A Markdown table of one scenario: a row per penetration, a column per model, cell(aggregate) in
// each cell ("—" where no run has that combination).
template <class Cell>
std::string penetration_table(const SweepConfig& c, const std::string& scenario, const std::vector<Aggregate>& aggs,
                              Cell&& cell) {
  std::ostringstream md;
  md << "| penetration |";
  for (const auto& m : c.models) md << " " << m.name << " |";
  md << "\n|---|";
  for (std::size_t i = 0; i < c.models.size(); ++i) md << "---|";
  md << "\n";
  for (int p : c.penetrations) {
    md << "| " << p << " % |";
    for (const auto& m : c.models) {
      const Aggregate* a = nullptr;
      for (const auto& x : aggs) {
        if (x.scenario == scenario && x.model == m.name && x.penetration == p) a = &x;
      }
      md << " " << (a && a->runs ? cell(*a, m, p) : std::string("—")) << " |";
    }
    md << "\n";
  }
  return md.str();
}

std::string mean_ci(const Aggregate& a, std::size_t i) {
  return fixed(a.mean[i], 3) + (std::isfinite(a.ci95[i]) ? " ± " + fixed(a.ci95[i], 3) : "");
}

// The driver layer's numbers per run, and every run where it acted (or where a car collided).
std::string driver_layer_section(const SweepConfig& c, const std::vector<ResultRow>& rows,
                                 const std::vector<Aggregate>& aggs) {
  const std::size_t ci = metric_index("collisions"), ii = metric_index("safety_interventions"),
                    hi = metric_index("handover_share"), oi = metric_index("own_command_share");
  std::ostringstream md;
  md << "## Driver layer: collisions, interventions, hand-overs\n\n"
     << "Safety layer `" << to_string(c.safety.mode) << "`"
     << (c.safety.on() ? " (SUMO's safe speed bounds every model command; outside a model's training envelope SUMO's "
                         "model of the vehicle type drives)."
                       : " (the models' commands are applied exactly).")
     << " Per model and penetration: collisions / interventions per 1000 model vehicle-steps / share of those "
        "steps handed to SUMO / own command: of the steps with a leader, the share the car's own model drove as it "
        "commanded (free road left out: there the set-speed rule drives, whatever the model) (means over seeds). "
        "Then who drove every one of those steps: learned (the model's learned part in authority) / own physics "
        "(a physical law, or a blended model outside its training support) / free road (no leader: the set-speed "
        "rule) / bounded by SUMO's safe speed / handed to SUMO; they sum to 100 %.\n\n";
  const std::size_t li = metric_index("learned_share"), pi = metric_index("own_physics_share"),
                    fi = metric_index("free_road_share"), bi = metric_index("safe_speed_bounded_share"),
                    di = metric_index("handed_to_sumo_share");
  const auto pct = [](double x) { return fixed(100.0 * x, 1) + " %"; };
  for (const auto& sc : c.scenarios) {
    md << "### " << sc << "\n\n"
       << penetration_table(c, sc, aggs,
                            [&](const Aggregate& a, const SweepModel& m, int p) {
                              if (p == 0 || !m.racer_drives()) return fixed(a.mean[ci], 1) + " / — / — / —";  // no model drove
                              return fixed(a.mean[ci], 1) + " / " + fixed(a.mean[ii], 1) + " / " + pct(a.mean[hi]) + " / " +
                                     pct(a.mean[oi]);
                            })
       << "\nWho drove (learned / own physics / free road / bounded / handed to SUMO):\n\n"
       << penetration_table(c, sc, aggs,
                            [&](const Aggregate& a, const SweepModel& m, int p) {
                              if (p == 0 || !m.racer_drives()) return std::string("—");  // no model drove
                              return pct(a.mean[li]) + " / " + pct(a.mean[pi]) + " / " + pct(a.mean[fi]) + " / " +
                                     pct(a.mean[bi]) + " / " + pct(a.mean[di]);
                            })
       << "\n";
  }
  std::ostringstream flagged;
  std::size_t with_interventions = 0, with_collisions = 0;
  for (const auto& r : rows) {
    const double interventions = r.values[ii], collisions = r.values[ci];
    if (!(interventions > 0.0) && !(collisions > 0.0)) continue;
    with_interventions += interventions > 0.0;
    with_collisions += collisions > 0.0;
    const bool bug = collisions > 0.0 && c.safety.on() && find_model(c, r.job.model) && find_model(c, r.job.model)->racer_drives();
    flagged << "| " << r.job.scenario << " | " << r.job.model << " | " << r.job.penetration << " % | " << r.job.seed << " | "
            << fixed(collisions, 0) << (bug ? " **(with the safety layer on: a bug, please report it)**" : "") << " | "
            << fixed(interventions, 2) << " | " << fixed(100.0 * r.values[hi], 1) << " % |\n";
  }
  // Pooled over the whole sweep, weighted by each run's model vehicle-steps.
  const std::size_t wi = metric_index("model_vehicle_steps");
  md << "Over the whole sweep (every scenario and penetration, pooled by vehicle-steps; own command over the pooled "
        "steps with a leader):\n\n"
     << "| model | model vehicle-steps | own command | interventions / 1000 | handed over | learned | own physics | "
        "free road | bounded |\n|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& m : c.models) {
    if (!m.racer_drives()) continue;
    // Step counts from each run's shares times its steps: pooled, the shares are ratios of sums.
    double steps = 0.0, interventions = 0.0, handed = 0.0, learned = 0.0, physics = 0.0, free_road = 0.0;
    for (const auto& r : rows) {
      const double w = r.values[wi];
      if (r.job.model != m.name || !(w > 0.0)) continue;
      steps += w;
      interventions += w * r.values[ii] / 1000.0;
      handed += w * r.values[hi];
      learned += w * r.values[li];
      physics += w * r.values[pi];
      free_road += w * r.values[fi];
    }
    const auto of = [&](double x, double total) { return total > 0 ? pct(x / total) : std::string("—"); };
    md << "| " << m.name << " | " << fixed(steps, 0) << " | " << of(learned + physics, steps - free_road) << " | "
       << (steps > 0 ? fixed(1000.0 * interventions / steps, 2) : "—") << " | " << of(handed, steps) << " | "
       << of(learned, steps) << " | " << of(physics, steps) << " | " << of(free_road, steps) << " | "
       << of(interventions, steps) << " |\n";
  }
  md << "\n**" << with_interventions << " of " << rows.size() << " runs had safety interventions, " << with_collisions
     << " had collisions.**";
  if (with_interventions + with_collisions > 0) {
    md << " Their numbers describe the model together with the layer that kept it from crashing:\n\n"
       << "| scenario | model | penetration | seed | collisions | interventions / 1000 | hand-over |\n"
       << "|---|---|---|---|---|---|---|\n"
       << flagged.str();
  }
  md << "\n\n";
  return md.str();
}

// Where each scenario puts each model, against the states the model was trained on.
std::string envelope_section(const SweepConfig& c) {
  std::ostringstream md;
  md << "## Scenarios against the models' training envelopes\n\n"
     << "Each scenario's equilibrium states (ring: the uniform flow at its spacing; bottleneck: free flow at the "
        "limit and the neck; platoon: the leader's slowest and fastest speed; on-ramp: the motorway and the ramp at "
        "their limits; a user's scenario: its fastest lane at the equipped type's desired speed), at the model's own equilibrium, "
        "against the speeds and spacings its training data covered. Outside, a model answers by extrapolation, "
        "and with the safety layer on those vehicles are handed to SUMO's model (the hand-over share above), "
        "unless the model is defined everywhere (a physical law, or a learned model blended with its physics): "
        "that one drives there itself, on the true state.\n\n"
     << "| model | trained v (m/s) | trained s (m) |";
  for (const auto& sc : c.scenarios) md << " " << sc << " |";
  md << "\n|---|---|---|";
  for (std::size_t i = 0; i < c.scenarios.size(); ++i) md << "---|";
  md << "\n";
  const VehicleTypeSpec type;
  const BottleneckSpec road;
  const OnRampSpec onramp;
  // A user's scenario: its fastest lane at the desired speed of the equipped type.
  double user_speed = 0.0;
  std::string user_where;
  if (!c.sumocfg.empty()) {
    UserScenarioOptions uo;
    uo.work_dir = c.out_dir / "work" / "report";
    const UserScenario sc = read_user_scenario(c.sumocfg, uo);
    const auto t = sc.vtypes.find(c.from_type);
    user_speed = t == sc.vtypes.end() ? sc.max_speed_limit_mps
                                      : std::min(sc.max_speed_limit_mps * t->second.speed_factor, t->second.max_speed);
    user_where = "fastest lane (edge " + sc.fastest_edge + ")";
    std::error_code ec;
    std::filesystem::remove_all(uo.work_dir, ec);
  }
  for (const auto& m : c.models) {
    if (m.path.empty()) continue;
    const LoadedModel loaded = load_model(m.path);
    const Envelope e = Envelope::from_meta(loaded.meta, m.path);
    md << "| " << m.name << " | " << fixed(e.v_min, 1) << "–" << fixed(e.v_max, 1)
       << (e.from_model ? "" : " (no envelope in the file)") << " | " << fixed(e.s_min, 1) << "–" << fixed(e.s_max, 1) << " |";
    for (const auto& sc : c.scenarios) {
      EnvelopeCheck check;
      if (sc == "ring") {
        check = check_ring(*loaded.model, e, c.ring_length_m, c.ring_vehicles, type.length_m);
      } else if (sc == "bottleneck") {
        check = check_bottleneck(*loaded.model, e, road.speed_limit, road.neck_speed_limit, c.bottleneck_demand, type.length_m);
      } else if (sc == "onramp") {
        check = check_speeds(*loaded.model, e, {{"motorway at its limit", onramp.speed_limit}, {"ramp at its limit", onramp.ramp_speed_limit}});
      } else if (sc != "platoon") {
        check = check_speeds(*loaded.model, e, {{user_where, user_speed}});
      } else {
        const DisturbanceSpec d;
        check = check_platoon(*loaded.model, e, d.base_speed - d.amplitude, d.base_speed);
      }
      std::string cell;
      for (const auto& p : check.points) {
        const std::string why = describe_exits(p.exits & EnvelopePolicy::kHandOverExits);
        cell += (cell.empty() ? "" : "; ") + p.what + ": " +
                (std::isfinite(p.v) && std::isfinite(p.s) ? fixed(p.v, 1) + " m/s at " + fixed(p.s, 1) + " m"
                                                          : std::string("no equilibrium")) +
                (p.inside() ? "" : " **outside**" + (why.empty() ? std::string() : " (" + why + ")"));
      }
      md << " " << cell << " |";
    }
    md << "\n";
  }
  md << "\n";
  return md.str();
}

// Mean and 95 % CI over the finite values (NaN, NaN without any; CI NaN below two).
std::pair<double, double> mean_ci95(const std::vector<double>& v);

// A fleet's numbers by make (makes.csv): per scenario, model, penetration and make, mean and 95 %
// CI over seeds of each make_metric_names() column, as a CSV and as the report's tables.
std::pair<std::string, std::string> make_section(const SweepConfig& c, const std::vector<MakeRow>& makes) {
  const auto& names = make_metric_names();
  std::string csv = "scenario,model,penetration,make,runs";
  for (const auto& n : names) csv += "," + n + "_mean," + n + "_ci95";
  csv += "\n";
  std::ostringstream md;
  md << "## By make (fleets of car makes)\n\n"
     << "Each equipped vehicle of a fleet run is one make of its catalog, drawn from its id and the seed (the same "
     << "car at every penetration). Per make, mean ± 95 % CI over seeds of: its vehicles, collisions they were in, "
     << "the driver layer's interventions per 1000 of its vehicle-steps and its hand-overs, who drove its steps (the "
     << "shares learned, own physics, free road, bounded by SUMO's safe speed; handed to SUMO is in the CSV), and its vehicles' fuel "
     << "(l/100 km) and CO2 (g/km); all of it in `makes_aggregate.csv`, per run in `makes.csv`.\n\n";
  const std::set<int> seeds(c.seeds.begin(), c.seeds.end());
  const std::vector<std::string> shown{"vehicles", "collisions", "safety_interventions", "handovers", "learned_share",
                                       "own_physics_share", "free_road_share", "safe_speed_bounded_share", "fuel_l_100km",
                                       "co2_g_km"};
  for (const auto& sc : c.scenarios) {
    for (const auto& m : c.models) {
      if (!m.is_fleet()) continue;
      std::vector<std::string> make_ids;  // in the order the runs list them (the catalog's)
      for (const auto& r : makes) {
        if (r.job.scenario == sc && r.job.model == m.name && std::find(make_ids.begin(), make_ids.end(), r.make) == make_ids.end()) {
          make_ids.push_back(r.make);
        }
      }
      if (make_ids.empty()) continue;
      md << "### " << sc << ", " << m.name << "\n\n| penetration | make |";
      for (const auto& n : shown) md << " " << n << " |";
      md << "\n|---|---|";
      for (std::size_t i = 0; i < shown.size(); ++i) md << "---|";
      md << "\n";
      for (int p : c.penetrations) {
        if (p == 0) continue;
        for (const auto& id : make_ids) {
          std::vector<std::vector<double>> values(names.size());
          std::size_t runs = 0;
          for (const auto& r : makes) {
            if (r.job.scenario != sc || r.job.model != m.name || r.job.penetration != p || r.make != id || !seeds.count(r.job.seed)) continue;
            ++runs;
            for (std::size_t i = 0; i < names.size() && i < r.values.size(); ++i) values[i].push_back(r.values[i]);
          }
          if (runs == 0) continue;
          csv += sc + "," + m.name + "," + std::to_string(p) + "," + id + "," + std::to_string(runs);
          std::vector<std::pair<double, double>> stats;
          for (const auto& v : values) {
            stats.push_back(mean_ci95(v));
            csv += "," + exact_number(stats.back().first) + "," + exact_number(stats.back().second);
          }
          csv += "\n";
          md << "| " << p << " % | " << id << " |";
          for (const auto& n : shown) {
            const auto& [mean, ci] = stats[static_cast<std::size_t>(std::find(names.begin(), names.end(), n) - names.begin())];
            md << " " << fixed(mean, 3) << (std::isfinite(ci) ? " ± " + fixed(ci, 3) : "") << " |";
          }
          md << "\n";
        }
      }
      md << "\n";
    }
  }
  return {csv, md.str()};
}

}  // namespace

double t975(std::size_t dof) {
  static const double table[] = {12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
                                 2.201,  2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
                                 2.080,  2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042};
  if (dof == 0) return kNaN;
  if (dof <= 30) return table[dof - 1];
  return 1.96 + 2.4 / static_cast<double>(dof);  // within 0.005 of the exact quantile beyond 30
}

namespace {

std::pair<double, double> mean_ci95(const std::vector<double>& all) {
  std::vector<double> v;
  for (double x : all) {
    if (std::isfinite(x)) v.push_back(x);
  }
  double mean = kNaN, ci = kNaN;
  if (!v.empty()) {
    double s = 0.0;
    for (double x : v) s += x;
    mean = s / static_cast<double>(v.size());
    if (v.size() >= 2) {
      double ss = 0.0;
      for (double x : v) ss += (x - mean) * (x - mean);
      ci = t975(v.size() - 1) * std::sqrt(ss / static_cast<double>(v.size() - 1)) / std::sqrt(static_cast<double>(v.size()));
    }
  }
  return {mean, ci};
}

}  // namespace

std::vector<Aggregate> aggregate(const SweepConfig& c, const std::vector<ResultRow>& rows) {
  const std::size_t nm = run_metric_names().size();
  const std::set<int> seeds(c.seeds.begin(), c.seeds.end());
  std::vector<Aggregate> out;
  for (const auto& sc : c.scenarios) {
    for (const auto& m : c.models) {
      for (int p : c.penetrations) {
        Aggregate a;
        a.scenario = sc;
        a.model = m.name;
        a.penetration = p;
        const std::string row_model = p == 0 ? kHumanModel : m.name;
        std::vector<std::vector<double>> values(nm);
        for (const auto& r : rows) {
          if (r.job.scenario != sc || r.job.model != row_model || r.job.penetration != p || !seeds.count(r.job.seed)) continue;
          ++a.runs;
          for (std::size_t i = 0; i < nm && i < r.values.size(); ++i) {
            if (std::isfinite(r.values[i])) values[i].push_back(r.values[i]);
          }
        }
        for (std::size_t i = 0; i < nm; ++i) {
          const auto [mean, ci] = mean_ci95(values[i]);
          a.mean.push_back(mean);
          a.ci95.push_back(ci);
        }
        out.push_back(std::move(a));
      }
    }
  }
  return out;
}

std::string aggregates_csv(const std::vector<Aggregate>& aggregates) {
  std::string out = "scenario,model,penetration,runs";
  for (const auto& n : run_metric_names()) out += "," + n + "_mean," + n + "_ci95";
  out += "\n";
  for (const auto& a : aggregates) {
    out += a.scenario + "," + a.model + "," + std::to_string(a.penetration) + "," + std::to_string(a.runs);
    for (std::size_t i = 0; i < a.mean.size(); ++i) out += "," + exact_number(a.mean[i]) + "," + exact_number(a.ci95[i]);
    out += "\n";
  }
  return out;
}

void write_sweep_report(const SweepConfig& c, const std::vector<ResultRow>& rows, const std::vector<MakeRow>& makes) {
  const std::filesystem::path out(c.out_dir);
  const auto aggs = aggregate(c, rows);
  write_file_atomically(out / "aggregate.csv", aggregates_csv(aggs), Overwrite::kYes);

  // Analytic string stability of every model file over a grid of equilibrium speeds.
  std::vector<double> speeds;
  for (double v = 5.0; v <= 30.0 + 1e-9; v += 5.0) speeds.push_back(v);
  std::string ss_csv = "model,speed_mps,spacing_m,f_s,f_v,f_dv,lambda2,stable\n";
  std::string ss_md = "| model |";
  for (double v : speeds) ss_md += " " + fixed(v, 0) + " m/s |";
  ss_md += "\n|---|";
  for (std::size_t i = 0; i < speeds.size(); ++i) ss_md += "---|";
  ss_md += "\n";
  for (const auto& m : c.models) {
    if (m.path.empty()) continue;
    const auto model = load_model(m.path).model;
    ss_md += "| " + m.name + " |";
    for (const auto& p : string_stability(*model, speeds)) {
      ss_csv += m.name + "," + exact_number(p.v) + "," + exact_number(p.s) + "," + exact_number(p.f_s) + "," + exact_number(p.f_v) + "," + exact_number(p.f_dv) +
                "," + exact_number(p.lambda2) + "," + (std::isfinite(p.lambda2) ? (p.stable() ? "1" : "0") : "") + "\n";
      // The condition presumes a rational law (f_s > 0, f_v < 0, f_dv >= 0); say where it is not.
      std::string why;
      if (p.f_s <= 0.0) why += " f_s ≤ 0";
      if (p.f_v >= 0.0) why += " f_v ≥ 0";
      if (p.f_dv < 0.0) why += " f_Δv < 0";
      ss_md += " " + (std::isfinite(p.lambda2) ? fixed(p.lambda2, 3) + (p.stable() ? " (stable)" : " (**unstable**)") +
                                                     (why.empty() ? "" : " irrational:" + why)
                                               : std::string("no equilibrium")) + " |";
    }
    ss_md += "\n";
  }
  write_file_atomically(out / "string_stability.csv", ss_csv, Overwrite::kYes);

  std::ostringstream md;
  md << "# ACC penetration sweep\n\n"
     << "Scenarios " << [&] { std::string s; for (const auto& x : c.scenarios) s += (s.empty() ? "" : ", ") + x; return s; }()
     << "; penetrations";
  for (int p : c.penetrations) md << " " << p << " %";
  md << "; " << c.seeds.size() << " seeds; humans: SUMO " << c.human_model << " with sigma " << c.sigma
     << "; equipped vehicles at random places fixed by the seed. " << rows.size() << " runs in `runs.csv`; "
     << "means and 95 % confidence intervals (Student t over seeds) in `aggregate.csv`. The 0 % runs have no "
     << "equipped vehicle and are shared by every model.\n\n"
     << "Metrics: throughput at the induction loop (veh/h), maximum flow over 60 s, mean speed and speed "
     << "standard deviation over all vehicles, share of time stopped (< 1 m/s) and stops per vehicle "
     << "(stop-and-go), amplification: the per-vehicle growth factor of a small braking pulse (> 1: disturbances "
     << "grow; ring: vehicle v00 brakes at 20 s, and the spread of speeds across the ring grows or decays, per vehicle "
     << "the disturbance passes; bottleneck: the car nearest the middle of the neck brakes at the end of the "
     << "warm-up, and its followers' deviation from the unperturbed flow through the neck grows or decays from car to "
     << "car: string stability where the neck is saturated, see the envelope table; platoon: the followers' speed "
     << "spread over their leaders'), collisions, minimum time-to-collision (capped at 60 s), and the driver layer's "
     << "interventions per 1000 model vehicle-steps, hand-over share, own-command share (free road left out) and who "
     << "drove (learned, own physics, free road, bounded by SUMO's safe speed, handed to SUMO), and fuel (l/100 km) "
     << "and CO2 (g/km) from SUMO's emission model (HBEFA3/PC_G_EU4 for racer's roads; a user's scenario keeps "
     << "its vTypes' classes) over all, the equipped and the human vehicles (total fuel over total distance; "
     << "`plots/<scenario>_fuel_by_role.png`). On the on-ramp and a user's scenario the traffic numbers come from "
     << "every vehicle's trip (arrivals per hour, distance over time, time stopped) and amplification is not "
     << "measured.\n\n";
  md << driver_layer_section(c, rows, aggs) << envelope_section(c);
  if (!makes.empty()) {
    const auto [makes_csv, makes_md] = make_section(c, makes);
    write_file_atomically(out / "makes_aggregate.csv", makes_csv, Overwrite::kYes);
    md << makes_md;
  }
  const std::vector<std::string> shown{"throughput_veh_h", "mean_speed_mps", "speed_sd_mps", "stops_per_vehicle",
                                       "amplification", "collisions", "min_ttc_s", "safety_interventions",
                                       "handover_share", "own_command_share", "fuel_l_100km",
                                       "fuel_l_100km_equipped", "fuel_l_100km_human", "co2_g_km"};
  for (const auto& sc : c.scenarios) {
    md << "## " << sc << "\n\n";
    for (const auto& metric : shown) {
      const std::size_t mi = metric_index(metric);
      md << "### " << metric << "\n\n"
         << penetration_table(c, sc, aggs, [&](const Aggregate& a, const SweepModel&, int) { return mean_ci(a, mi); });
      md << "\n![" << sc << " " << metric << "](plots/" << sc << "_" << metric << ".png)\n\n";
    }
  }
  md << "## String stability: analytic and measured\n\n"
     << "λ₂ = f_s / f_v³ · (f_v² / 2 − f_Δv · f_v − f_s) at the equilibrium spacing of each speed (bisection on "
     << "a(s, v, Δv = 0) = 0, central differences of the model's acceleration with a constant history; see "
     << "`string_stability.csv`); λ₂ ≤ 0 is string stable. The condition presumes a rational law (f_s > 0, "
     << "f_v < 0, f_Δv ≥ 0); where a learned model breaks that, the table says so and λ₂ means little.\n\n"
     << ss_md << "\nMeasured amplification along the equipped vehicles at the highest penetration (mean ± 95 % CI):\n\n"
     << "| model |";
  for (const auto& sc : c.scenarios) md << " " << sc << " |";
  md << "\n|---|";
  for (std::size_t i = 0; i < c.scenarios.size(); ++i) md << "---|";
  md << "\n";
  const int top = c.penetrations.empty() ? 100 : *std::max_element(c.penetrations.begin(), c.penetrations.end());
  const std::size_t ai = metric_index("amplification");
  for (const auto& m : c.models) {
    md << "| " << m.name << " |";
    for (const auto& sc : c.scenarios) {
      for (const auto& a : aggs) {
        if (a.scenario == sc && a.model == m.name && a.penetration == top) {
          md << " " << (a.runs ? mean_ci(a, ai) : "—") << " |";
        }
      }
    }
    md << "\n";
  }
  md << "\nTime–space diagrams of the first seed at the lowest and highest penetration: `plots/tsd_*.png` "
     << "(from `trajectories/`).\n";
  write_file_atomically(out / "report.md", md.str(), Overwrite::kYes);
}

}  // namespace racer::sumo
