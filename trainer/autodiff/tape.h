#pragma once
// Reverse-mode automatic differentiation over batched Eigen matrices (see docs/autodiff.md).
//
// A Tape records every operation of one evaluation as a Node (its op code, inputs and value).
// backward() walks the nodes in reverse and applies each op's backward rule (ops.cpp: forward and
// backward of every op side by side). Second derivatives need no special machinery: the network
// code records forward-mode tangents as ordinary ops on the same tape, so the one reverse pass
// differentiates the derivatives too ("forward-over-reverse").
//
// Speed: a training step records the same graph with the same shapes every time. clear() keeps
// every node and its matrices, so the next evaluation reuses them in place and the hot path does
// no heap allocation once warmed up. A Tape is not thread-safe; use one per thread.
#include <deque>
#include <vector>

#include <Eigen/Core>

namespace racer::ad {

// Handle to a node of a Tape. Default-constructed handles are "absent" (e.g. a zero tangent).
struct Var {
  int id = -1;
  bool valid() const { return id >= 0; }
};

enum class OpCode {
  kLeaf,
  kMatMul,
  kAdd,
  kSub,
  kMul,
  kAffine,    // s0 * A + s1
  kLinComb,   // s0 * A + s1 * B
  kAddBias,   // A + b 1^T (b a column, broadcast over columns)
  kTanh,
  kSigmoid,
  kRelu,
  kSquare,
  kReciprocal,  // 1 / A
  kSqrt,        // sqrt(A)
  kSliceRows,
  kSliceCols,
  kConcatRows,
  kConcatCols,  // n-ary
  kTileCols,    // [A A ... A], k copies
  kSum,         // 1 x 1
  kMean,        // 1 x 1
  kLstmCell,    // fused: z (4H x B), c_prev (H x B, optional) -> [h; c] (2H x B)
  kLstmLayer,   // fused: a whole layer over `steps` steps from zero state -> [H_all; C_all]
};

template <class S>
class Tape {
 public:
  using Scalar = S;
  using Mat = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic>;

  struct Node {
    OpCode op = OpCode::kLeaf;
    std::vector<int> in;  // input node ids (capacity kept across clear())
    int i0 = 0, i1 = 0;   // integer attributes (slice offsets and sizes, tile count)
    S s0 = 0, s1 = 0;     // scalar attributes (affine / linear combination coefficients)
    bool requires_grad = false;
    bool grad_set = false;  // grad holds a value (otherwise it is zero and not yet written)
    Mat value;
    Mat grad;
    Mat aux;   // op-private forward state needed by backward (the fused LSTM ops' gates)
    Mat aux2;  // op-private workspace (the fused LSTM layer's pre-activations / their gradient)
  };

  // Forget the recorded graph but keep every node's storage for the next evaluation.
  void clear() { size_ = 0; }
  // Forget the graph and free its storage too (after the last evaluation of a phase).
  void release() {
    nodes_ = std::deque<Node>();
    size_ = 0;
  }
  int size() const { return size_; }

  // A leaf: an input (requires_grad false) or a parameter (requires_grad true).
  template <class Derived>
  Var leaf(const Eigen::MatrixBase<Derived>& value, bool requires_grad) {
    const int id = new_node(OpCode::kLeaf, {});
    Node& n = nodes_[static_cast<std::size_t>(id)];
    n.value = value.template cast<S>();
    n.requires_grad = requires_grad;
    return Var{id};
  }
  // A leaf whose value the caller fills in place (avoids a temporary for assembled inputs).
  Mat& leaf_in_place(int rows, int cols, bool requires_grad, Var* out) {
    const int id = new_node(OpCode::kLeaf, {});
    Node& n = nodes_[static_cast<std::size_t>(id)];
    n.value.resize(rows, cols);
    n.requires_grad = requires_grad;
    *out = Var{id};
    return n.value;
  }

  const Mat& value(Var v) const { return node(v).value; }
  S scalar(Var v) const { return node(v).value(0, 0); }
  // d root / d v after backward(); a zero matrix of v's shape when no gradient reached v.
  const Mat& grad(Var v);
  bool requires_grad(Var v) const { return node(v).requires_grad; }

  // Reverse pass from a 1 x 1 root: d root / d every node that requires grad.
  void backward(Var root);

  // Used by the op implementations (ops.cpp).
  int new_node(OpCode op, std::initializer_list<int> inputs);
  int new_node_n(OpCode op, const std::vector<Var>& inputs);
  Node& node(Var v) { return nodes_[static_cast<std::size_t>(v.id)]; }
  const Node& node(Var v) const { return nodes_[static_cast<std::size_t>(v.id)]; }
  Node& node(int id) { return nodes_[static_cast<std::size_t>(id)]; }
  // The gradient buffer of node id, zeroed on first use in this backward pass (for ops that
  // accumulate into a block of it).
  Mat& grad_for_block(int id);

 private:
  std::deque<Node> nodes_;  // deque: node references stay valid while the graph grows
  int size_ = 0;
};

extern template class Tape<float>;
extern template class Tape<double>;

}  // namespace racer::ad
