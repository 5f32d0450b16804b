// The learned network's forward pass, batched over vehicles: vehicles are the columns of every
// activation matrix, so one LSTM step of one layer for a block of vehicles is one product
//   z = [W_ih W_hh] * [x_t; h_{t-1}] + b        (4H x n)
// followed by the gates. Vehicles are processed in blocks of kBlock columns, so a block's
// activations stay in L2 cache (SUMO calls this with ~1000 vehicles per step), and blocks are what
// the worker pool splits.
//
// Two implementations of the same function: the fp32 kernels (runtime/net_kernels.h, the default)
// and the double reference below them, written with plain Eigen, against which the tests hold the
// trainer's network (1e-12) and the fp32 path (1e-5 m/s^2).
#include "runtime/net_model.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include "common/error.h"
#include "runtime/net_kernels.h"

namespace racer {
namespace {

// Vehicles per block: a block's activations must stay in L2, and the throughput is flat over a wide
// range of block sizes around this one (bench_runtime prints the GFLOP/s at N = 1000 to check it).
constexpr std::size_t kBlock = 64;
// A call is split over the pool only when it has at least this many multiply-adds (~8 MFLOP): below
// that, waking a thread costs a visible share of the call. racer-s's step at N = 1000 (1.2 M
// multiply-adds of small dense layers) is below it and runs on one thread, because split it was
// slower per vehicle inside a SUMO step (`bench_sumo --threads 1` and `--threads 2` print both);
// every window call of N > 64 vehicles is far above this and still splits.
constexpr double kParallelWork = 4e6;

// ---------------------------------------------------------------------------------------------
// The inputs, the same for both precisions.

// z-scored layer-0 LSTM input read by the step that reads window row `row` (levels), or the change
// row[1] - row[0] (spec.seq_increments).
std::array<double, 4> lstm_input(const NetSpec& spec, const CfState* row) {
  const std::array<double, 4>&mean = spec.lstm_in_mean(), &sd = spec.lstm_in_std();
  const CfState& st = spec.seq_increments ? row[1] : row[0];
  std::array<double, 4> f{st.s, st.v, st.vl, st.r()};
  if (spec.seq_increments) {
    f[0] -= row[0].s;
    f[1] -= row[0].v;
    f[2] -= row[0].vl;
    f[3] -= row[0].r();
  }
  for (std::size_t k = 0; k < 4; ++k) f[k] = (f[k] - mean[k]) / sd[k];
  return f;
}

// z-scored X_phy = (v, s, r) of the current state.
std::array<double, 3> phy_input(const NetSpec& spec, const CfState& st) {
  return {(st.v - spec.phy_mean[0]) / spec.phy_std[0], (st.s - spec.phy_mean[1]) / spec.phy_std[1],
          (st.r() - spec.phy_mean[2]) / spec.phy_std[2]};
}

// racer-phys: turns the network outputs out[j] of n vehicles (current state of vehicle j at
// current[j * stride]) into the corrected OVRV's accelerations (models/physics_head.h). In double
// for both precisions: the head is 1-Lipschitz in the output, so fp32 keeps its precision.
void apply_physics_head(const NetSpec& spec, const CfState* current, std::size_t stride, std::size_t n, double* out) {
  if (!spec.physics) return;
  for (std::size_t j = 0; j < n; ++j) {
    const CfState& st = current[j * stride];
    out[j] = physics_head_acceleration(*spec.physics, st.v, st.s, st.r(), out[j], st.set_speed);
  }
}

// ---------------------------------------------------------------------------------------------
// The double reference.

using MatRef = Eigen::Ref<Eigen::MatrixXd>;

// sigma(x) = 1 / (1 + exp(-x)); Eigen vectorises exp for double. exp(-x) overflowing to +inf
// gives the correct limit 0.
void sigmoid_inplace(MatRef x) { x.array() = (1.0 + (-x.array()).exp()).inverse(); }

// tanh(x) = 2 sigma(2x) - 1, through the vectorised exp: Eigen 3.4 has no vectorised double tanh.
// The absolute error is a few ulp of 1 (<= ~4e-16), far below the 1e-12 agreement with the
// trainer's network; both limits are exact (+-inf -> +-1).
void tanh_inplace(MatRef x) { x.array() = 2.0 / (1.0 + (-2.0 * x.array()).exp()) - 1.0; }

// The weights as the double path reads them (the model's members).
struct DoubleNet {
  const NetSpec& spec;
  const NetWeights& w;
  const std::vector<Eigen::MatrixXd>& w_cat;  // [W_ih W_hh], g rows scaled by 2
  const std::vector<Eigen::VectorXd>& b;
};

// Per-thread scratch for one block of vehicles; reused across calls.
struct DoubleScratch {
  std::vector<Eigen::MatrixXd> u;  // per layer: [x_t; h_{t-1}] ((input + H) x kBlock)
  std::vector<Eigen::MatrixXd> c;  // per layer: cell state (H x kBlock)
  Eigen::MatrixXd z;               // gates (4H x kBlock)
  Eigen::MatrixXd phy_in;          // z-scored X_phy (3 x kBlock)
  Eigen::MatrixXd cat;             // [seq branch; phy branch] (2D x kBlock)
  Eigen::MatrixXd q;               // the head's state part (M x kBlock, see double_head_state)
  Eigen::MatrixXd merged;          // M x kBlock
  Eigen::MatrixXd out;             // 1 x kBlock

  static void fit(Eigen::MatrixXd& m, Eigen::Index rows, Eigen::Index cols) {
    if (m.rows() != rows || m.cols() != cols) m.resize(rows, cols);
  }
  void prepare(const NetSpec& spec) {
    const Eigen::Index H = spec.hidden, B = kBlock;
    u.resize(static_cast<std::size_t>(spec.layers));
    c.resize(static_cast<std::size_t>(spec.layers));
    for (std::size_t l = 0; l < u.size(); ++l) {
      fit(u[l], (l == 0 ? NetSpec::kSeqFeatures : H) + H, B);
      fit(c[l], H, B);
    }
    fit(z, 4 * H, B);
    fit(phy_in, NetSpec::kPhyFeatures, B);
    fit(cat, 2 * Eigen::Index{spec.dense}, B);
    fit(q, spec.merge, B);
    fit(merged, spec.merge, B);
    fit(out, 1, B);
  }
};

DoubleScratch& double_scratch(const NetSpec& spec) {
  thread_local DoubleScratch scratch;
  scratch.prepare(spec);
  return scratch;
}

// One LSTM step of layer l for n vehicles: reads u[l] = [x; h_prev] and c[l], writes h into u[l]'s
// h rows (read by its next step) and into the input rows of the layer above.
void double_lstm_step(const DoubleNet& net, std::size_t l, Eigen::Index n, DoubleScratch& w) {
  const Eigen::Index H = net.spec.hidden;
  // Gate rows i, f, g, o (net_spec.h); the g rows arrive pre-scaled by 2 (see the constructor),
  // so one contiguous sigmoid pass serves all four gates: tanh(g) = 2 sigma(2g) - 1.
  auto z = w.z.leftCols(n);
  z.noalias() = net.w_cat[l] * w.u[l].leftCols(n);
  z.colwise() += net.b[l];
  sigmoid_inplace(z);
  const auto i = z.middleRows(0, H).array(), f = z.middleRows(H, H).array(), g2 = z.middleRows(2 * H, H).array(),
             o = z.middleRows(3 * H, H).array();
  auto c = w.c[l].leftCols(n).array();
  c = f * c + i * (2.0 * g2 - 1.0);
  auto h = w.u[l].bottomRows(H).leftCols(n);
  h.array() = o * (2.0 / (1.0 + (-2.0 * c).exp()) - 1.0);
  if (l + 1 < w.u.size()) w.u[l + 1].topRows(H).leftCols(n) = h;
}

// The LSTM over the first seq_len steps of each vehicle's window, from a zero state. On return
// u[l]'s h rows and c[l] hold every layer's final state.
void double_lstm_window(const DoubleNet& net, const CfState* block, std::size_t window, Eigen::Index n,
                        DoubleScratch& w) {
  const Eigen::Index H = net.spec.hidden;
  for (std::size_t l = 0; l < w.u.size(); ++l) {
    w.u[l].bottomRows(H).leftCols(n).setZero();  // h_0 = 0
    w.c[l].leftCols(n).setZero();                // c_0 = 0
  }
  // The LSTM reads window rows 0..L-1 in both level layouts: with seq_sees_current the window is
  // those L rows (the current state last); past-only windows have L + 1 rows and row L, the
  // current state, reaches the network only through X_phy. A change-reading LSTM (seq_increments)
  // reads row t+1 - row t of the first L + 1 rows: all of racer-mi's window, all but the current
  // row of a past-only one (racer-phys), which again only X_phy reads.
  for (int t = 0; t < net.spec.seq_len; ++t) {
    auto x = w.u[0].topRows(NetSpec::kSeqFeatures);
    for (Eigen::Index j = 0; j < n; ++j) {
      const auto f = lstm_input(net.spec, block + static_cast<std::size_t>(j) * window + static_cast<std::size_t>(t));
      for (int k = 0; k < 4; ++k) x(k, j) = f[static_cast<std::size_t>(k)];
    }
    for (std::size_t l = 0; l < w.u.size(); ++l) double_lstm_step(net, l, n, w);
  }
}

void double_phy_in(const NetSpec& spec, const CfState* current, std::size_t stride, Eigen::Index n, DoubleScratch& w) {
  for (Eigen::Index j = 0; j < n; ++j) {
    const auto p = phy_input(spec, current[static_cast<std::size_t>(j) * stride]);
    for (int k = 0; k < 3; ++k) w.phy_in(k, j) = p[static_cast<std::size_t>(k)];
  }
}

// The dense head in two parts. The merge layer's pre-activation is a sum over its two inputs,
//   merge_W [seq; phy] + merge_b = (merge_W_seq seq + merge_b) + merge_W_phy phy,
// and its first term depends on the LSTM state only: the state part q. A streaming net computes q
// when it advances a state (off the SUMO step's critical path) and keeps it with the state, so a
// step computes only the current part; the window path runs the same two parts back to back.
//
// The state part: q (M x n, into w.q) from the last layer's h (H x n).
void double_head_state(const DoubleNet& net, const Eigen::Ref<const Eigen::MatrixXd>& h_last, Eigen::Index n,
                       DoubleScratch& w) {
  const Eigen::Index D = net.spec.dense;
  // Sequence branch: dense tanh on the last layer's final hidden state.
  auto seq = w.cat.topRows(D).leftCols(n);
  seq.noalias() = net.w.seq_W * h_last;
  seq.colwise() += net.w.seq_b;
  tanh_inplace(seq);
  auto q = w.q.leftCols(n);
  q.noalias() = net.w.merge_W.leftCols(D) * seq;
  q.colwise() += net.w.merge_b;
}

// The current part from the state part q (M x n) and the current states (vehicle j's at
// current[j * stride]): out[j] = a of vehicle j (through the physics head for racer-phys).
void double_head_current(const DoubleNet& net, const Eigen::Ref<const Eigen::MatrixXd>& q, const CfState* current,
                         std::size_t stride, Eigen::Index n, DoubleScratch& w, double* out) {
  const Eigen::Index D = net.spec.dense;
  double_phy_in(net.spec, current, stride, n, w);
  // Physical branch: the current state as z-scored (v, s, r).
  auto phy = w.cat.bottomRows(D).leftCols(n);
  phy.noalias() = net.w.phy_W * w.phy_in.leftCols(n);
  phy.colwise() += net.w.phy_b;
  tanh_inplace(phy);
  auto merged = w.merged.leftCols(n);
  merged = q;
  merged.noalias() += net.w.merge_W.rightCols(D) * phy;
  tanh_inplace(merged);
  auto a = w.out.leftCols(n);
  a.noalias() = net.w.out_W * merged;
  a.array() += net.w.out_b(0);
  for (Eigen::Index j = 0; j < n; ++j) out[j] = a(0, j);
  apply_physics_head(net.spec, current, stride, static_cast<std::size_t>(n), out);
}

// The whole head on the last layer's h (H x n) and the current states.
void double_head(const DoubleNet& net, const Eigen::Ref<const Eigen::MatrixXd>& h_last, const CfState* current,
                 std::size_t stride, Eigen::Index n, DoubleScratch& w, double* out) {
  double_head_state(net, h_last, n, w);
  double_head_current(net, w.q.leftCols(n), current, stride, n, w, out);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// The fp32 path.

struct NetModel::FloatNet {
  int layers = 0, H = 0, Hp = 0, D = 0, Dp = 0, Mp = 0;
  std::vector<int> in, K;  // per layer: input rows, and input + h rows of its U matrix
  std::vector<kernels::PackedLstm> lstm;
  // The merge layer in its two parts (see double_head_state): merge_state = merge_W_seq . + merge_b
  // (no activation), merge_current = tanh(. + merge_W_phy phy), started from the state part.
  kernels::PackedDense seq, phy, merge_state, merge_current, out;

  // tanh: the dense layers' activation (kernels::DenseActivation::kTanh, the monotone one, unless a
  // test or bench asks for Eigen's approximation).
  FloatNet(const NetSpec& spec, const NetWeights& w, kernels::DenseActivation tanh)
      : layers(spec.layers), H(spec.hidden), Hp(kernels::padded(spec.hidden)), D(spec.dense),
        Dp(kernels::padded(spec.dense)), Mp(kernels::padded(spec.merge)) {
    for (int l = 0; l < layers; ++l) {
      const auto& lw = w.lstm[static_cast<std::size_t>(l)];
      const int input = l == 0 ? NetSpec::kSeqFeatures : H;
      in.push_back(l == 0 ? NetSpec::kSeqFeatures : Hp);
      K.push_back(in.back() + Hp);
      kernels::InputMap map;
      map.input_rows = K.back();
      for (int c = 0; c < input; ++c) map.input_row.push_back(c);      // x (h of the layer below)
      for (int c = 0; c < H; ++c) map.input_row.push_back(in.back() + c);  // h_prev
      Eigen::MatrixXd cat(4 * Eigen::Index{H}, input + H);
      cat << lw.W_ih, lw.W_hh;
      lstm.emplace_back(cat, lw.b, H, map);
    }
    constexpr auto kIdentity = kernels::DenseActivation::kIdentity;
    seq = kernels::PackedDense(w.seq_W, w.seq_b, kernels::identity_map(H, Hp), tanh);
    phy = kernels::PackedDense(w.phy_W, w.phy_b, kernels::identity_map(NetSpec::kPhyFeatures, NetSpec::kPhyFeatures), tanh);
    // Each part reads one branch (Dp rows, D used). Split this way the sums are merge's over
    // [seq; phy] in the same order, so the window kinds' results are the one-layer merge's bit for bit.
    merge_state = kernels::PackedDense(w.merge_W.leftCols(D), w.merge_b, kernels::identity_map(D, Dp), kIdentity);
    merge_current = kernels::PackedDense(w.merge_W.rightCols(D), Eigen::VectorXd::Zero(w.merge_b.size()),
                                         kernels::identity_map(D, Dp), tanh);
    out = kernels::PackedDense(w.out_W, w.out_b, kernels::identity_map(spec.merge, Mp), kIdentity);
  }
};

namespace {

using kernels::FloatBuffer;

// Per-thread fp32 scratch for one block; zero-initialised on allocation, and the kernels write
// exact zeros into every padded row, so padding never holds garbage.
struct FloatScratch {
  std::vector<FloatBuffer> u[2];  // per layer, ping-pong: [x_t; h_{t-1}] (K_l x kBlock)
  std::vector<FloatBuffer> c;     // per layer: Hp x kBlock
  FloatBuffer phy_in;             // 3 x kBlock
  FloatBuffer cat;                // 2 Dp x kBlock
  FloatBuffer q;                  // the head's state part, Mp x kBlock
  FloatBuffer merged;             // Mp x kBlock
  FloatBuffer out;                // P x kBlock (row 0 used)

  static void fit(FloatBuffer& b, std::size_t size) {
    if (b.size() != size) b.assign(size, 0.0f);
  }
  template <class Net>
  void prepare(const Net& f) {
    const auto L = static_cast<std::size_t>(f.layers);
    for (auto& p : u) p.resize(L);
    c.resize(L);
    for (std::size_t l = 0; l < L; ++l) {
      for (auto& p : u) fit(p[l], static_cast<std::size_t>(f.K[l]) * kBlock);
      fit(c[l], static_cast<std::size_t>(f.Hp) * kBlock);
    }
    fit(phy_in, NetSpec::kPhyFeatures * kBlock);
    fit(cat, static_cast<std::size_t>(2 * f.Dp) * kBlock);
    fit(q, static_cast<std::size_t>(f.Mp) * kBlock);
    fit(merged, static_cast<std::size_t>(f.Mp) * kBlock);
    fit(out, static_cast<std::size_t>(kernels::packet_size()) * kBlock);
  }
};

template <class Net>
FloatScratch& float_scratch(const Net& f) {
  thread_local FloatScratch scratch;
  scratch.prepare(f);
  return scratch;
}

// The LSTM over the first seq_len rows of each window from a zero state; returns which ping-pong
// buffer holds every layer's final h (c is in w.c).
template <class Net>
int float_lstm_window(const Net& f, const NetSpec& spec, const CfState* block, std::size_t window, int n,
                      FloatScratch& w) {
  const std::size_t layers = static_cast<std::size_t>(f.layers);
  for (std::size_t l = 0; l < layers; ++l) {
    std::fill_n(w.c[l].data(), static_cast<std::size_t>(f.Hp) * static_cast<std::size_t>(n), 0.0f);
    float* u = w.u[0][l].data();
    for (int j = 0; j < n; ++j) std::fill_n(u + j * f.K[l] + f.in[l], f.Hp, 0.0f);  // h_0 = 0
  }
  const int L = spec.seq_len;
  for (int t = 0; t < L; ++t) {
    const int cur = t & 1, nxt = cur ^ 1;
    float* x = w.u[cur][0].data();
    for (int j = 0; j < n; ++j) {
      const auto in = lstm_input(spec, block + static_cast<std::size_t>(j) * window + static_cast<std::size_t>(t));
      for (int k = 0; k < 4; ++k) x[j * f.K[0] + k] = static_cast<float>(in[static_cast<std::size_t>(k)]);
    }
    // Layer l reads [x; h_prev] from buffer cur and writes h as its next step's h_prev (buffer
    // nxt) and as the input of the layer above at this step (buffer cur).
    for (std::size_t l = 0; l < layers; ++l) {
      float* up = l + 1 < layers ? w.u[cur][l + 1].data() : nullptr;
      f.lstm[l].step(n, w.u[cur][l].data(), f.K[l], w.c[l].data(), f.Hp, w.u[nxt][l].data() + f.in[l], f.K[l], up,
                     up ? f.K[l + 1] : 0);
    }
  }
  return L & 1;
}

void float_phy_in(const NetSpec& spec, const CfState* current, std::size_t stride, int n, FloatScratch& w) {
  for (int j = 0; j < n; ++j) {
    const auto p = phy_input(spec, current[static_cast<std::size_t>(j) * stride]);
    for (int k = 0; k < 3; ++k) w.phy_in[static_cast<std::size_t>(j * 3 + k)] = static_cast<float>(p[static_cast<std::size_t>(k)]);
  }
}

// The head's state part (as double_head_state) from h (Hp x n, ld ldh) into S (Mp x n, ld lds).
template <class Net>
void float_head_state(const Net& f, const float* h, int ldh, int n, FloatScratch& w, float* S, int lds) {
  f.seq.apply(n, h, ldh, w.cat.data(), 2 * f.Dp);
  f.merge_state.apply(n, w.cat.data(), 2 * f.Dp, S, lds);
}

// The head's current part (as double_head_current) from S (Mp x n, ld lds) and the current states.
template <class Net>
void float_head_current(const Net& f, const NetSpec& spec, const float* S, int lds, const CfState* current,
                        std::size_t stride, int n, FloatScratch& w, double* out) {
  float_phy_in(spec, current, stride, n, w);
  f.phy.apply(n, w.phy_in.data(), NetSpec::kPhyFeatures, w.cat.data() + f.Dp, 2 * f.Dp);
  f.merge_current.apply_onto(n, w.cat.data() + f.Dp, 2 * f.Dp, S, lds, w.merged.data(), f.Mp);
  const int P = kernels::packet_size();
  f.out.apply(n, w.merged.data(), f.Mp, w.out.data(), P);
  for (int j = 0; j < n; ++j) out[j] = static_cast<double>(w.out[static_cast<std::size_t>(j * P)]);
  apply_physics_head(spec, current, stride, static_cast<std::size_t>(n), out);
}

// The whole head on h (Hp x n, ld ldh) and the current states, as double_head.
template <class Net>
void float_head(const Net& f, const NetSpec& spec, const float* h, int ldh, const CfState* current,
                std::size_t stride, int n, FloatScratch& w, double* out) {
  float_head_state(f, h, ldh, n, w, w.q.data(), f.Mp);
  float_head_current(f, spec, w.q.data(), f.Mp, current, stride, n, w, out);
}

// A vehicle's recurrent state (per layer h then c, H doubles each) <-> a scratch column.
void gather(const double* src, int H, int Hp, float* dst) {
  for (int k = 0; k < H; ++k) dst[k] = static_cast<float>(src[k]);
  std::fill(dst + H, dst + Hp, 0.0f);
}
void scatter(const float* src, int H, double* dst) {
  for (int k = 0; k < H; ++k) dst[k] = static_cast<double>(src[k]);
}

}  // namespace

// ---------------------------------------------------------------------------------------------

NetModel::BlockRunner& NetModel::BlockRunner::operator=(const BlockRunner& other) {
  if (this != &other) set_threads(other.threads_);
  return *this;
}

void NetModel::BlockRunner::set_threads(int threads) {
  if (threads < 1) throw std::invalid_argument("NetModel::set_threads: threads must be >= 1");
  std::lock_guard<std::mutex> lock(mutex_);
  if (threads != threads_) pool_.reset();  // started again, with the new size, when a call needs it
  threads_ = threads;
}

void NetModel::BlockRunner::run(std::size_t total, std::size_t block, double work,
                                const std::function<void(std::size_t, std::size_t)>& job) const {
  auto serial = [&](std::size_t lo, std::size_t hi) {
    for (std::size_t first = lo; first < hi; first += block) job(first, std::min(block, hi - first));
  };
  const auto parts = static_cast<std::size_t>(threads_);
  if (parts < 2 || total <= block || work < kParallelWork) return serial(0, total);
  std::unique_lock<std::mutex> lock(mutex_, std::try_to_lock);
  if (!lock.owns_lock()) return serial(0, total);  // another call holds the pool: stay on this thread
  if (!pool_) pool_ = std::make_unique<WorkerPool>(threads_);
  // Contiguous, nearly equal parts (one per thread), each in blocks.
  pool_->run([&](int p) {
    const auto part = static_cast<std::size_t>(p);
    serial(total * part / parts, total * (part + 1) / parts);
  });
}

const std::vector<std::string>& NetModel::kinds() {
  static const std::vector<std::string> k{"nn",     "pinn",     "racer",   "racer-past",
                                          "racer-m", "racer-mi", "racer-s", "racer-phys"};
  return k;
}

NetModel::NetModel(std::string kind, NetSpec spec, NetWeights weights, NetPrecision precision)
    : kind_(std::move(kind)), spec_(spec), weights_(std::move(weights)), precision_(precision) {
  const JsonFields where{"network '" + kind_ + "'", ""};
  const auto& k = kinds();
  if (std::find(k.begin(), k.end(), kind_) == k.end()) {
    std::string known;
    for (const auto& name : k) known += (known.empty() ? "" : ", ") + name;
    where.fail("kind", "'" + kind_ + "' is not a network kind (known: " + known + ")");
  }
  check_net_kind(kind_, spec_, where);
  validate_net(spec_, weights_, where);
  if (precision_ != NetPrecision::kDouble) {
    float_ = std::make_shared<const FloatNet>(spec_, weights_, precision_ == NetPrecision::kFloatApproxTanh
                                                                   ? kernels::DenseActivation::kApproxTanh
                                                                   : kernels::DenseActivation::kTanh);
    return;
  }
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

void NetModel::set_threads(int threads) { runner_.set_threads(threads); }

template <class Job>
void NetModel::for_blocks(std::size_t total, double work_per_vehicle, const Job& job) const {
  runner_.run(total, kBlock, work_per_vehicle * static_cast<double>(total),
              [&](std::size_t first, std::size_t n) { job(first, static_cast<int>(n)); });
}

NetModel::MultiplyAdds NetModel::multiply_adds() const {
  const double H = spec_.hidden, D = spec_.dense, M = spec_.merge;
  double lstm = 0;
  for (int l = 0; l < spec_.layers; ++l) lstm += 4 * H * ((l == 0 ? NetSpec::kSeqFeatures : H) + H);
  // The head's state part (seq branch, merge's seq half) and its current part (phy branch, merge's
  // phy half, output): a streaming step computes the second, its advance the LSTM and the first.
  const double state_part = D * H + M * D, current_part = D * NetSpec::kPhyFeatures + M * D + M;
  return {spec_.seq_len * lstm + state_part + current_part, current_part, lstm + state_part};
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
  for_blocks(out.size(), multiply_adds().window, [&](std::size_t first, int n) {
    const CfState* block = histories.data() + first * window;
    if (float_) {
      const FloatNet& f = *float_;
      FloatScratch& w = float_scratch(f);
      const int fin = float_lstm_window(f, spec_, block, window, n, w);
      const auto last = static_cast<std::size_t>(f.layers - 1);
      float_head(f, spec_, w.u[fin][last].data() + f.in[last], f.K[last], block + window - 1, window, n, w,
                 out.data() + first);
      return;
    }
    const DoubleNet net{spec_, weights_, lstm_w_cat_, lstm_b_};
    DoubleScratch& w = double_scratch(spec_);
    double_lstm_window(net, block, window, n, w);
    double_head(net, w.u.back().bottomRows(spec_.hidden).leftCols(n), block + window - 1, window, n, w,
                out.data() + first);
  });
}

// ---------------------------------------------------------------------------------------------
// Streaming: the state of a vehicle is [h_0, c_0, h_1, c_1, ..., q]: H doubles for each h and c,
// then the M doubles of the head's state part q computed from the last layer's h (double_head_state;
// in fp32 the floats themselves, which doubles hold exactly). q is derived, so every call that
// writes h also writes q; step_accelerations reads only q, so a SUMO step waits for the small
// current part of the head and not for the state-only half (the advance computes that meanwhile).

namespace {
std::size_t state_part_offset(const NetSpec& spec) {
  return 2 * static_cast<std::size_t>(spec.layers) * static_cast<std::size_t>(spec.hidden);
}
}  // namespace

std::size_t NetModel::recurrent_size() const {
  return spec_.streaming ? state_part_offset(spec_) + static_cast<std::size_t>(spec_.merge) : 0;
}

void NetModel::check_streaming(const char* call) const {
  if (!spec_.streaming) throw std::logic_error("NetModel::" + std::string(call) + ": kind '" + kind_ + "' does not stream");
}

void NetModel::start_states(std::span<const CfState> windows, std::span<double* const> states) const {
  check_streaming("start_states");
  const std::size_t window = static_cast<std::size_t>(history_length());
  if (windows.size() != states.size() * window) {
    throw std::invalid_argument("NetModel::start_states: " + std::to_string(windows.size()) + " states for " +
                                std::to_string(states.size()) + " vehicles, expected " + std::to_string(window) +
                                " per vehicle");
  }
  const auto H = static_cast<std::size_t>(spec_.hidden);
  const auto layers = static_cast<std::size_t>(spec_.layers);
  const std::size_t q_at = state_part_offset(spec_);
  const int M = spec_.merge;
  for_blocks(states.size(), multiply_adds().window, [&](std::size_t first, int n) {
    const CfState* block = windows.data() + first * window;
    if (float_) {
      const FloatNet& f = *float_;
      FloatScratch& w = float_scratch(f);
      const int fin = float_lstm_window(f, spec_, block, window, n, w);
      const auto last = static_cast<std::size_t>(f.layers - 1);
      float_head_state(f, w.u[fin][last].data() + f.in[last], f.K[last], n, w, w.q.data(), f.Mp);
      for (int j = 0; j < n; ++j) {
        double* st = states[first + static_cast<std::size_t>(j)];
        for (std::size_t l = 0; l < layers; ++l) {
          scatter(w.u[fin][l].data() + j * f.K[l] + f.in[l], f.H, st + 2 * l * H);
          scatter(w.c[l].data() + j * f.Hp, f.H, st + (2 * l + 1) * H);
        }
        scatter(w.q.data() + j * f.Mp, M, st + q_at);
      }
      return;
    }
    const DoubleNet net{spec_, weights_, lstm_w_cat_, lstm_b_};
    DoubleScratch& w = double_scratch(spec_);
    double_lstm_window(net, block, window, n, w);
    const auto Hi = static_cast<Eigen::Index>(H);
    double_head_state(net, w.u.back().bottomRows(Hi).leftCols(n), n, w);
    for (int j = 0; j < n; ++j) {
      double* st = states[first + static_cast<std::size_t>(j)];
      for (std::size_t l = 0; l < layers; ++l) {
        Eigen::Map<Eigen::VectorXd>(st + 2 * l * H, Hi) = w.u[l].bottomRows(Hi).col(j);
        Eigen::Map<Eigen::VectorXd>(st + (2 * l + 1) * H, Hi) = w.c[l].col(j);
      }
      Eigen::Map<Eigen::VectorXd>(st + q_at, M) = w.q.col(j);
    }
  });
}

void NetModel::step_accelerations(std::span<const CfState> current, std::span<const double* const> states,
                                  std::span<double> out) const {
  check_streaming("step_accelerations");
  if (current.size() != out.size() || states.size() != out.size()) {
    throw std::invalid_argument("NetModel::step_accelerations: " + std::to_string(current.size()) + " states, " +
                                std::to_string(states.size()) + " recurrent states for " + std::to_string(out.size()) +
                                " vehicles");
  }
  const std::size_t q_at = state_part_offset(spec_);
  const int M = spec_.merge;
  for_blocks(out.size(), multiply_adds().step, [&](std::size_t first, int n) {
    if (float_) {
      const FloatNet& f = *float_;
      FloatScratch& w = float_scratch(f);
      for (int j = 0; j < n; ++j) gather(states[first + static_cast<std::size_t>(j)] + q_at, M, f.Mp, w.q.data() + j * f.Mp);
      float_head_current(f, spec_, w.q.data(), f.Mp, current.data() + first, 1, n, w, out.data() + first);
      return;
    }
    const DoubleNet net{spec_, weights_, lstm_w_cat_, lstm_b_};
    DoubleScratch& w = double_scratch(spec_);
    auto q = w.q.leftCols(n);
    for (int j = 0; j < n; ++j) q.col(j) = Eigen::Map<const Eigen::VectorXd>(states[first + static_cast<std::size_t>(j)] + q_at, M);
    double_head_current(net, q, current.data() + first, 1, n, w, out.data() + first);
  });
}

void NetModel::advance_states(std::span<const CfState> current, std::span<double* const> states) const {
  check_streaming("advance_states");
  if (current.size() != states.size()) {
    throw std::invalid_argument("NetModel::advance_states: " + std::to_string(current.size()) + " states for " +
                                std::to_string(states.size()) + " recurrent states");
  }
  const auto H = static_cast<std::size_t>(spec_.hidden);
  const auto layers = static_cast<std::size_t>(spec_.layers);
  const std::size_t q_at = state_part_offset(spec_);
  const int M = spec_.merge;
  for_blocks(states.size(), multiply_adds().advance, [&](std::size_t first, int n) {
    if (float_) {
      const FloatNet& f = *float_;
      FloatScratch& w = float_scratch(f);
      for (int j = 0; j < n; ++j) {
        const double* st = states[first + static_cast<std::size_t>(j)];
        for (std::size_t l = 0; l < layers; ++l) {
          gather(st + 2 * l * H, f.H, f.Hp, w.u[0][l].data() + j * f.K[l] + f.in[l]);
          gather(st + (2 * l + 1) * H, f.H, f.Hp, w.c[l].data() + j * f.Hp);
        }
        const auto in = lstm_input(spec_, &current[first + static_cast<std::size_t>(j)]);
        for (int k = 0; k < 4; ++k) w.u[0][0][static_cast<std::size_t>(j * f.K[0] + k)] = static_cast<float>(in[static_cast<std::size_t>(k)]);
      }
      for (std::size_t l = 0; l < layers; ++l) {
        float* up = l + 1 < layers ? w.u[0][l + 1].data() : nullptr;
        f.lstm[l].step(n, w.u[0][l].data(), f.K[l], w.c[l].data(), f.Hp, w.u[1][l].data() + f.in[l], f.K[l], up,
                       up ? f.K[l + 1] : 0);
      }
      const std::size_t last = layers - 1;
      float_head_state(f, w.u[1][last].data() + f.in[last], f.K[last], n, w, w.q.data(), f.Mp);
      for (int j = 0; j < n; ++j) {
        double* st = states[first + static_cast<std::size_t>(j)];
        for (std::size_t l = 0; l < layers; ++l) {
          scatter(w.u[1][l].data() + j * f.K[l] + f.in[l], f.H, st + 2 * l * H);
          scatter(w.c[l].data() + j * f.Hp, f.H, st + (2 * l + 1) * H);
        }
        scatter(w.q.data() + j * f.Mp, M, st + q_at);
      }
      return;
    }
    const DoubleNet net{spec_, weights_, lstm_w_cat_, lstm_b_};
    DoubleScratch& w = double_scratch(spec_);
    const auto Hi = static_cast<Eigen::Index>(H);
    for (int j = 0; j < n; ++j) {
      const double* st = states[first + static_cast<std::size_t>(j)];
      for (std::size_t l = 0; l < layers; ++l) {
        w.u[l].bottomRows(Hi).col(j) = Eigen::Map<const Eigen::VectorXd>(st + 2 * l * H, Hi);
        w.c[l].col(j) = Eigen::Map<const Eigen::VectorXd>(st + (2 * l + 1) * H, Hi);
      }
      const auto in = lstm_input(spec_, &current[first + static_cast<std::size_t>(j)]);
      for (int k = 0; k < 4; ++k) w.u[0](k, j) = in[static_cast<std::size_t>(k)];
    }
    for (std::size_t l = 0; l < layers; ++l) double_lstm_step(net, l, n, w);
    double_head_state(net, w.u.back().bottomRows(Hi).leftCols(n), n, w);
    for (int j = 0; j < n; ++j) {
      double* st = states[first + static_cast<std::size_t>(j)];
      for (std::size_t l = 0; l < layers; ++l) {
        Eigen::Map<Eigen::VectorXd>(st + 2 * l * H, Hi) = w.u[l].bottomRows(Hi).col(j);
        Eigen::Map<Eigen::VectorXd>(st + (2 * l + 1) * H, Hi) = w.c[l].col(j);
      }
      Eigen::Map<Eigen::VectorXd>(st + q_at, M) = w.q.col(j);
    }
  });
}

nlohmann::json NetModel::params_json() const { return net_params_to_json(spec_, weights_); }

std::unique_ptr<CarFollowingModel> NetModel::clone() const { return std::make_unique<NetModel>(*this); }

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
