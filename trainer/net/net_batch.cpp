#include "net/net_batch.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace racer {

NetBatch batch_rows(const NetBatch& b, Eigen::Index at, Eigen::Index len) {
  NetBatch sub;
  sub.seq = b.seq.middleRows(at, len);
  sub.phy = b.phy.middleRows(at, len);
  if (b.target.size() != 0) sub.target = b.target.segment(at, len);
  if (b.target_physics.size() != 0) sub.target_physics = b.target_physics.segment(at, len);
  return sub;
}

void check_net_spec(const NetSpec& spec) {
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

}  // namespace racer
