#include "train/checkpoint.h"

#include <cmath>

#include <cstdio>
#include <limits>

#include "common/atomic_file.h"
#include "common/error.h"
#include "common/json_fields.h"

namespace racer {
namespace {

nlohmann::json vector_json(const Eigen::VectorXd& v) {
  return std::vector<double>(v.data(), v.data() + v.size());
}

Eigen::VectorXd vector_from(const nlohmann::json& parent, const std::string& key, const JsonFields& f,
                            Eigen::Index n) {
  const std::vector<double> values = f.numbers(parent, key);
  if (static_cast<Eigen::Index>(values.size()) != n) {
    f.fail(key, "has " + std::to_string(values.size()) + " values, the network has " + std::to_string(n) +
                    " weights");
  }
  return Eigen::Map<const Eigen::VectorXd>(values.data(), n);
}

std::string hex64(std::uint64_t x) {
  char buf[20];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(x));
  return buf;
}

LossTerms loss_terms_from(const nlohmann::json& j, const JsonFields& f) {
  LossTerms t;
  t.total = f.number(j, "total");
  t.mse = f.number(j, "mse");
  // "mse_ovrv" in checkpoints written before PINN's physics could be the ACC law.
  t.mse_physics = j.contains("mse_physics") || !j.contains("mse_ovrv") ? f.number(j, "mse_physics") : f.number(j, "mse_ovrv");
  t.rdc_v = f.number(j, "rdc_v");
  t.rdc_s = f.number(j, "rdc_s");
  t.rdc_r = f.number(j, "rdc_r");
  if (j.contains("rollout")) t.rollout = f.number(j, "rollout");  // absent before rollout training existed
  if (j.contains("equilibrium")) t.equilibrium = f.number(j, "equilibrium");  // racer-phys's anchor only
  return t;
}

int int_in(const nlohmann::json& j, const std::string& key, const JsonFields& f, long long lo, long long hi) {
  const long long x = f.integer(j, key);
  if (x < lo || x > hi) f.fail(key, "is " + std::to_string(x) + ", outside " + std::to_string(lo) + ".." + std::to_string(hi));
  return static_cast<int>(x);
}

}  // namespace

std::filesystem::path checkpoint_path(const std::filesystem::path& model_path) {
  return std::filesystem::path(model_path.string() + ".ckpt");
}

nlohmann::json loss_terms_to_json(const LossTerms& t) {
  nlohmann::json j = {{"total", t.total}, {"mse", t.mse},     {"mse_physics", t.mse_physics},
                      {"rdc_v", t.rdc_v}, {"rdc_s", t.rdc_s}, {"rdc_r", t.rdc_r}, {"rollout", t.rollout}};
  // Only a run with the anchor has it (racer-phys): every other record stays as it was.
  if (t.equilibrium != 0) j["equilibrium"] = t.equilibrium;
  return j;
}

nlohmann::json history_to_json(const std::vector<EpochRecord>& history) {
  nlohmann::json h = nlohmann::json::array();
  for (const auto& r : history) {
    nlohmann::json e = {{"epoch", r.epoch},
                        {"train", loss_terms_to_json(r.train)},
                        {"val", loss_terms_to_json(r.val)},
                        {"seconds", r.seconds}};
    // The model-selection score (closed-loop validation spacing RMSE), when training used one.
    if (!std::isnan(r.score)) e["score"] = std::isfinite(r.score) ? nlohmann::json(r.score) : nlohmann::json("inf");
    h.push_back(std::move(e));
  }
  return h;
}

nlohmann::json checkpoint_to_json(const nlohmann::json& run, const TrainState& s) {
  nlohmann::json rng = nlohmann::json::array();
  for (auto word : s.epoch_rng) rng.push_back(hex64(word));
  nlohmann::json state = {
      {"epochs_done", s.epochs_done},
      {"batches_done", s.batches_done},
      {"partial_sum", loss_terms_to_json(s.partial_sum)},
      {"partial_seconds", s.partial_seconds},
      {"epoch_rng", rng},
      {"params", vector_json(s.params)},
      {"adam", {{"t", s.adam.t}, {"m", vector_json(s.adam.m)}, {"v", vector_json(s.adam.v)}}},
      {"best_epoch", s.best_epoch},
      {"wait", s.wait},
      {"finished", s.finished},
      {"history", history_to_json(s.history)},
  };
  // The untrained weights' record (select_initial), as an epoch-0 history entry.
  if (s.initial) state["initial"] = history_to_json({*s.initial}).at(0);
  // Before the first epoch there is no best yet (infinite loss, which JSON cannot hold).
  if (s.best_params.size() > 0) {
    state["best_val"] = s.best_val;
    state["best_params"] = vector_json(s.best_params);
  }
  return {{"format", kCheckpointFormat}, {"version", kCheckpointVersion}, {"run", run}, {"state", state}};
}

void save_checkpoint(const std::filesystem::path& path, const nlohmann::json& run, const TrainState& state) {
  // Replacing our own earlier checkpoint is intended; the rename keeps the old one until the new one is whole.
  write_file_atomically(path, checkpoint_to_json(run, state).dump() + "\n", Overwrite::kYes);
}

TrainState checkpoint_from_json(const nlohmann::json& doc, const std::string& source, const nlohmann::json& run,
                                Eigen::Index n) {
  const JsonFields root{source, ""};
  if (!doc.is_object()) throw InputError(source, 0, "", "not a racer training checkpoint (expected a JSON object)");
  if (root.string(doc, "format") != kCheckpointFormat) root.fail("format", std::string("is not '") + kCheckpointFormat + "'");
  if (root.integer(doc, "version") != kCheckpointVersion) {
    root.fail("version", "is not " + std::to_string(kCheckpointVersion) + ", the version this racer writes");
  }
  const nlohmann::json& saved_run = root.object(doc, "run");
  const JsonFields rf = root.child("run");
  for (const auto& [key, value] : run.items()) {
    if (key == "max_epochs") continue;
    if (!saved_run.contains(key) || saved_run.at(key) != value) {
      rf.fail(key, "differs from this run's (checkpoint: " +
                       (saved_run.contains(key) ? saved_run.at(key).dump() : std::string("absent")) +
                       ", now: " + value.dump() + "); resume with the same data and settings, or "
                       "start afresh with --force");
    }
  }
  const nlohmann::json& j = root.object(doc, "state");
  const JsonFields f = root.child("state");
  TrainState s;
  s.epochs_done = int_in(j, "epochs_done", f, 0, 1000000);
  s.batches_done = static_cast<std::size_t>(int_in(j, "batches_done", f, 0, std::numeric_limits<int>::max()));
  s.partial_sum = loss_terms_from(f.object(j, "partial_sum"), f.child("partial_sum"));
  s.partial_seconds = f.number(j, "partial_seconds");
  if (!j.contains("epoch_rng") || !j.at("epoch_rng").is_array() || j.at("epoch_rng").size() != 4) {
    f.fail("epoch_rng", "must be an array of 4 hex strings");
  }
  for (std::size_t i = 0; i < 4; ++i) {
    const auto& w = j.at("epoch_rng").at(i);
    std::size_t used = 0;
    unsigned long long x = 0;
    bool ok = w.is_string() && !w.get<std::string>().empty() && w.get<std::string>().size() <= 16;
    if (ok) {
      try {
        x = std::stoull(w.get<std::string>(), &used, 16);
      } catch (const std::exception&) {
        ok = false;
      }
      ok = ok && used == w.get<std::string>().size();
    }
    if (!ok) f.fail("epoch_rng", "word " + std::to_string(i) + " is not a 64-bit hex string");
    s.epoch_rng[i] = x;
  }
  s.params = vector_from(j, "params", f, n);
  const nlohmann::json& adam = f.object(j, "adam");
  const JsonFields af = f.child("adam");
  s.adam.t = af.integer(adam, "t");
  if (s.adam.t < 0) af.fail("t", "is negative");
  s.adam.m = vector_from(adam, "m", af, n);
  s.adam.v = vector_from(adam, "v", af, n);
  if ((s.adam.v.array() < 0).any()) af.fail("v", "holds negative second moments");
  s.best_epoch = int_in(j, "best_epoch", f, 0, s.epochs_done);
  s.wait = int_in(j, "wait", f, 0, s.epochs_done);
  if (!j.contains("finished") || !j.at("finished").is_boolean()) f.fail("finished", "must be true or false");
  s.finished = j.at("finished").get<bool>();
  if (j.contains("best_params")) {
    s.best_params = vector_from(j, "best_params", f, n);
    s.best_val = f.number(j, "best_val");
  }
  auto record_from = [](const nlohmann::json& h, const JsonFields& parent, const std::string& key, int first_epoch) {
    if (!h.is_object()) parent.fail(key, "must be an object");
    const JsonFields ef = parent.child(key);
    EpochRecord r;
    r.epoch = int_in(h, "epoch", ef, first_epoch, first_epoch == 0 ? 0 : 1000000);
    r.train = loss_terms_from(ef.object(h, "train"), ef.child("train"));
    r.val = loss_terms_from(ef.object(h, "val"), ef.child("val"));
    r.seconds = ef.number(h, "seconds");
    if (h.contains("score")) {
      r.score = h.at("score") == "inf" ? std::numeric_limits<double>::infinity() : ef.number(h, "score");
    }
    return r;
  };
  if (j.contains("initial")) s.initial = record_from(j.at("initial"), f, "initial", 0);
  if (!j.contains("history") || !j.at("history").is_array()) f.fail("history", "must be an array");
  const JsonFields hf = f.child("history");
  for (std::size_t i = 0; i < j.at("history").size(); ++i) {
    s.history.push_back(record_from(j.at("history").at(i), hf, std::to_string(i), 1));
  }
  if (static_cast<int>(s.history.size()) != s.epochs_done) {
    f.fail("history", "has " + std::to_string(s.history.size()) + " epochs, epochs_done says " +
                          std::to_string(s.epochs_done));
  }
  return s;
}

TrainState load_checkpoint(const std::filesystem::path& path, const nlohmann::json& run, Eigen::Index n) {
  const std::string text = read_file(path);
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    throw InputError(path.string(), 0, "", std::string("not valid JSON (truncated or corrupt checkpoint): ") + e.what());
  }
  return checkpoint_from_json(doc, path.string(), run, n);
}

}  // namespace racer
