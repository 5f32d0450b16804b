// NN / PINN / RACER losses on top of the recorded network (net_graph), one reverse pass each.
#include "train/net_loss.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "autodiff/ops.h"
#include "train/net_graph.h"

namespace racer {
namespace {

using ad::Var;

// One tape per thread, scalar type and use, reused across calls: after the first batch of a given
// shape the whole forward + reverse pass runs without heap allocation. Training steps and
// gradient-free evaluations get separate tapes because their batch sizes differ (64 vs thousands):
// sharing one would reallocate every node's matrices twice per epoch.
enum class TapeUse { kGradient, kEvaluate };
template <class S>
struct ThreadTapes {
  ad::Tape<S> gradient, evaluate;
};
template <class S>
ThreadTapes<S>& thread_tapes() {
  thread_local ThreadTapes<S> tapes;
  return tapes;
}
template <class S>
ad::Tape<S>& thread_tape(TapeUse use) {
  auto& tapes = thread_tapes<S>();
  auto& tape = use == TapeUse::kGradient ? tapes.gradient : tapes.evaluate;
  tape.clear();
  return tape;
}

// Windows per recorded graph in net_predict / net_input_derivatives. The graph holds every
// intermediate matrix, in double. With kWindow every LSTM step of every layer is spelled out with
// its tangents (about a dozen nodes of up to 4H x 3B each per step), so a whole test split in one
// graph made `train` peak at 1-2 GB RSS. A chunk is sized to about kAnalysisSteps window-steps
// (layers x steps x windows); the other derivatives use the fused layer and need far less.
constexpr Eigen::Index kAnalysisSteps = 320;
constexpr Eigen::Index kAnalysisChunk = 128;

Eigen::Index analysis_chunk(const NetSpec& spec, net_graph::Tangent tangent) {
  if (tangent != net_graph::Tangent::kWindow) return kAnalysisChunk;
  const Eigen::Index per_window = Eigen::Index{spec.layers} * spec.seq_len;
  return std::clamp<Eigen::Index>(kAnalysisSteps / per_window, 8, kAnalysisChunk);
}

NetBatch batch_rows(const NetBatch& b, Eigen::Index at, Eigen::Index len) {
  NetBatch sub;
  sub.seq = b.seq.middleRows(at, len);
  sub.phy = b.phy.middleRows(at, len);
  if (b.target.size() != 0) sub.target = b.target.segment(at, len);
  if (b.target_physics.size() != 0) sub.target_physics = b.target_physics.segment(at, len);
  return sub;
}

void check_spec(const NetSpec& spec) {
  auto bad = [](const std::string& what) { throw std::invalid_argument("net: " + what); };
  if (spec.layers < 1 || spec.hidden < 1 || spec.seq_len < 1 || spec.dense < 1 || spec.merge < 1)
    bad("layers, hidden, seq_len, dense and merge must all be >= 1");
  for (double s : spec.seq_std)
    if (!(std::isfinite(s) && s > 0)) bad("seq_std must be finite and > 0");
  for (double s : spec.phy_std)
    if (!(std::isfinite(s) && s > 0)) bad("phy_std must be finite and > 0");
  if (spec.seq_increments) {
    for (double s : spec.inc_std)
      if (!(std::isfinite(s) && s > 0)) bad("inc_std must be finite and > 0");
  }
}

template <class S>
LossTerms loss_impl(const NetSpec& spec, const NetWeights& w, const NetBatch& batch, const LossConfig& cfg,
                    NetWeights* grad) {
  check_spec(spec);
  check_net_weights(spec, w);
  net_graph::check_batch(spec, batch, /*need_target=*/true, /*need_physics=*/cfg.kind == LossKind::kPinn);
  auto& t = thread_tape<S>(grad != nullptr ? TapeUse::kGradient : TapeUse::kEvaluate);
  const int B = static_cast<int>(batch.seq.rows());
  const auto wv = net_graph::record_weights(t, w, grad != nullptr);
  const auto tangent = cfg.derivative == RdcDerivative::kPhy     ? net_graph::Tangent::kPhy
                       : cfg.derivative == RdcDerivative::kTotal ? net_graph::Tangent::kTotal
                                                                 : net_graph::Tangent::kWindow;
  const auto out = net_graph::record_net(t, spec, wv, batch, tangent);

  const Var y = t.leaf(batch.target.transpose(), false);
  const Var mse = mean(t, square(t, sub(t, out.a, y)));
  Var mse_physics;
  if (batch.target_physics.size() != 0) mse_physics = mean(t, square(t, sub(t, out.a, t.leaf(batch.target_physics.transpose(), false))));
  // Penalties on the sign of each derivative: da/dv <= 0, da/ds >= 0, da/dr >= 0.
  const Var pv = mean(t, relu(t, slice_cols(t, out.da, 0, B)));
  const Var ps = mean(t, relu(t, affine(t, slice_cols(t, out.da, B, B), S(-1), S(0))));
  const Var pr = mean(t, relu(t, affine(t, slice_cols(t, out.da, 2 * B, B), S(-1), S(0))));

  Var total = mse;
  Var equilibrium;
  if (cfg.equilibrium_weight > 0 && spec.physics) {
    // The same weights on the batch's speeds at the physics' equilibrium (no tangents needed).
    const NetBatch eq_batch = equilibrium_batch(spec, batch);
    Var correction;
    if (spec.physics->law == PhysicsLaw::kAcc) {
      // The correction itself, B tanh(c / B), before the law's arbitration: where the set speed or
      // a limit binds at the equilibrium the prediction no longer moves with c, and an anchor on the
      // prediction would have no gradient there while the correction stayed where it was.
      NetSpec bare = spec;
      bare.physics.reset();
      const auto c = net_graph::record_net(t, bare, wv, eq_batch, net_graph::Tangent::kNone);
      const S bound = static_cast<S>(spec.physics->bound);
      correction = affine(t, tanh(t, affine(t, c.a, S(1) / bound, S(0))), bound, S(0));
    } else {
      // OVRV's acceleration is 0 at its equilibrium: the prediction there IS the (gated) correction.
      correction = net_graph::record_net(t, spec, wv, eq_batch, net_graph::Tangent::kNone).a;
    }
    equilibrium = mean(t, square(t, correction));
  }
  switch (cfg.kind) {
    case LossKind::kMse: break;
    case LossKind::kPinn: total = lincomb(t, mse, S(cfg.alpha), mse_physics, S(1.0 - cfg.alpha)); break;
    case LossKind::kRacer:
      total = lincomb(t, mse, S(cfg.mse_weight), pv, S(cfg.lambda[0]));
      total = lincomb(t, total, S(1), ps, S(cfg.lambda[1]));
      total = lincomb(t, total, S(1), pr, S(cfg.lambda[2]));
      break;
  }
  if (equilibrium.valid()) total = lincomb(t, total, S(1), equilibrium, S(cfg.equilibrium_weight));
  LossTerms terms;
  terms.total = static_cast<double>(t.scalar(total));
  terms.mse = static_cast<double>(t.scalar(mse));
  terms.mse_physics = mse_physics.valid() ? static_cast<double>(t.scalar(mse_physics)) : 0.0;
  terms.rdc_v = static_cast<double>(t.scalar(pv));
  terms.rdc_s = static_cast<double>(t.scalar(ps));
  terms.rdc_r = static_cast<double>(t.scalar(pr));
  terms.equilibrium = equilibrium.valid() ? static_cast<double>(t.scalar(equilibrium)) : 0.0;
  if (grad != nullptr) {
    t.backward(total);
    net_graph::copy_gradients(t, wv, grad);
  }
  return terms;
}

}  // namespace

void release_thread_tapes() {
  thread_tapes<float>().gradient.release();
  thread_tapes<float>().evaluate.release();
  thread_tapes<double>().gradient.release();
  thread_tapes<double>().evaluate.release();
}

void check_net_weights(const NetSpec& spec, const NetWeights& w) {
  auto expect = [](const std::string& name, Eigen::Index r, Eigen::Index c, Eigen::Index want_r, Eigen::Index want_c) {
    if (r != want_r || c != want_c)
      throw std::invalid_argument("net weights: " + name + " is " + std::to_string(r) + "x" + std::to_string(c) +
                                  ", the spec needs " + std::to_string(want_r) + "x" + std::to_string(want_c));
  };
  const Eigen::Index H = spec.hidden, D = spec.dense, M = spec.merge;
  if (static_cast<int>(w.lstm.size()) != spec.layers)
    throw std::invalid_argument("net weights: " + std::to_string(w.lstm.size()) + " LSTM layers, the spec needs " +
                                std::to_string(spec.layers));
  for (std::size_t l = 0; l < w.lstm.size(); ++l) {
    const std::string p = "lstm[" + std::to_string(l) + "].";
    const Eigen::Index in = l == 0 ? NetSpec::kSeqFeatures : H;
    expect(p + "W_ih", w.lstm[l].W_ih.rows(), w.lstm[l].W_ih.cols(), 4 * H, in);
    expect(p + "W_hh", w.lstm[l].W_hh.rows(), w.lstm[l].W_hh.cols(), 4 * H, H);
    expect(p + "b", w.lstm[l].b.rows(), 1, 4 * H, 1);
  }
  expect("seq_W", w.seq_W.rows(), w.seq_W.cols(), D, H);
  expect("seq_b", w.seq_b.rows(), 1, D, 1);
  expect("phy_W", w.phy_W.rows(), w.phy_W.cols(), D, NetSpec::kPhyFeatures);
  expect("phy_b", w.phy_b.rows(), 1, D, 1);
  expect("merge_W", w.merge_W.rows(), w.merge_W.cols(), M, 2 * D);
  expect("merge_b", w.merge_b.rows(), 1, M, 1);
  expect("out_W", w.out_W.rows(), w.out_W.cols(), 1, M);
  expect("out_b", w.out_b.rows(), 1, 1, 1);
}

LossTerms net_loss(const NetSpec& spec, const NetWeights& w, const NetBatch& batch, const LossConfig& cfg,
                   NetWeights* grad) {
  if (cfg.precision == Precision::kFloat) return loss_impl<float>(spec, w, batch, cfg, grad);
  return loss_impl<double>(spec, w, batch, cfg, grad);
}

NetBatch equilibrium_batch(const NetSpec& spec, const NetBatch& batch) {
  if (!spec.physics) throw std::invalid_argument("net: equilibrium_batch needs a physics head (racer-phys)");
  const PhysicsHead& h = *spec.physics;
  const Eigen::Index B = batch.phy.rows();
  const int rows = spec.history_length();
  NetBatch eq;
  eq.seq.resize(B, Eigen::Index{rows} * NetSpec::kSeqFeatures);
  eq.phy.resize(B, NetSpec::kPhyFeatures);
  for (Eigen::Index b = 0; b < B; ++b) {
    const double v = batch.phy(b, 0), s = physics_equilibrium_gap(h, v);
    for (int k = 0; k < rows; ++k) {  // [s, v, vl, r], vl = v
      eq.seq(b, k * NetSpec::kSeqFeatures + 0) = s;
      eq.seq(b, k * NetSpec::kSeqFeatures + 1) = v;
      eq.seq(b, k * NetSpec::kSeqFeatures + 2) = v;
      eq.seq(b, k * NetSpec::kSeqFeatures + 3) = 0.0;
    }
    eq.phy(b, 0) = v;
    eq.phy(b, 1) = s;
    eq.phy(b, 2) = 0.0;
  }
  return eq;
}

Eigen::VectorXd net_predict(const NetSpec& spec, const NetWeights& w, const NetBatch& batch) {
  check_spec(spec);
  check_net_weights(spec, w);
  net_graph::check_batch(spec, batch, false, false);
  const Eigen::Index n = batch.seq.rows();
  Eigen::VectorXd a(n);
  for (Eigen::Index at = 0; at < n; at += kAnalysisChunk) {
    const Eigen::Index len = std::min(kAnalysisChunk, n - at);
    const NetBatch sub = batch_rows(batch, at, len);
    auto& t = thread_tape<double>(TapeUse::kEvaluate);
    const auto wv = net_graph::record_weights(t, w, false);
    const auto out = net_graph::record_net(t, spec, wv, sub, net_graph::Tangent::kNone);
    a.segment(at, len) = t.value(out.a).transpose();
  }
  return a;
}

Eigen::MatrixXd net_input_derivatives(const NetSpec& spec, const NetWeights& w, const NetBatch& batch,
                                      InputDerivative which) {
  check_spec(spec);
  check_net_weights(spec, w);
  net_graph::check_batch(spec, batch, false, false);
  const auto tangent = which == InputDerivative::kPhy     ? net_graph::Tangent::kPhy
                       : which == InputDerivative::kTotal ? net_graph::Tangent::kTotal
                                                          : net_graph::Tangent::kWindow;
  const Eigen::Index n = batch.seq.rows();
  Eigen::MatrixXd d(n, 3);
  const Eigen::Index chunk = analysis_chunk(spec, tangent);
  for (Eigen::Index at = 0; at < n; at += chunk) {
    const Eigen::Index len = std::min(chunk, n - at);
    const NetBatch sub = batch_rows(batch, at, len);
    auto& t = thread_tape<double>(TapeUse::kEvaluate);
    const auto wv = net_graph::record_weights(t, w, false);
    const auto out = net_graph::record_net(t, spec, wv, sub, tangent);
    const auto& da = t.value(out.da);
    for (int j = 0; j < 3; ++j) d.block(at, j, len, 1) = da.middleCols(j * len, len).transpose();
  }
  return d;
}

}  // namespace racer
