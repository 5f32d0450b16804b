// Every autodiff op: its gradient against central differences (double), its values against the
// formula, and the fused LSTM cell and the tangent (JVP) helpers against their primitive versions.
#include <gtest/gtest.h>

#include <random>

#include "autodiff/layers.h"
#include "autodiff/ops.h"
#include "grad_check.h"

namespace racer::ad {
namespace {

using racer::test::fd_gradient;
using racer::test::random_matrix;
using racer::test::relative_error;
using T = Tape<double>;
using Build = std::function<Var(T&, const std::vector<Var>&)>;

// f(inputs) = sum(probe .* op(inputs)) with a fixed random probe, so every output element gets a
// different weight in the gradient (a plain sum would hide transposed or permuted rules).
double probe_loss(T& t, const std::vector<Eigen::MatrixXd>& inputs, const Build& op, const Eigen::MatrixXd* probe,
                  std::vector<Var>* vars, Var* out_var) {
  t.clear();
  std::vector<Var> v;
  for (const auto& x : inputs) v.push_back(t.leaf(x, true));
  const Var out = op(t, v);
  const Var f = sum(t, mul(t, out, t.leaf(*probe, false)));
  if (vars) *vars = v;
  if (out_var) *out_var = out;
  return t.scalar(f);
}

// Checks d f / d every input against central differences; returns the worst relative error.
double check_op(std::vector<Eigen::MatrixXd> inputs, const Build& op, unsigned seed = 1) {
  std::mt19937 rng(seed);
  T t;
  Var out;
  std::vector<Var> vars;
  // Probe shaped like the output.
  {
    t.clear();
    std::vector<Var> v;
    for (const auto& x : inputs) v.push_back(t.leaf(x, true));
    out = op(t, v);
  }
  const Eigen::MatrixXd probe = random_matrix(rng, t.value(out).rows(), t.value(out).cols());
  probe_loss(t, inputs, op, &probe, &vars, &out);
  t.backward(Var{t.size() - 1});
  std::vector<Eigen::MatrixXd> grads;
  for (const Var& v : vars) grads.push_back(t.grad(v));
  double worst = 0;
  for (std::size_t k = 0; k < inputs.size(); ++k) {
    T t2;
    auto f = [&] { return probe_loss(t2, inputs, op, &probe, nullptr, nullptr); };
    const Eigen::MatrixXd fd = fd_gradient(f, inputs[k]);
    EXPECT_GT(fd.norm(), 1e-8) << "input " << k << " has no effect: the check would be vacuous";
    worst = std::max(worst, relative_error(grads[k], fd));
  }
  return worst;
}

constexpr double kTol = 1e-6;

class OpGradient : public ::testing::Test {
 protected:
  std::mt19937 rng{42};
  Eigen::MatrixXd m(Eigen::Index r, Eigen::Index c) { return random_matrix(rng, r, c); }
  // Entries with |x| in [0.2, 1] and random sign: away from the ReLU kink.
  Eigen::MatrixXd away_from_zero(Eigen::Index r, Eigen::Index c) {
    Eigen::MatrixXd x = random_matrix(rng, r, c, 0.2, 1.0);
    const Eigen::MatrixXd s = random_matrix(rng, r, c);
    return (s.array() < 0).select(-x, x);
  }
};

TEST_F(OpGradient, MatMul) {
  EXPECT_LE(check_op({m(3, 4), m(4, 5)}, [](T& t, auto& v) { return matmul(t, v[0], v[1]); }), kTol);
}
TEST_F(OpGradient, AddSubMul) {
  EXPECT_LE(check_op({m(3, 4), m(3, 4)}, [](T& t, auto& v) { return add(t, v[0], v[1]); }), kTol);
  EXPECT_LE(check_op({m(3, 4), m(3, 4)}, [](T& t, auto& v) { return sub(t, v[0], v[1]); }), kTol);
  EXPECT_LE(check_op({m(3, 4), m(3, 4)}, [](T& t, auto& v) { return mul(t, v[0], v[1]); }), kTol);
}
TEST_F(OpGradient, AffineAndLinComb) {
  EXPECT_LE(check_op({m(2, 3)}, [](T& t, auto& v) { return affine(t, v[0], -1.7, 0.3); }), kTol);
  EXPECT_LE(check_op({m(2, 3), m(2, 3)}, [](T& t, auto& v) { return lincomb(t, v[0], 0.7, v[1], -2.5); }), kTol);
}
TEST_F(OpGradient, AddBias) {
  EXPECT_LE(check_op({m(4, 6), m(4, 1)}, [](T& t, auto& v) { return add_bias(t, v[0], v[1]); }), kTol);
}
TEST_F(OpGradient, Activations) {
  EXPECT_LE(check_op({2 * m(3, 5)}, [](T& t, auto& v) { return tanh(t, v[0]); }), kTol);
  EXPECT_LE(check_op({3 * m(3, 5)}, [](T& t, auto& v) { return sigmoid(t, v[0]); }), kTol);
  EXPECT_LE(check_op({away_from_zero(3, 5)}, [](T& t, auto& v) { return relu(t, v[0]); }), kTol);
  EXPECT_LE(check_op({m(3, 5)}, [](T& t, auto& v) { return square(t, v[0]); }), kTol);
  // Away from its pole: entries of magnitude 0.4 .. 2.
  EXPECT_LE(check_op({away_from_zero(3, 5) * 2.0}, [](T& t, auto& v) { return reciprocal(t, v[0]); }), kTol);
  // On its domain, away from 0 (the safe speed's radicand is at least (b_max t_r)^2): 0.4 .. 2.
  const Eigen::MatrixXd positive = (away_from_zero(3, 5) * 2.0).cwiseAbs();
  EXPECT_LE(check_op({positive}, [](T& t, auto& v) { return sqrt(t, v[0]); }), kTol);
}
TEST_F(OpGradient, SlicesConcatTile) {
  EXPECT_LE(check_op({m(6, 4)}, [](T& t, auto& v) { return slice_rows(t, v[0], 2, 3); }), kTol);
  EXPECT_LE(check_op({m(4, 7)}, [](T& t, auto& v) { return slice_cols(t, v[0], 1, 4); }), kTol);
  EXPECT_LE(check_op({m(2, 4), m(3, 4)}, [](T& t, auto& v) { return concat_rows(t, v[0], v[1]); }), kTol);
  EXPECT_LE(check_op({m(3, 2), m(3, 1), m(3, 4)}, [](T& t, auto& v) { return concat_cols(t, v); }), kTol);
  EXPECT_LE(check_op({m(3, 2)}, [](T& t, auto& v) { return tile_cols(t, v[0], 3); }), kTol);
}
TEST_F(OpGradient, Reductions) {
  EXPECT_LE(check_op({m(3, 4)}, [](T& t, auto& v) { return sum(t, v[0]); }), kTol);
  EXPECT_LE(check_op({m(3, 4)}, [](T& t, auto& v) { return mean(t, v[0]); }), kTol);
}
TEST_F(OpGradient, FusedLstmCell) {
  EXPECT_LE(check_op({2 * m(12, 5), m(3, 5)}, [](T& t, auto& v) { return lstm_cell(t, v[0], v[1]); }), kTol);
  EXPECT_LE(check_op({2 * m(12, 5)}, [](T& t, auto& v) { return lstm_cell(t, v[0], Var{}); }), kTol);
}
TEST_F(OpGradient, FusedLstmLayer) {
  // H = 3, batch 2: 4 steps and the single-step edge case.
  EXPECT_LE(check_op({2 * m(12, 8), m(12, 3)}, [](T& t, auto& v) { return lstm_layer(t, v[0], v[1], 2, 4); }), kTol);
  // One step never reads W_hh (zero initial state), so only zx is an input there.
  const Eigen::MatrixXd w = m(12, 3);
  EXPECT_LE(check_op({2 * m(12, 2)}, [&w](T& t, auto& v) { return lstm_layer(t, v[0], t.leaf(w, false), 2, 1); }), kTol);
}
TEST_F(OpGradient, ReusedInputAccumulates) {
  // x used twice by one op and by two ops: both contributions must add up.
  EXPECT_LE(check_op({m(3, 3)}, [](T& t, auto& v) { return mul(t, v[0], v[0]); }), kTol);
  EXPECT_LE(check_op({m(3, 3)}, [](T& t, auto& v) { return add(t, matmul(t, v[0], v[0]), tanh(t, v[0])); }), kTol);
}

TEST(OpValues, MatchFormulas) {
  T t;
  Eigen::MatrixXd a(2, 2), b(2, 2), bias(2, 1);
  a << 1, -2, 3, 0.5;
  b << 0.5, 1, -1, 2;
  bias << 10, -10;
  const Var va = t.leaf(a, false), vb = t.leaf(b, false), vbias = t.leaf(bias, false);
  Eigen::MatrixXd ab(2, 2);
  ab << 2.5, -3, 1, 4;
  EXPECT_TRUE(t.value(matmul(t, va, vb)).isApprox(ab));
  EXPECT_DOUBLE_EQ(t.value(add_bias(t, va, vbias))(1, 0), -7.0);
  EXPECT_DOUBLE_EQ(t.value(relu(t, va))(0, 1), 0.0);
  EXPECT_DOUBLE_EQ(t.value(sigmoid(t, va))(0, 0), 1.0 / (1.0 + std::exp(-1.0)));
  EXPECT_DOUBLE_EQ(t.scalar(mean(t, va)), 0.625);
  EXPECT_DOUBLE_EQ(t.value(tile_cols(t, va, 2))(1, 3), 0.5);
  EXPECT_DOUBLE_EQ(t.value(lincomb(t, va, 2.0, vb, -1.0))(1, 1), -1.0);
}

TEST(OpShapes, MismatchesThrow) {
  T t;
  const Var a = t.leaf(Eigen::MatrixXd::Ones(2, 3), false), b = t.leaf(Eigen::MatrixXd::Ones(2, 2), false);
  EXPECT_THROW(matmul(t, a, b), std::invalid_argument);
  EXPECT_THROW(add(t, a, b), std::invalid_argument);
  EXPECT_THROW(add_bias(t, a, b), std::invalid_argument);
  EXPECT_THROW(slice_rows(t, a, 1, 2), std::invalid_argument);
  EXPECT_THROW(slice_cols(t, a, -1, 2), std::invalid_argument);
  EXPECT_THROW(lstm_cell(t, a, Var{}), std::invalid_argument);
  EXPECT_THROW(t.backward(a), std::invalid_argument);  // not 1 x 1
  EXPECT_THROW(add(t, a, Var{}), std::invalid_argument);
}

// The fused cell is checked against the same cell spelled out in primitives: values and gradients.
TEST(LstmCell, FusedEqualsPrimitive) {
  std::mt19937 rng(7);
  const Eigen::MatrixXd z = 2 * random_matrix(rng, 16, 6), c0 = random_matrix(rng, 4, 6);
  const Eigen::MatrixXd ph = random_matrix(rng, 4, 6), pc = random_matrix(rng, 4, 6);
  for (bool with_prev : {true, false}) {
    T t1, t2;
    const Var z1 = t1.leaf(z, true), c1 = with_prev ? t1.leaf(c0, true) : Var{};
    const Var hc = lstm_cell(t1, z1, c1);
    const Var f1 = add(t1, sum(t1, mul(t1, slice_rows(t1, hc, 0, 4), t1.leaf(ph, false))),
                       sum(t1, mul(t1, slice_rows(t1, hc, 4, 4), t1.leaf(pc, false))));
    t1.backward(f1);
    const Var z2 = t2.leaf(z, true), c2 = with_prev ? t2.leaf(c0, true) : Var{};
    const auto cell = lstm_cell_primitive(t2, z2, c2);
    const Var f2 = add(t2, sum(t2, mul(t2, cell.h, t2.leaf(ph, false))), sum(t2, mul(t2, cell.c, t2.leaf(pc, false))));
    t2.backward(f2);
    EXPECT_NEAR(t1.scalar(f1), t2.scalar(f2), 1e-14);
    EXPECT_LE((t1.grad(z1) - t2.grad(z2)).norm(), 1e-13 * t2.grad(z2).norm());
    if (with_prev) {
      EXPECT_LE((t1.grad(c1) - t2.grad(c2)).norm(), 1e-13 * t2.grad(c2).norm());
    }
  }
}

// The fused layer against a loop of primitive cells with explicit W_hh products: values and
// gradients (also w.r.t. the unused trailing columns of zx, which must stay zero).
TEST(LstmLayer, FusedEqualsPrimitiveLoop) {
  std::mt19937 rng(9);
  const int H = 4, B = 3, steps = 5;
  const Eigen::MatrixXd zx = 2 * random_matrix(rng, 4 * H, (steps + 1) * B), W = random_matrix(rng, 4 * H, H);
  const Eigen::MatrixXd probe = random_matrix(rng, 2 * H, steps * B);
  T t1, t2;
  const Var zx1 = t1.leaf(zx, true), w1 = t1.leaf(W, true);
  const Var layer = lstm_layer(t1, zx1, w1, B, steps);
  const Var f1 = sum(t1, mul(t1, layer, t1.leaf(probe, false)));
  t1.backward(f1);
  const Var zx2 = t2.leaf(zx, true), w2 = t2.leaf(W, true);
  Var h, c;
  std::vector<Var> hs, cs;
  for (int s = 0; s < steps; ++s) {
    Var z = slice_cols(t2, zx2, s * B, B);
    if (h.valid()) z = add(t2, z, matmul(t2, w2, h));
    const auto cell = lstm_cell_primitive(t2, z, c);
    h = cell.h;
    c = cell.c;
    hs.push_back(h);
    cs.push_back(c);
  }
  const Var hc = concat_rows(t2, concat_cols(t2, hs), concat_cols(t2, cs));
  const Var f2 = sum(t2, mul(t2, hc, t2.leaf(probe, false)));
  t2.backward(f2);
  EXPECT_LE((t1.value(layer) - t2.value(hc)).norm(), 1e-13);
  EXPECT_NEAR(t1.scalar(f1), t2.scalar(f2), 1e-12);
  EXPECT_LE((t1.grad(zx1) - t2.grad(zx2)).norm(), 1e-12 * t2.grad(zx2).norm());
  EXPECT_LE((t1.grad(w1) - t2.grad(w2)).norm(), 1e-12 * t2.grad(w2).norm());
  EXPECT_EQ(t1.grad(zx1).rightCols(B).norm(), 0.0);
}

// lstm_cell_jvp against central differences of the cell along the tangent directions.
TEST(LstmCell, TangentMatchesFiniteDifferences) {
  std::mt19937 rng(11);
  const int H = 3, B = 4, K = 2;
  const Eigen::MatrixXd z = 2 * random_matrix(rng, 4 * H, B), c0 = random_matrix(rng, H, B);
  const Eigen::MatrixXd dz = random_matrix(rng, 4 * H, K * B), dc0 = random_matrix(rng, H, K * B);
  T t;
  const Var zv = t.leaf(z, false), cv = t.leaf(c0, false);
  const auto cell = lstm_cell_primitive(t, zv, cv);
  const auto tan = lstm_cell_jvp(t, cell, cv, t.leaf(dz, false), t.leaf(dc0, false), K);
  const double h = 1e-6;
  for (int k = 0; k < K; ++k) {
    auto run = [&](double eps) {
      T t2;
      const Var z2 = t2.leaf(z + eps * dz.middleCols(k * B, B), false);
      const Var c2 = t2.leaf(c0 + eps * dc0.middleCols(k * B, B), false);
      const auto c = lstm_cell_primitive(t2, z2, c2);
      return std::pair<Eigen::MatrixXd, Eigen::MatrixXd>(t2.value(c.h), t2.value(c.c));
    };
    const auto p = run(h), m = run(-h);
    const Eigen::MatrixXd fd_h = (p.first - m.first) / (2 * h), fd_c = (p.second - m.second) / (2 * h);
    EXPECT_LE(relative_error(t.value(tan.h).middleCols(k * B, B), fd_h), 1e-6);
    EXPECT_LE(relative_error(t.value(tan.c).middleCols(k * B, B), fd_c), 1e-6);
  }
}

// Second order: reverse mode through a recorded tangent. g(W) = sum(probe .* d tanh(W x)/dx . u)
// is a function of a derivative; its gradient w.r.t. W must match central differences.
TEST(SecondOrder, GradientOfTangentMatchesFiniteDifferences) {
  std::mt19937 rng(5);
  Eigen::MatrixXd W = random_matrix(rng, 4, 3);
  const Eigen::MatrixXd x = random_matrix(rng, 3, 5), u = random_matrix(rng, 3, 10), probe = random_matrix(rng, 4, 10);
  auto g = [&](T& t, Var* wv) {
    t.clear();
    const Var w = t.leaf(W, true);
    const Var y = tanh(t, matmul(t, w, t.leaf(x, false)));
    const Var dy = tanh_jvp(t, y, matmul(t, w, t.leaf(u, false)), 2);
    if (wv) *wv = w;
    return sum(t, mul(t, dy, t.leaf(probe, false)));
  };
  T t;
  Var wv;
  const Var root = g(t, &wv);
  t.backward(root);
  const Eigen::MatrixXd grad = t.grad(wv);
  T t2;
  const Eigen::MatrixXd fd = fd_gradient([&] { return t2.scalar(g(t2, nullptr)); }, W);
  EXPECT_LE(relative_error(grad, fd), 1e-6);
}

TEST(Tape, ReuseAcrossClearGivesSameResult) {
  std::mt19937 rng(3);
  const Eigen::MatrixXd a = random_matrix(rng, 5, 5);
  T t;
  double first = 0;
  for (int rep = 0; rep < 3; ++rep) {
    t.clear();
    const Var v = t.leaf(a, true);
    const Var f = mean(t, square(t, tanh(t, matmul(t, v, v))));
    t.backward(f);
    if (rep == 0) first = t.grad(v).norm();
    EXPECT_DOUBLE_EQ(t.grad(v).norm(), first);
    EXPECT_EQ(t.size(), 5);
  }
}

}  // namespace
}  // namespace racer::ad
