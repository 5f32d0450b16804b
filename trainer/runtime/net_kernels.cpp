// The fp32 micro-kernels of runtime/net_kernels.h. Each kernel computes a register tile of
// MP packets of output rows x NR vehicle columns over the whole input height K:
//   for k: load the MP weight packets of row k (contiguous in the packed panel), broadcast each of
//          the NR vehicles' input k, MP x NR fused multiply-adds;
// then hands the tile to an epilogue (the LSTM cell, or bias-free tanh/identity store) while it is
// still in registers. With 32 vector registers (AVX-512) the LSTM tile is 4 x 6 = 24 accumulators
// plus 4 weight packets and a broadcast: 24 FMAs per 10 loads, enough to keep both FMA ports busy.
#include "runtime/net_kernels.h"

#include <algorithm>
#include <stdexcept>

#include "runtime/monotone_tanh.h"

namespace racer::kernels {
namespace {

namespace ei = Eigen::internal;
using Packet = ei::packet_traits<float>::type;
constexpr int kP = ei::packet_traits<float>::size;
constexpr int kRegisters = EIGEN_ARCH_DEFAULT_NUMBER_OF_REGISTERS;
// Vehicle columns per register tile: accumulators MP x NR plus MP weight packets and one broadcast
// must fit in the registers.
constexpr int kLstmColumns = kRegisters >= 32 ? 6 : kRegisters >= 16 ? 2 : 1;
constexpr int kDenseColumns = kRegisters >= 32 ? 12 : kRegisters >= 16 ? 6 : 3;

inline Packet sigmoid(const Packet& x) { return ei::scalar_logistic_op<float>().packetOp(x); }

// acc[q][j] = bias[q] + sum_k w[k][q] * U(k, j) for q < MP, j < NR; with start, the
// accumulators begin at start's column j (rows q * kP ..) instead of the bias.
template <int MP, int NR>
inline void accumulate(const float* w, const float* bias, int K, const float* U, int ldu, Packet (&acc)[MP][NR],
                       const float* start = nullptr, int ldstart = 0) {
  for (int q = 0; q < MP; ++q) {
    const Packet b = ei::pload<Packet>(bias + q * kP);
    for (int j = 0; j < NR; ++j) acc[q][j] = start ? ei::ploadu<Packet>(start + j * ldstart + q * kP) : b;
  }
  for (int k = 0; k < K; ++k) {
    Packet wk[MP];
    for (int q = 0; q < MP; ++q) wk[q] = ei::pload<Packet>(w + (k * MP + q) * kP);
    for (int j = 0; j < NR; ++j) {
      const Packet x = ei::pset1<Packet>(U[j * ldu + k]);
      for (int q = 0; q < MP; ++q) acc[q][j] = ei::pmadd(wk[q], x, acc[q][j]);
    }
  }
}

struct LstmArgs {
  const float* U;
  int ldu;
  float* C;
  int ldc;
  float* H1;
  int ldh1;
  float* H2;
  int ldh2;
};

// One group of kP units for NR vehicles starting at column j0: the gates, then the cell.
template <int NR>
inline void lstm_tile(const float* w, const float* bias, int K, int unit0, int j0, const LstmArgs& a) {
  Packet acc[4][NR];
  accumulate<4, NR>(w, bias, K, a.U + static_cast<std::ptrdiff_t>(j0) * a.ldu, a.ldu, acc);
  for (int j = 0; j < NR; ++j) {
    const std::ptrdiff_t col = j0 + j;
    float* c_at = a.C + col * a.ldc + unit0;
    const Packet i = sigmoid(acc[0][j]), f = sigmoid(acc[1][j]), g = ei::ptanh(acc[2][j]), o = sigmoid(acc[3][j]);
    const Packet c = ei::pmadd(f, ei::ploadu<Packet>(c_at), ei::pmul(i, g));
    ei::pstoreu(c_at, c);
    const Packet h = ei::pmul(o, ei::ptanh(c));
    ei::pstoreu(a.H1 + col * a.ldh1 + unit0, h);
    if (a.H2 != nullptr) ei::pstoreu(a.H2 + col * a.ldh2 + unit0, h);
  }
}

struct DenseArgs {
  const float* X;
  int ldx;
  float* Y;
  int ldy;
  DenseActivation act;
  const float* start = nullptr;  // apply_onto's S, or null: the bias
  int ldstart = 0;
};

template <int NR>
inline void dense_tile(const float* w, const float* bias, int K, int row0, int j0, const DenseArgs& a) {
  Packet acc[1][NR];
  const float* start = a.start ? a.start + static_cast<std::ptrdiff_t>(j0) * a.ldstart + row0 : nullptr;
  accumulate<1, NR>(w, bias, K, a.X + static_cast<std::ptrdiff_t>(j0) * a.ldx, a.ldx, acc, start, a.ldstart);
  for (int j = 0; j < NR; ++j) {
    float* y = a.Y + static_cast<std::ptrdiff_t>(j0 + j) * a.ldy + row0;
    const Packet z = acc[0][j];
    ei::pstoreu(y, a.act == DenseActivation::kTanh         ? monotone_tanh(z)
                   : a.act == DenseActivation::kApproxTanh ? ei::ptanh(z)
                                                           : z);
  }
}

// Calls tile<NR>(j0) over full tiles of NR columns, then once with the remaining 1..NR-1 columns.
template <int NR, class Tile>
inline void for_each_tile(int n, Tile&& tile) {
  int j = 0;
  for (; j + NR <= n; j += NR) tile(std::integral_constant<int, NR>{}, j);
  const int rest = n - j;
  if constexpr (NR > 1) {
    if (rest > 0) {
      // The remainder as one tile of its own width (template recursion down to 1 column).
      [&]<int... Is>(std::integer_sequence<int, Is...>) {
        ((rest == Is + 1 ? (tile(std::integral_constant<int, Is + 1>{}, j), 0) : 0), ...);
      }(std::make_integer_sequence<int, NR - 1>{});
    }
  }
}

void check_map(const InputMap& map, Eigen::Index cols) {
  if (static_cast<Eigen::Index>(map.input_row.size()) != cols) throw std::invalid_argument("kernels: input map size");
  for (int r : map.input_row)
    if (r < 0 || r >= map.input_rows) throw std::invalid_argument("kernels: input map row out of range");
}

}  // namespace

int packet_size() { return kP; }
int padded(int n) { return (n + kP - 1) / kP * kP; }

InputMap identity_map(int cols, int input_rows) {
  InputMap m;
  m.input_rows = input_rows;
  for (int c = 0; c < cols; ++c) m.input_row.push_back(c);
  return m;
}

PackedLstm::PackedLstm(const Eigen::MatrixXd& w_cat, const Eigen::VectorXd& b, int hidden, const InputMap& map)
    : hidden_(hidden), hp_(padded(hidden)), k_(map.input_rows) {
  if (w_cat.rows() != 4 * Eigen::Index{hidden} || b.size() != w_cat.rows()) throw std::invalid_argument("PackedLstm: shapes");
  check_map(map, w_cat.cols());
  const int groups = hp_ / kP;
  w_.assign(static_cast<std::size_t>(groups) * static_cast<std::size_t>(k_) * 4 * kP, 0.0f);
  b_.assign(static_cast<std::size_t>(groups) * 4 * kP, 0.0f);
  for (int q = 0; q < 4; ++q)
    for (int u = 0; u < hidden_; ++u) {
      const int g = u / kP, lane = u % kP;
      const Eigen::Index row = Eigen::Index{q} * hidden_ + u;
      b_[static_cast<std::size_t>((g * 4 + q) * kP + lane)] = static_cast<float>(b(row));
      for (Eigen::Index c = 0; c < w_cat.cols(); ++c) {
        const int k = map.input_row[static_cast<std::size_t>(c)];
        w_[(static_cast<std::size_t>(g) * static_cast<std::size_t>(k_) + static_cast<std::size_t>(k)) * 4 * kP +
           static_cast<std::size_t>(q * kP + lane)] = static_cast<float>(w_cat(row, c));
      }
    }
}

void PackedLstm::step(int n, const float* U, int ldu, float* C, int ldc, float* H1, int ldh1, float* H2, int ldh2) const {
  const LstmArgs a{U, ldu, C, ldc, H1, ldh1, H2, ldh2};
  for (int g = 0; g < hp_ / kP; ++g) {
    // The group's weight panel (K x 4 packets) stays in L1 while the block's vehicles stream past.
    const float* w = w_.data() + static_cast<std::size_t>(g) * static_cast<std::size_t>(k_) * 4 * kP;
    const float* bias = b_.data() + static_cast<std::size_t>(g) * 4 * kP;
    for_each_tile<kLstmColumns>(n, [&](auto nr, int j0) { lstm_tile<decltype(nr)::value>(w, bias, k_, g * kP, j0, a); });
  }
}

PackedDense::PackedDense(const Eigen::MatrixXd& W, const Eigen::VectorXd& b, const InputMap& map, DenseActivation act)
    : rows_(static_cast<int>(W.rows())), rp_(padded(static_cast<int>(W.rows()))), k_(map.input_rows), act_(act) {
  if (b.size() != W.rows()) throw std::invalid_argument("PackedDense: shapes");
  check_map(map, W.cols());
  w_.assign(static_cast<std::size_t>(rp_) * static_cast<std::size_t>(k_), 0.0f);
  b_.assign(static_cast<std::size_t>(rp_), 0.0f);
  for (int r = 0; r < rows_; ++r) {
    const int g = r / kP, lane = r % kP;
    b_[static_cast<std::size_t>(r)] = static_cast<float>(b(r));
    for (Eigen::Index c = 0; c < W.cols(); ++c) {
      const int k = map.input_row[static_cast<std::size_t>(c)];
      w_[(static_cast<std::size_t>(g) * static_cast<std::size_t>(k_) + static_cast<std::size_t>(k)) * kP +
         static_cast<std::size_t>(lane)] = static_cast<float>(W(r, c));
    }
  }
}

void PackedDense::apply(int n, const float* X, int ldx, float* Y, int ldy) const {
  apply_impl(n, X, ldx, Y, ldy, nullptr, 0);
}

void PackedDense::apply_onto(int n, const float* X, int ldx, const float* S, int lds, float* Y, int ldy) const {
  apply_impl(n, X, ldx, Y, ldy, S, lds);
}

void PackedDense::apply_impl(int n, const float* X, int ldx, float* Y, int ldy, const float* S, int lds) const {
  const DenseArgs a{X, ldx, Y, ldy, act_, S, lds};
  for (int g = 0; g < rp_ / kP; ++g) {
    const float* w = w_.data() + static_cast<std::size_t>(g) * static_cast<std::size_t>(k_) * kP;
    const float* bias = b_.data() + static_cast<std::size_t>(g) * kP;
    for_each_tile<kDenseColumns>(n, [&](auto nr, int j0) { dense_tile<decltype(nr)::value>(w, bias, k_, g * kP, j0, a); });
  }
}

}  // namespace racer::kernels
