// Every op: its forward rule (the public function) directly followed by its backward rule
// (bw_<op>). The backward rule receives dC = d root / d output and adds d root / d input into the
// inputs' gradients; acc() writes on first touch instead of zero-then-add.
#include "autodiff/ops.h"

#include <stdexcept>
#include <string>

namespace racer::ad {
namespace {

template <class S>
using Mat = typename Tape<S>::Mat;

std::string shape(Eigen::Index r, Eigen::Index c) { return std::to_string(r) + "x" + std::to_string(c); }

template <class M>
std::string shape(const M& m) {
  return shape(m.rows(), m.cols());
}

[[noreturn]] void shape_error(const char* op, const std::string& detail) {
  throw std::invalid_argument(std::string("autodiff ") + op + ": " + detail);
}

template <class S>
void check_var(const Tape<S>& t, Var v, const char* op) {
  if (!v.valid() || v.id >= t.size()) shape_error(op, "input is not on the tape");
}

// grad[id] += e (or = e on first touch). Only for inputs that require a gradient.
template <class S, class E>
void acc(Tape<S>& t, int id, const E& e) {
  auto& n = t.node(id);
  if (!n.requires_grad) return;
  if (!n.grad_set) {
    n.grad = e;
    n.grad_set = true;
  } else {
    n.grad += e;
  }
}
// The same for matrix products, evaluated straight into the gradient buffer.
template <class S, class E>
void acc_product(Tape<S>& t, int id, const E& e) {
  auto& n = t.node(id);
  if (!n.requires_grad) return;
  if (!n.grad_set) {
    n.grad.noalias() = e;
    n.grad_set = true;
  } else {
    n.grad.noalias() += e;
  }
}

template <class S>
int unary(Tape<S>& t, OpCode op, Var a, const char* name) {
  check_var(t, a, name);
  return t.new_node(op, {a.id});
}

template <class S>
int binary_same_shape(Tape<S>& t, OpCode op, Var a, Var b, const char* name) {
  check_var(t, a, name);
  check_var(t, b, name);
  const auto& A = t.value(a);
  const auto& B = t.value(b);
  if (A.rows() != B.rows() || A.cols() != B.cols()) shape_error(name, shape(A) + " vs " + shape(B));
  return t.new_node(op, {a.id, b.id});
}

}  // namespace

// ---------------------------------------------------------------- C = A B
template <class S>
Var matmul(Tape<S>& t, Var a, Var b) {
  check_var(t, a, "matmul");
  check_var(t, b, "matmul");
  if (t.value(a).cols() != t.value(b).rows()) shape_error("matmul", shape(t.value(a)) + " * " + shape(t.value(b)));
  const int id = t.new_node(OpCode::kMatMul, {a.id, b.id});
  t.node(id).value.noalias() = t.value(a) * t.value(b);
  return Var{id};
}
template <class S>
void bw_matmul(Tape<S>& t, int id) {  // dA = dC B^T, dB = A^T dC
  const auto& n = t.node(id);
  const int a = n.in[0], b = n.in[1];
  acc_product(t, a, n.grad * t.node(b).value.transpose());
  acc_product(t, b, t.node(a).value.transpose() * n.grad);
}

// ---------------------------------------------------------------- C = A + B
template <class S>
Var add(Tape<S>& t, Var a, Var b) {
  const int id = binary_same_shape(t, OpCode::kAdd, a, b, "add");
  t.node(id).value = t.value(a) + t.value(b);
  return Var{id};
}
template <class S>
void bw_add(Tape<S>& t, int id) {  // dA = dC, dB = dC
  const auto& n = t.node(id);
  acc(t, n.in[0], n.grad);
  acc(t, n.in[1], n.grad);
}

// ---------------------------------------------------------------- C = A - B
template <class S>
Var sub(Tape<S>& t, Var a, Var b) {
  const int id = binary_same_shape(t, OpCode::kSub, a, b, "sub");
  t.node(id).value = t.value(a) - t.value(b);
  return Var{id};
}
template <class S>
void bw_sub(Tape<S>& t, int id) {  // dA = dC, dB = -dC
  const auto& n = t.node(id);
  acc(t, n.in[0], n.grad);
  acc(t, n.in[1], -n.grad);
}

// ---------------------------------------------------------------- C = A .* B
template <class S>
Var mul(Tape<S>& t, Var a, Var b) {
  const int id = binary_same_shape(t, OpCode::kMul, a, b, "mul");
  t.node(id).value = t.value(a).cwiseProduct(t.value(b));
  return Var{id};
}
template <class S>
void bw_mul(Tape<S>& t, int id) {  // dA = dC .* B, dB = dC .* A
  const auto& n = t.node(id);
  const int a = n.in[0], b = n.in[1];
  acc(t, a, n.grad.cwiseProduct(t.node(b).value));
  acc(t, b, n.grad.cwiseProduct(t.node(a).value));
}

// ---------------------------------------------------------------- C = s0 A + s1
template <class S>
Var affine(Tape<S>& t, Var a, S scale, S shift) {
  const int id = unary(t, OpCode::kAffine, a, "affine");
  auto& n = t.node(id);
  n.s0 = scale;
  n.s1 = shift;
  n.value = (scale * t.value(a).array() + shift).matrix();
  return Var{id};
}
template <class S>
void bw_affine(Tape<S>& t, int id) {  // dA = s0 dC
  const auto& n = t.node(id);
  acc(t, n.in[0], n.s0 * n.grad);
}

// ---------------------------------------------------------------- C = s0 A + s1 B
template <class S>
Var lincomb(Tape<S>& t, Var a, S sa, Var b, S sb) {
  const int id = binary_same_shape(t, OpCode::kLinComb, a, b, "lincomb");
  auto& n = t.node(id);
  n.s0 = sa;
  n.s1 = sb;
  n.value = sa * t.value(a) + sb * t.value(b);
  return Var{id};
}
template <class S>
void bw_lincomb(Tape<S>& t, int id) {  // dA = s0 dC, dB = s1 dC
  const auto& n = t.node(id);
  acc(t, n.in[0], n.s0 * n.grad);
  acc(t, n.in[1], n.s1 * n.grad);
}

// ---------------------------------------------------------------- C = A + b 1^T
template <class S>
Var add_bias(Tape<S>& t, Var a, Var bias) {
  check_var(t, a, "add_bias");
  check_var(t, bias, "add_bias");
  const auto& A = t.value(a);
  const auto& b = t.value(bias);
  if (b.cols() != 1 || b.rows() != A.rows()) shape_error("add_bias", shape(A) + " + bias " + shape(b));
  const int id = t.new_node(OpCode::kAddBias, {a.id, bias.id});
  t.node(id).value = t.value(a).colwise() + t.value(bias).col(0);
  return Var{id};
}
template <class S>
void bw_add_bias(Tape<S>& t, int id) {  // dA = dC, db = dC 1 (row sums)
  const auto& n = t.node(id);
  acc(t, n.in[0], n.grad);
  acc(t, n.in[1], n.grad.rowwise().sum());
}

// ---------------------------------------------------------------- C = tanh(A)
template <class S>
Var tanh(Tape<S>& t, Var a) {
  const int id = unary(t, OpCode::kTanh, a, "tanh");
  t.node(id).value = t.value(a).array().tanh().matrix();
  return Var{id};
}
template <class S>
void bw_tanh(Tape<S>& t, int id) {  // dA = dC .* (1 - C^2)
  const auto& n = t.node(id);
  acc(t, n.in[0], (n.grad.array() * (S(1) - n.value.array().square())).matrix());
}

// ---------------------------------------------------------------- C = 1 / (1 + exp(-A))
template <class S>
Var sigmoid(Tape<S>& t, Var a) {
  const int id = unary(t, OpCode::kSigmoid, a, "sigmoid");
  t.node(id).value = t.value(a).array().logistic().matrix();
  return Var{id};
}
template <class S>
void bw_sigmoid(Tape<S>& t, int id) {  // dA = dC .* C (1 - C)
  const auto& n = t.node(id);
  acc(t, n.in[0], (n.grad.array() * n.value.array() * (S(1) - n.value.array())).matrix());
}

// ---------------------------------------------------------------- C = max(A, 0)
template <class S>
Var relu(Tape<S>& t, Var a) {
  const int id = unary(t, OpCode::kRelu, a, "relu");
  t.node(id).value = t.value(a).cwiseMax(S(0));
  return Var{id};
}
template <class S>
void bw_relu(Tape<S>& t, int id) {  // dA = dC .* [A > 0]
  const auto& n = t.node(id);
  const auto& A = t.node(n.in[0]).value;
  acc(t, n.in[0], (A.array() > S(0)).select(n.grad, S(0)).matrix());
}

// ---------------------------------------------------------------- C = A .* A
template <class S>
Var square(Tape<S>& t, Var a) {
  const int id = unary(t, OpCode::kSquare, a, "square");
  t.node(id).value = t.value(a).array().square().matrix();
  return Var{id};
}
template <class S>
void bw_square(Tape<S>& t, int id) {  // dA = 2 dC .* A
  const auto& n = t.node(id);
  acc(t, n.in[0], (S(2) * n.grad.array() * t.node(n.in[0]).value.array()).matrix());
}

// ---------------------------------------------------------------- C = 1 ./ A
// For racer-phys's closing brake (models/acc.h), whose room max(s - s0, 0.1) is never 0.
template <class S>
Var reciprocal(Tape<S>& t, Var a) {
  const int id = unary(t, OpCode::kReciprocal, a, "reciprocal");
  t.node(id).value = t.value(a).array().inverse().matrix();
  return Var{id};
}
template <class S>
void bw_reciprocal(Tape<S>& t, int id) {  // dA = -dC .* C^2
  const auto& n = t.node(id);
  acc(t, n.in[0], (-n.grad.array() * n.value.array().square()).matrix());
}

// ---------------------------------------------------------------- C = sqrt(A)
// For the ACC law's safe speed (models/acc.h), whose radicand is at least (b_max t_r)^2 > 0.
template <class S>
Var sqrt(Tape<S>& t, Var a) {
  const int id = unary(t, OpCode::kSqrt, a, "sqrt");
  t.node(id).value = t.value(a).array().sqrt().matrix();
  return Var{id};
}
template <class S>
void bw_sqrt(Tape<S>& t, int id) {  // dA = dC ./ (2 C)
  const auto& n = t.node(id);
  acc(t, n.in[0], (n.grad.array() / (S(2) * n.value.array())).matrix());
}

// ---------------------------------------------------------------- C = A[r0 : r0+n, :]
template <class S>
Var slice_rows(Tape<S>& t, Var a, int row0, int rows) {
  check_var(t, a, "slice_rows");
  const auto& A = t.value(a);
  if (row0 < 0 || rows < 0 || row0 + rows > A.rows())
    shape_error("slice_rows", "rows " + std::to_string(row0) + "+" + std::to_string(rows) + " of " + shape(A));
  const int id = t.new_node(OpCode::kSliceRows, {a.id});
  auto& n = t.node(id);
  n.i0 = row0;
  n.i1 = rows;
  n.value = t.value(a).middleRows(row0, rows);
  return Var{id};
}
template <class S>
void bw_slice_rows(Tape<S>& t, int id) {  // dA[r0 : r0+n, :] += dC
  const auto& n = t.node(id);
  if (!t.node(n.in[0]).requires_grad) return;
  t.grad_for_block(n.in[0]).middleRows(n.i0, n.i1) += n.grad;
}

// ---------------------------------------------------------------- C = A[:, c0 : c0+n]
template <class S>
Var slice_cols(Tape<S>& t, Var a, int col0, int cols) {
  check_var(t, a, "slice_cols");
  const auto& A = t.value(a);
  if (col0 < 0 || cols < 0 || col0 + cols > A.cols())
    shape_error("slice_cols", "cols " + std::to_string(col0) + "+" + std::to_string(cols) + " of " + shape(A));
  const int id = t.new_node(OpCode::kSliceCols, {a.id});
  auto& n = t.node(id);
  n.i0 = col0;
  n.i1 = cols;
  n.value = t.value(a).middleCols(col0, cols);
  return Var{id};
}
template <class S>
void bw_slice_cols(Tape<S>& t, int id) {  // dA[:, c0 : c0+n] += dC
  const auto& n = t.node(id);
  if (!t.node(n.in[0]).requires_grad) return;
  t.grad_for_block(n.in[0]).middleCols(n.i0, n.i1) += n.grad;
}

// ---------------------------------------------------------------- C = [A; B]
template <class S>
Var concat_rows(Tape<S>& t, Var a, Var b) {
  check_var(t, a, "concat_rows");
  check_var(t, b, "concat_rows");
  const auto& A = t.value(a);
  const auto& B = t.value(b);
  if (A.cols() != B.cols()) shape_error("concat_rows", shape(A) + " over " + shape(B));
  const int id = t.new_node(OpCode::kConcatRows, {a.id, b.id});
  auto& C = t.node(id).value;
  C.resize(A.rows() + B.rows(), A.cols());
  C.topRows(A.rows()) = A;
  C.bottomRows(B.rows()) = B;
  return Var{id};
}
template <class S>
void bw_concat_rows(Tape<S>& t, int id) {  // dA = dC[top], dB = dC[bottom]
  const auto& n = t.node(id);
  const auto ra = t.node(n.in[0]).value.rows();
  acc(t, n.in[0], n.grad.topRows(ra));
  acc(t, n.in[1], n.grad.bottomRows(n.grad.rows() - ra));
}

// ---------------------------------------------------------------- C = [A0 A1 ... An-1]
template <class S>
Var concat_cols(Tape<S>& t, const std::vector<Var>& parts) {
  if (parts.empty()) shape_error("concat_cols", "no inputs");
  Eigen::Index cols = 0;
  for (const Var& p : parts) {
    check_var(t, p, "concat_cols");
    if (t.value(p).rows() != t.value(parts[0]).rows())
      shape_error("concat_cols", shape(t.value(parts[0])) + " beside " + shape(t.value(p)));
    cols += t.value(p).cols();
  }
  const int id = t.new_node_n(OpCode::kConcatCols, parts);
  auto& C = t.node(id).value;
  C.resize(t.value(parts[0]).rows(), cols);
  Eigen::Index c0 = 0;
  for (const Var& p : parts) {
    const auto& P = t.value(p);
    C.middleCols(c0, P.cols()) = P;
    c0 += P.cols();
  }
  return Var{id};
}
template <class S>
void bw_concat_cols(Tape<S>& t, int id) {  // dAk = dC[:, block k]
  const auto& n = t.node(id);
  Eigen::Index c0 = 0;
  for (int p : n.in) {
    const auto w = t.node(p).value.cols();
    acc(t, p, n.grad.middleCols(c0, w));
    c0 += w;
  }
}

// ---------------------------------------------------------------- C = [A A ... A]
template <class S>
Var tile_cols(Tape<S>& t, Var a, int copies) {
  check_var(t, a, "tile_cols");
  if (copies < 1) shape_error("tile_cols", "copies must be >= 1");
  const int id = t.new_node(OpCode::kTileCols, {a.id});
  auto& n = t.node(id);
  n.i0 = copies;
  const auto& A = t.value(a);
  n.value.resize(A.rows(), A.cols() * copies);
  for (int k = 0; k < copies; ++k) n.value.middleCols(k * A.cols(), A.cols()) = A;
  return Var{id};
}
template <class S>
void bw_tile_cols(Tape<S>& t, int id) {  // dA = sum_k dC[:, block k]
  const auto& n = t.node(id);
  const int a = n.in[0];
  if (!t.node(a).requires_grad) return;
  const auto w = t.node(a).value.cols();
  for (int k = 0; k < n.i0; ++k) acc(t, a, n.grad.middleCols(k * w, w));
}

// ---------------------------------------------------------------- C = sum(A)
template <class S>
Var sum(Tape<S>& t, Var a) {
  const int id = unary(t, OpCode::kSum, a, "sum");
  t.node(id).value.resize(1, 1);
  t.node(id).value(0, 0) = t.value(a).sum();
  return Var{id};
}
template <class S>
void bw_sum(Tape<S>& t, int id) {  // dA = dC 1 1^T
  const auto& n = t.node(id);
  const auto& A = t.node(n.in[0]).value;
  acc(t, n.in[0], Mat<S>::Constant(A.rows(), A.cols(), n.grad(0, 0)));
}

// ---------------------------------------------------------------- C = mean(A)
template <class S>
Var mean(Tape<S>& t, Var a) {
  const int id = unary(t, OpCode::kMean, a, "mean");
  if (t.value(a).size() == 0) shape_error("mean", "empty input");
  t.node(id).value.resize(1, 1);
  t.node(id).value(0, 0) = t.value(a).mean();
  return Var{id};
}
template <class S>
void bw_mean(Tape<S>& t, int id) {  // dA = dC / n
  const auto& n = t.node(id);
  const auto& A = t.node(n.in[0]).value;
  acc(t, n.in[0], Mat<S>::Constant(A.rows(), A.cols(), n.grad(0, 0) / static_cast<S>(A.size())));
}

// ---------------------------------------------------------------- fused LSTM cell
// value = [h; c]; aux = [i; f; g; o; tanh(c)] kept for the backward rule.
template <class S>
Var lstm_cell(Tape<S>& t, Var z, Var c_prev) {
  check_var(t, z, "lstm_cell");
  const auto& Z = t.value(z);
  if (Z.rows() % 4 != 0) shape_error("lstm_cell", "z has " + shape(Z) + ", rows must be 4H");
  const Eigen::Index H = Z.rows() / 4, B = Z.cols();
  if (c_prev.valid()) {
    check_var(t, c_prev, "lstm_cell");
    if (t.value(c_prev).rows() != H || t.value(c_prev).cols() != B)
      shape_error("lstm_cell", "c_prev " + shape(t.value(c_prev)) + " for z " + shape(Z));
  }
  const int id = c_prev.valid() ? t.new_node(OpCode::kLstmCell, {z.id, c_prev.id}) : t.new_node(OpCode::kLstmCell, {z.id});
  auto& n = t.node(id);
  n.aux.resize(5 * H, B);
  n.value.resize(2 * H, B);
  auto i = n.aux.middleRows(0, H), f = n.aux.middleRows(H, H), g = n.aux.middleRows(2 * H, H),
       o = n.aux.middleRows(3 * H, H), tc = n.aux.middleRows(4 * H, H);
  i = Z.middleRows(0, H).array().logistic().matrix();
  f = Z.middleRows(H, H).array().logistic().matrix();
  g = Z.middleRows(2 * H, H).array().tanh().matrix();
  o = Z.middleRows(3 * H, H).array().logistic().matrix();
  auto h = n.value.topRows(H), c = n.value.bottomRows(H);
  if (c_prev.valid()) {
    c = (f.array() * t.value(c_prev).array() + i.array() * g.array()).matrix();
  } else {
    c = (i.array() * g.array()).matrix();
  }
  tc = c.array().tanh().matrix();
  h = (o.array() * tc.array()).matrix();
  return Var{id};
}
template <class S>
void bw_lstm_cell(Tape<S>& t, int id) {
  auto& n = t.node(id);
  const Eigen::Index H = n.value.rows() / 2;
  const auto i = n.aux.middleRows(0, H).array(), f = n.aux.middleRows(H, H).array(),
             g = n.aux.middleRows(2 * H, H).array(), o = n.aux.middleRows(3 * H, H).array(),
             tc = n.aux.middleRows(4 * H, H).array();
  const auto dh = n.grad.topRows(H).array();
  // dc = dL/dc (direct) + dL/dh * o * (1 - tanh(c)^2); kept in the c rows of this node's grad,
  // which nothing reads after this rule.
  auto dc = n.grad.bottomRows(H).array();
  dc += dh * o * (S(1) - tc.square());
  const bool has_prev = n.in.size() > 1;
  const auto& zn = t.node(n.in[0]);
  if (zn.requires_grad) {
    // Written straight into z's gradient (no temporary): z is usually a fresh add/slice node.
    auto dz = t.grad_for_block(n.in[0]).array();
    dz.middleRows(0, H) += dc * g * i * (S(1) - i);
    if (has_prev) dz.middleRows(H, H) += dc * t.node(n.in[1]).value.array() * f * (S(1) - f);
    dz.middleRows(2 * H, H) += dc * i * (S(1) - g.square());
    dz.middleRows(3 * H, H) += dh * tc * o * (S(1) - o);
  }
  if (has_prev) acc(t, n.in[1], (dc * f).matrix());
}

// ---------------------------------------------------------------- fused LSTM layer
// value = [H_all; C_all]; aux = [i; f; g; o; tanh(c)] of every step; aux2 = workspace.
template <class S>
Var lstm_layer(Tape<S>& t, Var zx, Var W_hh, int batch, int steps) {
  check_var(t, zx, "lstm_layer");
  check_var(t, W_hh, "lstm_layer");
  const auto& Zx = t.value(zx);
  const auto& W = t.value(W_hh);
  const Eigen::Index H = W.cols();
  if (W.rows() != 4 * H || Zx.rows() != 4 * H) shape_error("lstm_layer", "zx " + shape(Zx) + ", W_hh " + shape(W));
  if (steps < 1 || batch < 1 || Zx.cols() % batch != 0 || Zx.cols() < Eigen::Index{steps} * batch)
    shape_error("lstm_layer", "zx " + shape(Zx) + " for " + std::to_string(steps) + " steps of batch " +
                                  std::to_string(batch));
  const int id = t.new_node(OpCode::kLstmLayer, {zx.id, W_hh.id});
  auto& n = t.node(id);
  n.i0 = steps;
  const Eigen::Index B = batch;
  n.i1 = batch;
  n.value.resize(2 * H, steps * B);
  n.aux.resize(5 * H, steps * B);
  // aux2 is sized for the backward rule's dz of every step (it holds one step's z here), so the
  // forward and backward passes of a training step do not reallocate it back and forth.
  n.aux2.resize(4 * H, steps * B);
  auto z = n.aux2.leftCols(B);
  for (int s = 0; s < steps; ++s) {
    const Eigen::Index c0 = s * B;
    z = Zx.middleCols(c0, B);
    if (s > 0) z.noalias() += W * n.value.block(0, c0 - B, H, B);
    auto i = n.aux.block(0, c0, H, B), f = n.aux.block(H, c0, H, B), g = n.aux.block(2 * H, c0, H, B),
         o = n.aux.block(3 * H, c0, H, B), tc = n.aux.block(4 * H, c0, H, B);
    i = z.middleRows(0, H).array().logistic().matrix();
    f = z.middleRows(H, H).array().logistic().matrix();
    g = z.middleRows(2 * H, H).array().tanh().matrix();
    o = z.middleRows(3 * H, H).array().logistic().matrix();
    auto c = n.value.block(H, c0, H, B);
    if (s > 0) {
      c = (f.array() * n.value.block(H, c0 - B, H, B).array() + i.array() * g.array()).matrix();
    } else {
      c = (i.array() * g.array()).matrix();
    }
    tc = c.array().tanh().matrix();
    n.value.block(0, c0, H, B) = (o.array() * tc.array()).matrix();
  }
  return Var{id};
}
template <class S>
void bw_lstm_layer(Tape<S>& t, int id) {
  auto& n = t.node(id);
  const int steps = n.i0;
  const Eigen::Index B = n.i1, H = n.value.rows() / 2;
  const int zx = n.in[0], w = n.in[1];
  const auto& W = t.node(w).value;
  auto& dz = n.aux2;  // becomes d root / d pre-activations of every step
  dz.resize(4 * H, steps * B);
  thread_local Mat<S> dh, dc;  // the recurrence's carries; reused, so no allocation per call
  dh.resize(H, B);
  dc.resize(H, B);
  for (int s = steps - 1; s >= 0; --s) {
    const Eigen::Index c0 = s * B;
    const auto i = n.aux.block(0, c0, H, B).array(), f = n.aux.block(H, c0, H, B).array(),
               g = n.aux.block(2 * H, c0, H, B).array(), o = n.aux.block(3 * H, c0, H, B).array(),
               tc = n.aux.block(4 * H, c0, H, B).array();
    // dh = direct + W_hh^T dz_{s+1};  dc = direct + f_{s+1} dc_{s+1} + dh o (1 - tanh(c)^2)
    if (s == steps - 1) {
      dh = n.grad.block(0, c0, H, B);
      dc = n.grad.block(H, c0, H, B);
    } else {
      dh += n.grad.block(0, c0, H, B);
      dc = (dc.array() * n.aux.block(H, c0 + B, H, B).array()).matrix() + n.grad.block(H, c0, H, B);
    }
    dc.array() += dh.array() * o * (S(1) - tc.square());
    auto dzs = dz.middleCols(c0, B);
    dzs.middleRows(0, H) = (dc.array() * g * i * (S(1) - i)).matrix();
    if (s > 0) {
      dzs.middleRows(H, H) = (dc.array() * n.value.block(H, c0 - B, H, B).array() * f * (S(1) - f)).matrix();
    } else {
      dzs.middleRows(H, H).setZero();
    }
    dzs.middleRows(2 * H, H) = (dc.array() * i * (S(1) - g.square())).matrix();
    dzs.middleRows(3 * H, H) = (dh.array() * tc * o * (S(1) - o)).matrix();
    if (s > 0) dh.noalias() = W.transpose() * dzs;
  }
  if (t.node(zx).requires_grad) {
    auto& zn = t.node(zx);
    if (!zn.grad_set && zn.value.cols() == dz.cols()) {  // the usual case: a first, whole write
      zn.grad = dz;
      zn.grad_set = true;
    } else {
      t.grad_for_block(zx).leftCols(steps * B) += dz;
    }
  }
  // d W_hh = sum_s dz_s h_{s-1}^T, as one product over steps 1..steps-1.
  if (steps > 1)
    acc_product(t, w, dz.rightCols((steps - 1) * B) * n.value.block(0, 0, H, (steps - 1) * B).transpose());
}

namespace detail {
template <class S>
void backward_op(Tape<S>& t, int id) {
  switch (t.node(id).op) {
    case OpCode::kLeaf: return;
    case OpCode::kMatMul: return bw_matmul(t, id);
    case OpCode::kAdd: return bw_add(t, id);
    case OpCode::kSub: return bw_sub(t, id);
    case OpCode::kMul: return bw_mul(t, id);
    case OpCode::kAffine: return bw_affine(t, id);
    case OpCode::kLinComb: return bw_lincomb(t, id);
    case OpCode::kAddBias: return bw_add_bias(t, id);
    case OpCode::kTanh: return bw_tanh(t, id);
    case OpCode::kSigmoid: return bw_sigmoid(t, id);
    case OpCode::kRelu: return bw_relu(t, id);
    case OpCode::kSquare: return bw_square(t, id);
    case OpCode::kReciprocal: return bw_reciprocal(t, id);
    case OpCode::kSqrt: return bw_sqrt(t, id);
    case OpCode::kSliceRows: return bw_slice_rows(t, id);
    case OpCode::kSliceCols: return bw_slice_cols(t, id);
    case OpCode::kConcatRows: return bw_concat_rows(t, id);
    case OpCode::kConcatCols: return bw_concat_cols(t, id);
    case OpCode::kTileCols: return bw_tile_cols(t, id);
    case OpCode::kSum: return bw_sum(t, id);
    case OpCode::kMean: return bw_mean(t, id);
    case OpCode::kLstmCell: return bw_lstm_cell(t, id);
    case OpCode::kLstmLayer: return bw_lstm_layer(t, id);
  }
}
template void backward_op<float>(Tape<float>&, int);
template void backward_op<double>(Tape<double>&, int);
}  // namespace detail

#define RACER_AD_INSTANTIATE(S)                                           \
  template Var matmul<S>(Tape<S>&, Var, Var);                             \
  template Var add<S>(Tape<S>&, Var, Var);                                \
  template Var sub<S>(Tape<S>&, Var, Var);                                \
  template Var mul<S>(Tape<S>&, Var, Var);                                \
  template Var affine<S>(Tape<S>&, Var, S, S);                            \
  template Var lincomb<S>(Tape<S>&, Var, S, Var, S);                      \
  template Var add_bias<S>(Tape<S>&, Var, Var);                           \
  template Var tanh<S>(Tape<S>&, Var);                                    \
  template Var sigmoid<S>(Tape<S>&, Var);                                 \
  template Var relu<S>(Tape<S>&, Var);                                    \
  template Var square<S>(Tape<S>&, Var);                                  \
  template Var reciprocal<S>(Tape<S>&, Var);                              \
  template Var sqrt<S>(Tape<S>&, Var);                                    \
  template Var slice_rows<S>(Tape<S>&, Var, int, int);                    \
  template Var slice_cols<S>(Tape<S>&, Var, int, int);                    \
  template Var concat_rows<S>(Tape<S>&, Var, Var);                        \
  template Var concat_cols<S>(Tape<S>&, const std::vector<Var>&);         \
  template Var tile_cols<S>(Tape<S>&, Var, int);                          \
  template Var sum<S>(Tape<S>&, Var);                                     \
  template Var mean<S>(Tape<S>&, Var);                                    \
  template Var lstm_cell<S>(Tape<S>&, Var, Var);                          \
  template Var lstm_layer<S>(Tape<S>&, Var, Var, int, int);
RACER_AD_INSTANTIATE(float)
RACER_AD_INSTANTIATE(double)
#undef RACER_AD_INSTANTIATE

}  // namespace racer::ad
