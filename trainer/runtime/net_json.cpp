// The learned network's "params" object in the model file, and the validation of a network: every
// size in range, every weight of the shape net_spec.h prescribes, everything finite, std > 0.
// Loading checks each shape against the spec BEFORE allocating, so a corrupt or hostile file costs
// at most its own size in memory and time, and every failure is an InputError naming the field.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>

#include "common/error.h"
#include "models/net_monotone.h"
#include "runtime/net_model.h"

namespace racer {
namespace {

using nlohmann::json;

const std::array<const char*, NetSpec::kSeqFeatures> kSeqFeatureNames{"s", "v", "vl", "r"};
const std::array<const char*, NetSpec::kPhyFeatures> kPhyFeatureNames{"v", "s", "r"};

std::string shape(Eigen::Index rows, Eigen::Index cols) { return std::to_string(rows) + "x" + std::to_string(cols); }

// Row-major, so the file reads like the matrix (and matches numpy / PyTorch's default layout).
json matrix_to_json(const Eigen::MatrixXd& m) {
  json data = json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) {
    for (Eigen::Index c = 0; c < m.cols(); ++c) data.push_back(m(r, c));
  }
  return {{"rows", m.rows()}, {"cols", m.cols()}, {"data", std::move(data)}};
}

// Reads parent[key] as an expected_rows x expected_cols matrix. The shape is compared with the
// expectation before the data is looked at, so nothing is allocated for a wrong shape.
Eigen::MatrixXd matrix_from_json(const json& parent, const std::string& key, Eigen::Index expected_rows,
                                 Eigen::Index expected_cols, const JsonFields& f) {
  const json& m = f.object(parent, key);
  const JsonFields mf = f.child(key);
  const long long rows = mf.integer(m, "rows");
  const long long cols = mf.integer(m, "cols");
  if (rows != expected_rows || cols != expected_cols) {
    f.fail(key, "expected " + shape(expected_rows, expected_cols) + ", got " + std::to_string(rows) + "x" +
                    std::to_string(cols));
  }
  if (!m.contains("data")) mf.fail("data", "missing");
  const json& data = m.at("data");
  if (!data.is_array()) mf.fail("data", "must be an array of numbers");
  const std::size_t expected_size = static_cast<std::size_t>(rows * cols);
  if (data.size() != expected_size) {
    mf.fail("data", "has " + std::to_string(data.size()) + " numbers, expected " + shape(rows, cols) + " = " +
                        std::to_string(expected_size));
  }
  Eigen::MatrixXd out(rows, cols);
  for (std::size_t i = 0; i < expected_size; ++i) {
    const json& x = data[i];
    const std::string where = "data[" + std::to_string(i) + "]";
    if (!x.is_number()) mf.fail(where, "must be a number");
    const double value = x.get<double>();
    if (!std::isfinite(value)) mf.fail(where, "must be finite");
    out(static_cast<Eigen::Index>(i) / cols, static_cast<Eigen::Index>(i) % cols) = value;
  }
  return out;
}

Eigen::VectorXd vector_from_json(const json& parent, const std::string& key, Eigen::Index size, const JsonFields& f) {
  return matrix_from_json(parent, key, size, 1, f);
}

int bounded_integer(const json& parent, const std::string& key, int lo, int hi, const JsonFields& f) {
  const long long x = f.integer(parent, key);
  if (x < lo || x > hi) {
    f.fail(key, "must be in " + std::to_string(lo) + ".." + std::to_string(hi) + ", got " + std::to_string(x));
  }
  return static_cast<int>(x);
}

template <std::size_t N>
void read_features(const json& norm, const std::string& key, const std::array<const char*, N>& expected,
                   const JsonFields& f) {
  if (!norm.contains(key)) f.fail(key, "missing");
  const json& names = norm.at(key);
  bool ok = names.is_array() && names.size() == N;
  for (std::size_t i = 0; ok && i < N; ++i) ok = names[i].is_string() && names[i].get<std::string>() == expected[i];
  if (!ok) {
    std::string want;
    for (const char* name : expected) want += (want.empty() ? "" : ", ") + std::string(name);
    f.fail(key, "must be [" + want + "] (the feature order this racer's network reads)");
  }
}

template <std::size_t N>
std::array<double, N> read_stats(const json& norm, const std::string& key, const JsonFields& f) {
  const std::vector<double> values = f.numbers(norm, key);  // finite or InputError
  if (values.size() != N) {
    f.fail(key, "has " + std::to_string(values.size()) + " numbers, expected " + std::to_string(N));
  }
  std::array<double, N> out{};
  std::copy(values.begin(), values.end(), out.begin());
  return out;
}

void check_range(int value, const std::string& key, int lo, int hi, const JsonFields& f) {
  if (value < lo || value > hi) {
    f.fail(key, "must be in " + std::to_string(lo) + ".." + std::to_string(hi) + ", got " + std::to_string(value));
  }
}

template <class M>
void check_shape(const M& m, Eigen::Index rows, Eigen::Index cols, const std::string& key, const JsonFields& f) {
  if (m.rows() != rows || m.cols() != cols) {
    f.fail(key, "expected " + shape(rows, cols) + ", got " + shape(m.rows(), m.cols()));
  }
  if (!m.allFinite()) f.fail(key, "must be finite");
}

template <std::size_t N>
void check_stats(const std::array<double, N>& mean, const std::array<double, N>& stdev, const std::string& prefix,
                 const JsonFields& f) {
  for (std::size_t i = 0; i < N; ++i) {
    const std::string at = "[" + std::to_string(i) + "]";
    if (!std::isfinite(mean[i])) f.fail(prefix + "_mean" + at, "must be finite");
    if (!std::isfinite(stdev[i]) || !(stdev[i] > 0.0)) {
      f.fail(prefix + "_std" + at, "must be finite and > 0, got " + std::to_string(stdev[i]));
    }
  }
}

const char* const kPhyNames[3] = {"v", "s", "r"};

}  // namespace

json physics_head_to_json(const PhysicsHead& h) {
  json env = json::object(), ramp = json::object();
  for (std::size_t i = 0; i < 3; ++i) {
    env[kPhyNames[i]] = {h.lo[i], h.hi[i]};
    ramp[kPhyNames[i]] = std::isfinite(h.ramp[i]) ? json(h.ramp[i]) : json(nullptr);  // null: no fade
  }
  if (h.law == PhysicsLaw::kAcc) {
    return {{"law", "acc"}, {"params", acc_params_to_json(h.acc)}, {"bound", h.bound}, {"envelope", env}};
  }
  return {{"law", "ovrv"}, {"k1", h.k1},      {"k2", h.k2},     {"eta", h.eta},
          {"tau", h.tau},  {"bound", h.bound}, {"envelope", env}, {"ramp", ramp}};
}

namespace {

// The envelope [lo, hi] per X_phy coordinate.
void envelope_from_json(const json& p, const JsonFields& f, PhysicsHead& h) {
  const json& env = f.object(p, "envelope");
  const JsonFields ef = f.child("envelope");
  for (std::size_t i = 0; i < 3; ++i) {
    const std::vector<double> range = ef.numbers(env, kPhyNames[i]);
    if (range.size() != 2) ef.fail(kPhyNames[i], "must be [lo, hi]");
    h.lo[i] = range[0];
    h.hi[i] = range[1];
  }
}

PhysicsHead physics_from_json(const json& p, const JsonFields& f) {
  const std::string law = f.string(p, "law");
  if (law == "acc") {
    // The ACC law's own validation names a bad parameter; the head does not fade (ramps +inf).
    PhysicsHead h = make_acc_physics_head(acc_params_from_json(f.object(p, "params"), f.child("params")),
                                          f.number(p, "bound"), {}, {});
    envelope_from_json(p, f, h);
    return h;
  }
  if (law != "ovrv") f.fail("law", "must be \"acc\" or \"ovrv\" (the physics a correction is built on)");
  PhysicsHead h;
  h.k1 = f.number(p, "k1");
  h.k2 = f.number(p, "k2");
  h.eta = f.number(p, "eta");
  h.tau = f.number(p, "tau");
  h.bound = f.number(p, "bound");
  envelope_from_json(p, f, h);
  const json& ramp = f.object(p, "ramp");
  const JsonFields rf = f.child("ramp");
  for (std::size_t i = 0; i < 3; ++i) {
    if (!ramp.contains(kPhyNames[i])) rf.fail(kPhyNames[i], "missing (a number, or null for no fade)");
    h.ramp[i] = ramp.at(kPhyNames[i]).is_null() ? std::numeric_limits<double>::infinity() : rf.number(ramp, kPhyNames[i]);
  }
  return h;
}

}  // namespace

json net_params_to_json(const NetSpec& spec, const NetWeights& weights) {
  json norm = {{"seq_features", kSeqFeatureNames}, {"seq_mean", spec.seq_mean}, {"seq_std", spec.seq_std},
               {"phy_features", kPhyFeatureNames}, {"phy_mean", spec.phy_mean}, {"phy_std", spec.phy_std}};
  if (spec.seq_increments) {
    norm["increment_mean"] = spec.inc_mean;
    norm["increment_std"] = spec.inc_std;
  }
  json spec_json = {{"layers", spec.layers},
                    {"hidden", spec.hidden},
                    {"seq_len", spec.seq_len},
                    {"dense", spec.dense},
                    {"merge", spec.merge},
                    {"seq_sees_current", spec.seq_sees_current},
                    {"monotone", spec.monotone},
                    {"seq_input", spec.seq_increments ? "increments" : "levels"},
                    {"history_length", spec.history_length()},  // informative; derived on load
                    {"normalisation", std::move(norm)}};
  if (spec.physics) spec_json["physics"] = physics_head_to_json(*spec.physics);
  // Written only for streaming nets, so the files of every other kind stay as they were.
  if (spec.streaming) spec_json["streaming"] = true;
  json lstm = json::array();
  for (const auto& layer : weights.lstm) {
    lstm.push_back({{"W_ih", matrix_to_json(layer.W_ih)},
                    {"W_hh", matrix_to_json(layer.W_hh)},
                    {"b", matrix_to_json(layer.b)}});
  }
  json w = {{"lstm", std::move(lstm)},
            {"seq_W", matrix_to_json(weights.seq_W)},
            {"seq_b", matrix_to_json(weights.seq_b)},
            {"phy_W", matrix_to_json(weights.phy_W)},
            {"phy_b", matrix_to_json(weights.phy_b)},
            {"merge_W", matrix_to_json(weights.merge_W)},
            {"merge_b", matrix_to_json(weights.merge_b)},
            {"out_W", matrix_to_json(weights.out_W)},
            {"out_b", matrix_to_json(weights.out_b)}};
  return {{"spec", std::move(spec_json)}, {"weights", std::move(w)}};
}

NetSpec net_spec_from_json(const json& params, const JsonFields& f) {
  const json& s = f.object(params, "spec");
  const JsonFields sf = f.child("spec");
  NetSpec spec;
  spec.layers = bounded_integer(s, "layers", 1, NetLimits::kMaxLayers, sf);
  spec.hidden = bounded_integer(s, "hidden", 1, NetLimits::kMaxHidden, sf);
  spec.seq_len = bounded_integer(s, "seq_len", 1, NetLimits::kMaxSeqLen, sf);
  spec.dense = bounded_integer(s, "dense", 1, NetLimits::kMaxDense, sf);
  spec.merge = bounded_integer(s, "merge", 1, NetLimits::kMaxDense, sf);
  if (!s.contains("seq_sees_current")) sf.fail("seq_sees_current", "missing");
  if (!s.at("seq_sees_current").is_boolean()) sf.fail("seq_sees_current", "must be true or false");
  spec.seq_sees_current = s.at("seq_sees_current").get<bool>();
  // Optional: files written before the monotone variant existed are not monotone.
  if (s.contains("monotone")) {
    if (!s.at("monotone").is_boolean()) sf.fail("monotone", "must be true or false");
    spec.monotone = s.at("monotone").get<bool>();
  }
  // Optional: files written before racer-mi existed read levels.
  if (s.contains("seq_input")) {
    const json& in = s.at("seq_input");
    if (!in.is_string() || (in != "levels" && in != "increments")) sf.fail("seq_input", "must be \"levels\" or \"increments\"");
    spec.seq_increments = in == "increments";  // which kinds may: check_net_kind
  }
  // Optional: files written before racer-s existed do not stream.
  if (s.contains("streaming")) {
    if (!s.at("streaming").is_boolean()) sf.fail("streaming", "must be true or false");
    spec.streaming = s.at("streaming").get<bool>();  // its rules on the layout: validate_net
  }
  // history_length is written for readers of the file; if present it must agree with the spec.
  if (s.contains("history_length")) {
    const long long h = sf.integer(s, "history_length");
    if (h != spec.history_length()) {
      sf.fail("history_length", "is " + std::to_string(h) + " but seq_len, seq_sees_current and seq_input give " +
                                    std::to_string(spec.history_length()));
    }
  }
  const json& norm = sf.object(s, "normalisation");
  const JsonFields nf = sf.child("normalisation");
  read_features(norm, "seq_features", kSeqFeatureNames, nf);
  read_features(norm, "phy_features", kPhyFeatureNames, nf);
  spec.seq_mean = read_stats<NetSpec::kSeqFeatures>(norm, "seq_mean", nf);
  spec.seq_std = read_stats<NetSpec::kSeqFeatures>(norm, "seq_std", nf);
  spec.phy_mean = read_stats<NetSpec::kPhyFeatures>(norm, "phy_mean", nf);
  spec.phy_std = read_stats<NetSpec::kPhyFeatures>(norm, "phy_std", nf);
  check_stats(spec.seq_mean, spec.seq_std, "seq", nf);
  check_stats(spec.phy_mean, spec.phy_std, "phy", nf);
  if (spec.seq_increments) {
    spec.inc_mean = read_stats<NetSpec::kSeqFeatures>(norm, "increment_mean", nf);
    spec.inc_std = read_stats<NetSpec::kSeqFeatures>(norm, "increment_std", nf);
    check_stats(spec.inc_mean, spec.inc_std, "increment", nf);
  }
  // Optional: only racer-phys files have one (check_net_kind ties it to the kind).
  if (s.contains("physics")) spec.physics = physics_from_json(sf.object(s, "physics"), sf.child("physics"));
  return spec;
}

NetWeights net_weights_from_json(const json& params, const NetSpec& spec, const JsonFields& f) {
  const json& w = f.object(params, "weights");
  const JsonFields wf = f.child("weights");
  const Eigen::Index H = spec.hidden, D = spec.dense, M = spec.merge;
  if (!w.contains("lstm")) wf.fail("lstm", "missing");
  const json& lstm = w.at("lstm");
  if (!lstm.is_array()) wf.fail("lstm", "must be an array of layers");
  if (lstm.size() != static_cast<std::size_t>(spec.layers)) {
    wf.fail("lstm", "has " + std::to_string(lstm.size()) + " layers, but spec.layers is " +
                        std::to_string(spec.layers));
  }
  NetWeights out;
  out.lstm.resize(lstm.size());
  for (std::size_t l = 0; l < lstm.size(); ++l) {
    const std::string key = "lstm[" + std::to_string(l) + "]";
    if (!lstm[l].is_object()) wf.fail(key, "must be an object");
    const JsonFields lf = wf.child(key);
    const Eigen::Index in = l == 0 ? NetSpec::kSeqFeatures : H;
    out.lstm[l].W_ih = matrix_from_json(lstm[l], "W_ih", 4 * H, in, lf);
    out.lstm[l].W_hh = matrix_from_json(lstm[l], "W_hh", 4 * H, H, lf);
    out.lstm[l].b = vector_from_json(lstm[l], "b", 4 * H, lf);
  }
  out.seq_W = matrix_from_json(w, "seq_W", D, H, wf);
  out.seq_b = vector_from_json(w, "seq_b", D, wf);
  out.phy_W = matrix_from_json(w, "phy_W", D, NetSpec::kPhyFeatures, wf);
  out.phy_b = vector_from_json(w, "phy_b", D, wf);
  out.merge_W = matrix_from_json(w, "merge_W", M, 2 * D, wf);
  out.merge_b = vector_from_json(w, "merge_b", M, wf);
  out.out_W = matrix_from_json(w, "out_W", 1, M, wf);
  out.out_b = vector_from_json(w, "out_b", 1, wf);
  return out;
}

void validate_net(const NetSpec& spec, const NetWeights& weights, const JsonFields& where) {
  const JsonFields sf = where.child("spec");
  check_range(spec.layers, "layers", 1, NetLimits::kMaxLayers, sf);
  check_range(spec.hidden, "hidden", 1, NetLimits::kMaxHidden, sf);
  check_range(spec.seq_len, "seq_len", 1, NetLimits::kMaxSeqLen, sf);
  check_range(spec.dense, "dense", 1, NetLimits::kMaxDense, sf);
  check_range(spec.merge, "merge", 1, NetLimits::kMaxDense, sf);
  const JsonFields nf = sf.child("normalisation");
  check_stats(spec.seq_mean, spec.seq_std, "seq", nf);
  check_stats(spec.phy_mean, spec.phy_std, "phy", nf);
  if (spec.seq_increments) check_stats(spec.inc_mean, spec.inc_std, "increment", nf);

  if (spec.streaming && (spec.seq_sees_current || spec.seq_increments || !spec.monotone)) {
    sf.fail("streaming", "requires seq_sees_current == false, seq_input \"levels\" and monotone == true (the carried "
                         "LSTM state must read only past levels, and the current state only the monotone X_phy path)");
  }

  const JsonFields wf = where.child("weights");
  const Eigen::Index H = spec.hidden, D = spec.dense, M = spec.merge;
  if (weights.lstm.size() != static_cast<std::size_t>(spec.layers)) {
    wf.fail("lstm", "has " + std::to_string(weights.lstm.size()) + " layers, but spec.layers is " +
                        std::to_string(spec.layers));
  }
  for (std::size_t l = 0; l < weights.lstm.size(); ++l) {
    const JsonFields lf = wf.child("lstm[" + std::to_string(l) + "]");
    const Eigen::Index in = l == 0 ? NetSpec::kSeqFeatures : H;
    check_shape(weights.lstm[l].W_ih, 4 * H, in, "W_ih", lf);
    check_shape(weights.lstm[l].W_hh, 4 * H, H, "W_hh", lf);
    check_shape(weights.lstm[l].b, 4 * H, 1, "b", lf);
  }
  check_shape(weights.seq_W, D, H, "seq_W", wf);
  check_shape(weights.seq_b, D, 1, "seq_b", wf);
  check_shape(weights.phy_W, D, NetSpec::kPhyFeatures, "phy_W", wf);
  check_shape(weights.phy_b, D, 1, "phy_b", wf);
  check_shape(weights.merge_W, M, 2 * D, "merge_W", wf);
  check_shape(weights.merge_b, M, 1, "merge_b", wf);
  check_shape(weights.out_W, 1, M, "out_W", wf);
  check_shape(weights.out_b, 1, 1, "out_b", wf);
  if (spec.monotone) {
    if (spec.seq_sees_current && !spec.seq_increments) {
      sf.fail("monotone", "requires seq_sees_current == false or seq_input \"increments\" (the LSTM would see the "
                          "current state's level unconstrained)");
    }
    // The guarantee is only as good as the weights: a file that breaks the pattern is refused.
    if (const auto bad = monotone_violation(weights)) wf.fail(bad->field, bad->message + " in a monotone network");
  }
  if (spec.physics) {
    // The head's proof needs the monotone network under it (models/physics_head.h, (1)) and its own
    // conditions (2) and (3).
    if (!spec.monotone || spec.seq_sees_current) {
      sf.fail("physics", "a physics head requires a monotone, past-only network (its proof rests on the sign pattern)");
    }
    if (const auto bad = physics_head_violation(*spec.physics)) sf.child("physics").fail(bad->field, bad->message);
  }
}

void check_net_kind(const std::string& kind, const NetSpec& spec, const JsonFields& where) {
  // The kind's name promises a window layout and a guarantee; a file claiming otherwise is mislabelled.
  const bool past_only_kind = kind == "racer-past" || kind == "racer-m" || kind == "racer-s" || kind == "racer-phys";
  if (past_only_kind && spec.seq_sees_current) {
    where.fail("spec.seq_sees_current", "must be false for kind '" + kind + "' (past-only window)");
  }
  const bool monotone_kind = kind == "racer-m" || kind == "racer-mi" || kind == "racer-s" || kind == "racer-phys";
  if (monotone_kind && !spec.monotone) where.fail("spec.monotone", "must be true for kind '" + kind + "'");
  if (!monotone_kind && spec.monotone) {
    where.fail("spec.monotone", "is true, which only kinds 'racer-m', 'racer-mi', 'racer-s' and 'racer-phys' may be "
                                "(the file says '" + kind + "')");
  }
  if (kind == "racer-s" && !spec.streaming) where.fail("spec.streaming", "must be true for kind 'racer-s'");
  if (kind != "racer-s" && spec.streaming) {
    where.fail("spec.streaming", "is true, which only kind 'racer-s' may be (the file says '" + kind + "')");
  }
  if (kind == "racer-phys" && !spec.physics) where.fail("spec.physics", "missing: kind 'racer-phys' corrects a calibrated physics");
  if (kind != "racer-phys" && spec.physics) {
    where.fail("spec.physics", "is present, which only kind 'racer-phys' may be (the file says '" + kind + "')");
  }
  // The change-reading kinds: racer-mi up to the current row, racer-phys between past rows only.
  const bool change_kind = kind == "racer-mi" || kind == "racer-phys";
  if (change_kind && !spec.seq_increments) {
    where.fail("spec.seq_input", "must be \"increments\" for kind '" + kind + "'");
  }
  if (!change_kind && spec.seq_increments) {
    where.fail("spec.seq_input",
               "is \"increments\", which only kinds 'racer-mi' and 'racer-phys' may be (the file says '" + kind + "')");
  }
  if (kind == "racer-mi" && !spec.seq_sees_current) {
    where.fail("spec.seq_sees_current", "must be true for kind 'racer-mi' (its last change ends at the current row)");
  }
}

}  // namespace racer
