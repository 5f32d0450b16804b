// NN / PINN / RACER losses on top of the recorded network (net_graph), one reverse pass each.
#include "train/net_loss.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "autodiff/ops.h"
#include "net/net_graph.h"
#include "net/thread_tapes.h"

namespace racer {
namespace {

using ad::Var;

// Whether the total's gradient w.r.t. every weight is exactly zero, so that the reverse pass can
// be skipped. It is for racer-s's window batch, which carries the RDC penalties alone (mse_weight
// 0, no equilibrium term: trainer.h, StreamConfig): where every penalised derivative already has
// the right sign, each penalty's ReLU has slope 0 everywhere (dA = dC .* [A > 0], ops.cpp) and so
// has every weight; on real data that is nearly every batch. The same weights as with the
// reverse pass, to the bit (the skipped contribution is zeros). A non-finite prediction or
// derivative is never skipped: its reverse pass may carry NaN, which the trainer must see.
template <class S>
bool gradient_is_zero(const ad::Tape<S>& t, const LossConfig& cfg, Var a, Var da, int B, bool has_equilibrium) {
  if (cfg.kind != LossKind::kRacer || cfg.mse_weight != 0.0 || has_equilibrium || !da.valid()) return false;
  const auto& d = t.value(da);
  if (!t.value(a).allFinite() || !d.allFinite()) return false;
  // Blocks [da/dv | da/ds | da/dr]; the sign each must have for its ReLU to be off.
  const bool v_ok = cfg.lambda[0] == 0.0 || (d.leftCols(B).array() <= S(0)).all();
  const bool s_ok = cfg.lambda[1] == 0.0 || (d.middleCols(B, B).array() >= S(0)).all();
  const bool r_ok = cfg.lambda[2] == 0.0 || (d.rightCols(B).array() >= S(0)).all();
  return v_ok && s_ok && r_ok;
}

template <class S>
LossTerms loss_impl(const NetSpec& spec, const NetWeights& w, const NetBatch& batch, const LossConfig& cfg,
                    NetWeights* grad) {
  check_net_spec(spec);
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
    // (Without a reverse pass no gradient is set, and copy_gradients gives zeros of every shape.)
    if (!gradient_is_zero(t, cfg, out.a, out.da, B, equilibrium.valid())) t.backward(total);
    net_graph::copy_gradients(t, wv, grad);
  }
  return terms;
}

}  // namespace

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

}  // namespace racer
