// The learned network's forward pass, batched over vehicles: vehicles are the columns of every
// activation matrix, so one LSTM step of one layer for a whole block of vehicles is a single GEMM
//   z = [W_ih W_hh] * [x_t; h_{t-1}] + b        (4H x n)
// followed by element-wise gates. Vehicles are processed in blocks of kBlock columns so the gate
// matrices stay in L2 cache for large batches (SUMO calls this with ~1000 vehicles per step).
#include "runtime/net_model.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "common/error.h"

namespace racer {
namespace {

// Columns per block: large enough for efficient GEMMs, small enough that the 4H x kBlock gate
// matrix (256 KB at H = 64) stays in L2. bench_runtime at 2x64, N = 1000: 32..256 are within 5% of
// each other, a single block of 1024 is 40% slower.
constexpr Eigen::Index kBlock = 128;

using MatRef = Eigen::Ref<Eigen::MatrixXd>;

// sigma(x) = 1 / (1 + exp(-x)); Eigen vectorises exp for double. exp(-x) overflowing to +inf
// gives the correct limit 0.
void sigmoid_inplace(MatRef x) { x.array() = (1.0 + (-x.array()).exp()).inverse(); }

// tanh(x) = 2 sigma(2x) - 1, through the vectorised exp: Eigen 3.4 has no vectorised double tanh,
// and scalar std::tanh for the cell state alone made the 2x64, N = 1000 pass 35% slower
// (bench_runtime: 29.7 vs 21.9 ms). The absolute error is a few ulp of 1 (<= ~4e-16), far below the
// 1e-12 agreement with the trainer's network; both limits are exact (+-inf -> +-1).
void tanh_inplace(MatRef x) { x.array() = 2.0 / (1.0 + (-2.0 * x.array()).exp()) - 1.0; }

// Per-thread scratch, sized for one model's dimensions and one block of vehicles; reused across
// calls, so steady-state calls do not allocate. thread_local makes concurrent const calls safe.
struct Scratch {
  std::vector<Eigen::MatrixXd> u;  // per layer: [x_t; h_{t-1}] ((input + H) x kBlock)
  std::vector<Eigen::MatrixXd> c;  // per layer: cell state (H x kBlock)
  Eigen::MatrixXd z;               // gates (4H x kBlock)
  Eigen::MatrixXd phy_in;          // z-scored X_phy (3 x kBlock)
  Eigen::MatrixXd cat;             // [seq branch; phy branch] (2D x kBlock)
  Eigen::MatrixXd merged;          // M x kBlock
  Eigen::MatrixXd out;             // 1 x kBlock

  static void fit(Eigen::MatrixXd& m, Eigen::Index rows, Eigen::Index cols) {
    if (m.rows() != rows || m.cols() != cols) m.resize(rows, cols);
  }
  void prepare(const NetSpec& spec) {
    const Eigen::Index H = spec.hidden;
    u.resize(static_cast<std::size_t>(spec.layers));
    c.resize(static_cast<std::size_t>(spec.layers));
    for (std::size_t l = 0; l < u.size(); ++l) {
      fit(u[l], (l == 0 ? NetSpec::kSeqFeatures : H) + H, kBlock);
      fit(c[l], H, kBlock);
    }
    fit(z, 4 * H, kBlock);
    fit(phy_in, NetSpec::kPhyFeatures, kBlock);
    fit(cat, 2 * Eigen::Index{spec.dense}, kBlock);
    fit(merged, spec.merge, kBlock);
    fit(out, 1, kBlock);
  }
};

Scratch& thread_scratch(const NetSpec& spec) {
  thread_local Scratch scratch;
  scratch.prepare(spec);
  return scratch;
}

}  // namespace

const std::vector<std::string>& NetModel::kinds() {
  static const std::vector<std::string> k{"nn", "pinn", "racer", "racer-past", "racer-m", "racer-mi", "racer-phys"};
  return k;
}

NetModel::NetModel(std::string kind, NetSpec spec, NetWeights weights)
    : kind_(std::move(kind)), spec_(spec), weights_(std::move(weights)) {
  const JsonFields where{"network '" + kind_ + "'", ""};
  const auto& k = kinds();
  if (std::find(k.begin(), k.end(), kind_) == k.end()) {
    std::string known;
    for (const auto& name : k) known += (known.empty() ? "" : ", ") + name;
    where.fail("kind", "'" + kind_ + "' is not a network kind (known: " + known + ")");
  }
  check_net_kind(kind_, spec_, where);
  validate_net(spec_, weights_, where);
  const Eigen::Index H = spec_.hidden;
  lstm_w_cat_.reserve(weights_.lstm.size());
  lstm_b_.reserve(weights_.lstm.size());
  for (const auto& layer : weights_.lstm) {
    Eigen::MatrixXd w(4 * H, layer.W_ih.cols() + H);
    w << layer.W_ih, layer.W_hh;
    Eigen::VectorXd b = layer.b;
    // The cell-candidate rows are scaled by 2 so the forward pass gets 2 z_g from the same GEMM as
    // the sigmoid gates. Scaling by a power of two is exact, so this changes no rounding.
    w.middleRows(2 * H, H) *= 2.0;
    b.segment(2 * H, H) *= 2.0;
    lstm_w_cat_.push_back(std::move(w));
    lstm_b_.push_back(std::move(b));
  }
}

double NetModel::acceleration(std::span<const CfState> history) const {
  double out = 0.0;
  acceleration_batch(history, std::span<double>(&out, 1));
  return out;
}

void NetModel::acceleration_batch(std::span<const CfState> histories, std::span<double> out) const {
  const std::size_t window = static_cast<std::size_t>(history_length());
  if (histories.size() != out.size() * window) {
    throw std::invalid_argument("NetModel::acceleration_batch: " + std::to_string(histories.size()) +
                                " states for " + std::to_string(out.size()) + " vehicles, expected " +
                                std::to_string(window) + " per vehicle");
  }
  Scratch& w = thread_scratch(spec_);
  const Eigen::Index H = spec_.hidden, D = spec_.dense;
  const int L = spec_.seq_len;
  const std::size_t layers = weights_.lstm.size();
  const std::size_t total = out.size();

  for (std::size_t first = 0; first < total; first += static_cast<std::size_t>(kBlock)) {
    const Eigen::Index n = static_cast<Eigen::Index>(std::min<std::size_t>(kBlock, total - first));
    const CfState* block = histories.data() + first * window;
    for (std::size_t l = 0; l < layers; ++l) {
      w.u[l].bottomRows(H).leftCols(n).setZero();  // h_0 = 0
      w.c[l].leftCols(n).setZero();                // c_0 = 0
    }
    // The LSTM reads window rows 0..L-1 in both level layouts: with seq_sees_current the window is
    // those L rows (the current state last); past-only windows have L + 1 rows and row L, the
    // current state, reaches the network only through X_phy below. A change-reading LSTM
    // (seq_increments) reads row t+1 - row t of the first L + 1 rows: all of racer-mi's window, all
    // but the current row of a past-only one (racer-phys), which again only X_phy reads.
    const bool changes = spec_.seq_increments;
    const std::array<double, 4>&in_mean = spec_.lstm_in_mean(), &in_std = spec_.lstm_in_std();
    for (int t = 0; t < L; ++t) {
      auto x = w.u[0].topRows(NetSpec::kSeqFeatures);
      for (Eigen::Index j = 0; j < n; ++j) {
        const CfState* row = block + static_cast<std::size_t>(j) * window + static_cast<std::size_t>(t);
        const CfState& st = changes ? row[1] : row[0];
        double f[4] = {st.s, st.v, st.vl, st.r()};
        if (changes) {
          f[0] -= row[0].s;
          f[1] -= row[0].v;
          f[2] -= row[0].vl;
          f[3] -= row[0].r();
        }
        for (int k = 0; k < 4; ++k) x(k, j) = (f[k] - in_mean[static_cast<std::size_t>(k)]) / in_std[static_cast<std::size_t>(k)];
      }
      for (std::size_t l = 0; l < layers; ++l) {
        // Gate rows i, f, g, o (net_spec.h); the g rows arrive pre-scaled by 2 (see the
        // constructor), so one contiguous sigmoid pass serves all four gates:
        // tanh(g) = 2 sigma(2g) - 1.
        auto z = w.z.leftCols(n);
        z.noalias() = lstm_w_cat_[l] * w.u[l].leftCols(n);
        z.colwise() += lstm_b_[l];
        sigmoid_inplace(z);
        const auto i = z.middleRows(0, H).array(), f = z.middleRows(H, H).array(),
                   g2 = z.middleRows(2 * H, H).array(), o = z.middleRows(3 * H, H).array();
        auto c = w.c[l].leftCols(n).array();
        c = f * c + i * (2.0 * g2 - 1.0);
        // h = o * tanh(c), written to the layer's own h slot (read by its next step) ...
        auto h = w.u[l].bottomRows(H).leftCols(n);
        h.array() = o * (2.0 / (1.0 + (-2.0 * c).exp()) - 1.0);
        // ... and copied as the input of the layer above at the same step.
        if (l + 1 < layers) w.u[l + 1].topRows(H).leftCols(n) = h;
      }
    }
    auto cat = w.cat.leftCols(n);
    // Sequence branch: dense tanh on the last layer's final hidden state.
    cat.topRows(D).noalias() = weights_.seq_W * w.u[layers - 1].bottomRows(H).leftCols(n);
    cat.topRows(D).colwise() += weights_.seq_b;
    // Physical branch: the current state (the window's last row) as z-scored (v, s, r).
    auto p = w.phy_in.leftCols(n);
    for (Eigen::Index j = 0; j < n; ++j) {
      const CfState& st = block[static_cast<std::size_t>(j) * window + window - 1];
      p(0, j) = (st.v - spec_.phy_mean[0]) / spec_.phy_std[0];
      p(1, j) = (st.s - spec_.phy_mean[1]) / spec_.phy_std[1];
      p(2, j) = (st.r() - spec_.phy_mean[2]) / spec_.phy_std[2];
    }
    cat.bottomRows(D).noalias() = weights_.phy_W * p;
    cat.bottomRows(D).colwise() += weights_.phy_b;
    tanh_inplace(cat);
    auto merged = w.merged.leftCols(n);
    merged.noalias() = weights_.merge_W * cat;
    merged.colwise() += weights_.merge_b;
    tanh_inplace(merged);
    auto a = w.out.leftCols(n);
    a.noalias() = weights_.out_W * merged;
    a.array() += weights_.out_b(0);
    if (spec_.physics) {
      // racer-phys: the output is the correction of the calibrated OVRV (models/physics_head.h).
      for (Eigen::Index j = 0; j < n; ++j) {
        const CfState& st = block[static_cast<std::size_t>(j) * window + window - 1];
        a(0, j) = physics_head_acceleration(*spec_.physics, st.v, st.s, st.r(), a(0, j));
      }
    }
    for (Eigen::Index j = 0; j < n; ++j) out[first + static_cast<std::size_t>(j)] = a(0, j);
  }
}

nlohmann::json NetModel::params_json() const { return net_params_to_json(spec_, weights_); }

std::unique_ptr<CarFollowingModel> NetModel::clone() const {
  return std::make_unique<NetModel>(kind_, spec_, weights_);
}

std::unique_ptr<CarFollowingModel> NetModel::from_json(const std::string& kind, const nlohmann::json& params,
                                                       const JsonFields& f) {
  const NetSpec spec = net_spec_from_json(params, f);
  NetWeights weights = net_weights_from_json(params, spec, f);
  // Re-check with the file's context so even a rule only the constructor knows (the kind's window
  // layout) names the file and the field.
  check_net_kind(kind, spec, f);
  validate_net(spec, weights, f);
  return std::make_unique<NetModel>(kind, spec, std::move(weights));
}

std::function<std::unique_ptr<CarFollowingModel>(const nlohmann::json&, const JsonFields&)> NetModel::factory(
    std::string kind) {
  return [kind = std::move(kind)](const nlohmann::json& params, const JsonFields& f) {
    return from_json(kind, params, f);
  };
}

}  // namespace racer
