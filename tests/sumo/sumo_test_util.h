#pragma once
// Shared helpers for the SUMO tests: a scratch folder per test, the OVRV test model (saved and
// loaded through the model file, as racer-sumo does), and test-only models.
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "common/error.h"
#include "models/ovrv.h"
#include "runtime/model_file.h"
#include "study/study.h"

namespace racer::sumo::test {

// Linearly string-stable OVRV (k2 tau + k1 tau^2 / 2 = 1.03 >= 1), so platoon and ring runs have no
// collisions; the brief's k1 = 0.08, k2 = 0.4 is string-unstable and crashes on the ring.
inline OvrvParams stable_ovrv() { return OvrvParams{0.1, 0.8, 5.0, 1.2}; }

class ScratchDir {
 public:
  ScratchDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path_ = std::filesystem::temp_directory_path() /
            ("racer_sumo_" + std::string(info->test_suite_name()) + "_" + info->name() + "_" + std::to_string(::getpid()));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~ScratchDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// Writes the model with save_model and loads it back with load_model (the CLI's path).
inline std::unique_ptr<CarFollowingModel> ovrv_through_file(const std::filesystem::path& dir, OvrvParams p = stable_ovrv()) {
  const auto file = dir / "ovrv.json";
  save_model(file, OvrvModel(p), nlohmann::json::object(), Overwrite::kYes);
  return load_model(file).model;
}

// OVRV that returns NaN whenever the follower is slower than `below` m/s: a stand-in for a learned
// model that breaks on some input.
class NanBelowSpeed final : public CarFollowingModel {
 public:
  NanBelowSpeed(OvrvParams p, double below) : ovrv_(p), below_(below) {}
  std::string kind() const override { return "test-nan"; }
  double acceleration(std::span<const CfState> h) const override {
    return h.back().v < below_ ? std::numeric_limits<double>::quiet_NaN() : ovrv_.acceleration(h);
  }
  nlohmann::json params_json() const override { return {}; }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<NanBelowSpeed>(*this); }

 private:
  OvrvModel ovrv_;
  double below_;
};

// OVRV as a model that is not defined everywhere (as a bare network is): the driver layer hands it
// over outside its envelope and feeds it clamped states, where the law itself is neither.
class BareOvrv final : public CarFollowingModel {
 public:
  explicit BareOvrv(OvrvParams p = stable_ovrv()) : law_(p) {}
  std::string kind() const override { return "test-bare-ovrv"; }
  double acceleration(std::span<const CfState> h) const override { return law_.acceleration(h); }
  nlohmann::json params_json() const override { return {}; }
  std::unique_ptr<CarFollowingModel> clone() const override { return std::make_unique<BareOvrv>(*this); }

 private:
  OvrvModel law_;
};

inline StudyCommon common_options(const std::filesystem::path& dir, BackendKind backend = BackendKind::kLibsumo) {
  StudyCommon c;
  c.session.backend = backend;
  c.work_dir = dir / "sumo";
  return c;
}

// A platoon behind a built-in leader (disturbance at 10 s, 60 s long, 2 s warm-up).
inline PlatoonOptions short_platoon(const std::filesystem::path& dir, int followers, Disturbance kind,
                                    BackendKind backend = BackendKind::kLibsumo) {
  PlatoonOptions o;
  o.common = common_options(dir, backend);
  o.followers = followers;
  DisturbanceSpec d;
  d.kind = kind;
  d.start_s = 10.0;
  d.duration_s = 60.0;
  o.profile = builtin_profile(d, 0.1);
  o.warmup_s = 2.0;
  return o;
}

// Starts a Session of `so` on a truncated network file in `dir`: it must fail within `within_s`
// with an InputError naming the file.
inline void expect_broken_scenario_reported(SessionOptions so, const std::filesystem::path& dir, double within_s) {
  const auto net = dir / "broken.net.xml";
  std::ofstream(net) << "<net><edge id=\"x\"><lane id=\"x_0\" length=\"-1\"";  // truncated
  so.net_file = net;
  so.work_dir = dir / "sumo";
  const auto t0 = std::chrono::steady_clock::now();
  try {
    Session session(so);
    ADD_FAILURE() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("broken.net.xml"), std::string::npos) << e.what();
  }
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), within_s);
}

// Child processes of this test process still alive (zombies count: they were not reaped).
inline int child_processes() {
  int n = 0;
  const std::string me = std::to_string(::getpid());
  for (const auto& e : std::filesystem::directory_iterator("/proc")) {
    const std::string name = e.path().filename();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::ifstream in(e.path() / "stat");
    std::string pid, comm, state, ppid;
    in >> pid >> comm >> state >> ppid;
    if (ppid == me) ++n;
  }
  return n;
}

}  // namespace racer::sumo::test
