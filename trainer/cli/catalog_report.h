#pragma once
// What `racer-train catalog` reports (cmd_catalog.cpp makes it): from each car's finished
// comparison (compare.json, compare_run.h), the car's entry of catalog.json (its runs and rows, its
// calibrated laws with their string stability, every learned model with its validation score,
// held-out metrics and certificate, the seed selected per kind, and the model recommended to drive
// it), and catalog.md, the table people read. Kept apart so the command reads "plan, run, report".
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "data/run_groups.h"

namespace racer::cli {

inline constexpr const char* kCatalogFormat = "racer-catalog";
inline constexpr int kCatalogVersion = 1;

// lambda2 = k T^2 + 2 b T - 2 of a linear gap law a = k (s - s0 - T v) + b (vl - v): >= 0 iff the
// law is string stable (|G(jw)| <= 1 for every w, k > 0). The ACC law's gap mode has k = k_s,
// b = k_v; OVRV's k1, k2, tau.
double string_stability_lambda2(double k, double b, double T);

// One car's catalogue entry. compare_doc: its compare.json; group_dir: its folder (the files of the
// entry are relative to catalog_dir); recommend: the kind recommended (its certified seed with the
// best validation score; the ACC law when none of its seeds is certified, said so in "reason").
nlohmann::json catalog_entry(const RunGroup& group, const nlohmann::json& compare_doc,
                             const std::filesystem::path& group_dir, const std::filesystem::path& catalog_dir,
                             const std::string& recommend);

// catalog.md: per car its runs, laws, the held-out closed-loop spacing RMSE of every kind's selected
// seed, certification and the recommendation; then the totals (certified models per kind,
// held-out crashes, the held-out test files where the recommended kind's selected seed is at or
// below the car's ACC law, every kind's mean held-out spacing RMSE) and the wall time.
std::string catalog_markdown(const nlohmann::json& catalog);

}  // namespace racer::cli
