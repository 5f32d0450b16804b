#pragma once
// The fp32 kernels of the inference runtime (runtime/net_model.h): a layer of the network applied
// to a block of vehicles, the vehicles being the columns of every activation matrix.
//
// Why not Eigen's GEMM: a layer here is a small weight matrix (at most 4H x 2H = 256 x 128 for the
// default net) times a few hundred vehicle columns, called 20 times per window. Eigen re-packs the
// weights on every call, keeps a 48 x 4 register tile on AVX-512, and the gates then need a second
// pass over the 4H x n pre-activations, far from the core's fp32 FMA peak (bench_runtime prints
// each kernel's GFLOP/s next to the measured peak). Here the weights are packed ONCE (at model construction) into the order the
// micro-kernel reads them, the register tile is 4 gate packets x NR vehicles, and the LSTM cell
// (sigmoid, tanh, c and h) is applied to the tile while it is still in registers, so the
// pre-activations never reach memory.
//
// Portable: written with Eigen's packet primitives (pload, pmadd, pset1, its vectorised logistic
// and tanh in the LSTM cell, and runtime/monotone_tanh.h in the dense layers), so it compiles to AVX-512, AVX2/FMA, SSE or NEON, whatever -march gives
// Eigen. Every dimension is padded to a multiple of the packet size P with zero weights: a padded
// LSTM unit has zero pre-activations, so its c stays 0 and its h = sigma(0) tanh(0) = 0, and padded
// dense rows give tanh(0) = 0; zero weights read them, so padding changes no result.
//
// Layout: a matrix of `rows` x n vehicles is column-major with leading dimension ld >= rows
// (column j = vehicle j, contiguous). Nothing here allocates.
#include <cstddef>
#include <vector>

#include <Eigen/Core>

namespace racer::kernels {

// Floats per SIMD packet on this build (16 on AVX-512, 8 on AVX2, 4 on SSE/NEON).
int packet_size();
// n rounded up to a multiple of packet_size().
int padded(int n);

using FloatBuffer = std::vector<float, Eigen::aligned_allocator<float>>;

// Where the columns of a weight matrix land in the kernel's (padded) input: column c of W reads
// input row input_row[c]; `input_rows` is the input's padded height K.
struct InputMap {
  std::vector<int> input_row;
  int input_rows = 0;
};

// One LSTM layer, z = W_ih x + W_hh h_prev + b with gates (i, f, g, o) as in models/net_spec.h,
// packed for lstm_step(): the input U holds [x; h_prev] per vehicle at the rows the map gives.
class PackedLstm {
 public:
  PackedLstm() = default;
  // w_cat = [W_ih W_hh] (4H x (in + H)), b (4H), map: one input row per column of w_cat.
  PackedLstm(const Eigen::MatrixXd& w_cat, const Eigen::VectorXd& b, int hidden, const InputMap& map);

  int hidden() const { return hidden_; }
  int padded_hidden() const { return hp_; }
  int input_rows() const { return k_; }

  // One step for n vehicles: U (input_rows() x n, ld ldu) is read; C (padded_hidden() x n, ld ldc)
  // is c_prev on entry and c on return; h is written to H1 (ld ldh1) and, when h2 is not null, also
  // to H2 (ld ldh2) (e.g. the next step's input of this layer and the input of the layer above).
  // Each of H1, H2 receives padded_hidden() rows per vehicle and must not overlap U.
  void step(int n, const float* U, int ldu, float* C, int ldc, float* H1, int ldh1, float* H2, int ldh2) const;

 private:
  int hidden_ = 0, hp_ = 0, k_ = 0;
  FloatBuffer w_;  // per group of P units: K rows of [P i-weights, P f, P g, P o]
  FloatBuffer b_;  // per group: [P i, P f, P g, P o]
};

// A dense layer's activation. kTanh is monotone_tanh (runtime/monotone_tanh.h): monotone as
// rounded, so a network rational by its sign pattern stays rational in fp32. kApproxTanh is Eigen's
// vectorised tanh, whose rounding is not monotone: kept only to show what that costs
// (NetPrecision::kFloatApproxTanh; certify's fp32 check refutes a sign it breaks).
enum class DenseActivation { kIdentity, kTanh, kApproxTanh };

// A dense layer y = act(W x + b), packed for apply().
class PackedDense {
 public:
  PackedDense() = default;
  PackedDense(const Eigen::MatrixXd& W, const Eigen::VectorXd& b, const InputMap& map, DenseActivation act);

  int rows() const { return rows_; }
  int padded_rows() const { return rp_; }
  int input_rows() const { return k_; }

  // Y (padded_rows() x n, ld ldy) = act(W X + b) for X (input_rows() x n, ld ldx); Y must not overlap X.
  void apply(int n, const float* X, int ldx, float* Y, int ldy) const;
  // Y = act(S + W X) with S (padded_rows() x n, ld lds) in place of the bias: the sums start at S
  // and add W's columns in the same order apply() does. So a layer over [X1; X2] split into
  // S = W1 X1 + b (apply) and then apply_onto(X2, S) with W2 gives apply()'s result bit for bit
  // (the streaming net keeps S, the part of its head that depends on the state only).
  void apply_onto(int n, const float* X, int ldx, const float* S, int lds, float* Y, int ldy) const;

 private:
  void apply_impl(int n, const float* X, int ldx, float* Y, int ldy, const float* S, int lds) const;

  int rows_ = 0, rp_ = 0, k_ = 0;
  DenseActivation act_ = DenseActivation::kIdentity;
  FloatBuffer w_;  // per group of P rows: K rows of P weights
  FloatBuffer b_;
};

// The identity map for a matrix with `cols` columns read from rows 0..cols-1 of an input padded to
// `input_rows` rows.
InputMap identity_map(int cols, int input_rows);

}  // namespace racer::kernels
