// Predictions and input derivatives on the recorded network (net_graph), in double, in chunks.
#include "net/net_eval.h"

#include <algorithm>

#include "net/net_graph.h"
#include "net/thread_tapes.h"

namespace racer {
namespace {

// Windows per recorded graph in net_predict / net_input_derivatives. The graph holds every
// intermediate matrix, in double. With kWindow every LSTM step of every layer is spelled out with
// its tangents (about a dozen nodes of up to 4H x 3B each per step), so a whole test split in one
// graph made `train`'s peak memory (its last line prints it) grow with the split to gigabytes. A chunk is sized to about kAnalysisSteps window-steps
// (layers x steps x windows); the other derivatives use the fused layer and need far less.
constexpr Eigen::Index kAnalysisSteps = 320;
constexpr Eigen::Index kAnalysisChunk = 128;

Eigen::Index analysis_chunk(const NetSpec& spec, net_graph::Tangent tangent) {
  if (tangent != net_graph::Tangent::kWindow) return kAnalysisChunk;
  const Eigen::Index per_window = Eigen::Index{spec.layers} * spec.seq_len;
  return std::clamp<Eigen::Index>(kAnalysisSteps / per_window, 8, kAnalysisChunk);
}

}  // namespace

Eigen::VectorXd net_predict(const NetSpec& spec, const NetWeights& w, const NetBatch& batch) {
  check_net_spec(spec);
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
  check_net_spec(spec);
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
