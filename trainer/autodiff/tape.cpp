#include "autodiff/tape.h"

#include <stdexcept>
#include <string>

namespace racer::ad {

namespace detail {
// Defined in ops.cpp next to the op rules: applies node id's backward rule.
template <class S>
void backward_op(Tape<S>& t, int id);
}  // namespace detail

template <class S>
int Tape<S>::new_node(OpCode op, std::initializer_list<int> inputs) {
  if (static_cast<std::size_t>(size_) == nodes_.size()) nodes_.emplace_back();
  const int id = size_++;
  Node& n = nodes_[static_cast<std::size_t>(id)];
  n.op = op;
  n.in.assign(inputs.begin(), inputs.end());
  n.i0 = n.i1 = 0;
  n.s0 = n.s1 = 0;
  n.grad_set = false;
  n.requires_grad = false;
  for (int i : n.in) {
    if (i < 0 || i >= id) throw std::invalid_argument("autodiff: input node " + std::to_string(i) + " is not on the tape");
    n.requires_grad = n.requires_grad || nodes_[static_cast<std::size_t>(i)].requires_grad;
  }
  return id;
}

template <class S>
int Tape<S>::new_node_n(OpCode op, const std::vector<Var>& inputs) {
  const int id = new_node(op, {});
  Node& n = nodes_[static_cast<std::size_t>(id)];
  for (const Var& v : inputs) {
    if (v.id < 0 || v.id >= id) throw std::invalid_argument("autodiff: input node is not on the tape");
    n.in.push_back(v.id);
    n.requires_grad = n.requires_grad || nodes_[static_cast<std::size_t>(v.id)].requires_grad;
  }
  return id;
}

template <class S>
typename Tape<S>::Mat& Tape<S>::grad_for_block(int id) {
  Node& n = node(id);
  if (!n.grad_set) {
    n.grad.setZero(n.value.rows(), n.value.cols());
    n.grad_set = true;
  }
  return n.grad;
}

template <class S>
const typename Tape<S>::Mat& Tape<S>::grad(Var v) {
  if (!v.valid() || v.id >= size_) throw std::invalid_argument("autodiff: grad of a node not on the tape");
  return grad_for_block(v.id);
}

template <class S>
void Tape<S>::backward(Var root) {
  if (!root.valid() || root.id >= size_) throw std::invalid_argument("autodiff: backward from a node not on the tape");
  const Node& r = node(root);
  if (r.value.rows() != 1 || r.value.cols() != 1)
    throw std::invalid_argument("autodiff: backward needs a 1 x 1 root, got " + std::to_string(r.value.rows()) + " x " +
                                std::to_string(r.value.cols()));
  for (int i = 0; i < size_; ++i) nodes_[static_cast<std::size_t>(i)].grad_set = false;
  Node& rn = node(root);
  rn.grad.setOnes(1, 1);
  rn.grad_set = true;
  for (int id = root.id; id >= 0; --id) {
    const Node& n = node(id);
    // Nodes no gradient reached (e.g. tangents of a loss that does not use them) cost nothing.
    if (!n.grad_set || !n.requires_grad || n.op == OpCode::kLeaf) continue;
    detail::backward_op(*this, id);
  }
}

template class Tape<float>;
template class Tape<double>;

}  // namespace racer::ad
