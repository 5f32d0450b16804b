#include "certify/branch_and_bound.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <queue>

#include "certify/counterexample_search.h"
#include "common/timing.h"

namespace racer {
namespace {

using Clock = std::chrono::steady_clock;

struct Node {
  StateBox box;
  std::array<double, 6> excess{};   // > 0: the constraint may fail somewhere in the box
  std::array<double, 6> certain{};  // > 0: it fails everywhere in the box
  unsigned open = 0;                // problems still undecided in this box (bit p)
  double priority = 0;
};

class BranchAndBound {
 public:
  BranchAndBound(const NetModel& net, const CertifyOptions& o, std::vector<ProblemState>& problems,
                 Clock::time_point t0, NetBounder& bounder)
      : net_(net), o_(o), p_(problems), t0_(t0), bounder_(bounder) {
    for (std::size_t k = 0; k < 3; ++k) width_[k] = o.box.hi[k] - o.box.lo[k];
  }

  std::size_t run() {
    const unsigned all = (1u << p_.size()) - 1;
    Node root = evaluate(o_.box);
    classify(root, all);
    push_or_finish(std::move(root));
    const Clock::time_point deadline = t0_ + std::chrono::duration_cast<Clock::duration>(
                                                  std::chrono::duration<double>(o_.budget_s));
    double next_report = 0;
    while (!queue_.empty() && boxes_ < o_.max_boxes && Clock::now() < deadline) {
      Node n = queue_.top();
      queue_.pop();
      for (std::size_t p = 0; p < p_.size(); ++p)
        if (n.open & (1u << p)) close_open(p);
      if ((n.open & active()) == 0) {
        finish_leaf(n);
        continue;
      }
      // Split the widest coordinate relative to the original box.
      std::size_t dim = 0;
      double best = -1;
      for (std::size_t k = 0; k < 3; ++k) {
        if (width_[k] <= 0) continue;
        const double rel = (n.box.hi[k] - n.box.lo[k]) / width_[k];
        if (rel > best) {
          best = rel;
          dim = k;
        }
      }
      const double mid = 0.5 * (n.box.lo[dim] + n.box.hi[dim]);
      if (best <= 0 || !(mid > n.box.lo[dim] && mid < n.box.hi[dim])) {
        finish_leaf(n);  // cannot be split further in double precision
        continue;
      }
      StateBox halves[2] = {n.box, n.box};
      halves[0].hi[dim] = mid;
      halves[1].lo[dim] = mid;
      for (const StateBox& h : halves) {
        if (boxes_ >= o_.max_boxes) {
          // Out of boxes mid-split: the unsplit parent remains the leaf for its open problems.
          Node rest = n;
          rest.box = h;
          finish_leaf(rest);
          continue;
        }
        Node child = evaluate(h);
        classify(child, n.open);
        push_or_finish(std::move(child));
      }
      if (o_.progress && seconds_since(t0_) >= next_report) {
        next_report = seconds_since(t0_) + 0.25;
        CertifyProgress pr;
        pr.boxes = boxes_;
        pr.open = queue_.size();
        pr.seconds = seconds_since(t0_);
        for (const auto& ps : p_) pr.open_constraints += (!ps.refuted && ps.open_nodes > 0) ? 1 : 0;
        o_.progress(pr);
      }
    }
    while (!queue_.empty()) {
      Node n = queue_.top();
      queue_.pop();
      for (std::size_t p = 0; p < p_.size(); ++p)
        if (n.open & (1u << p)) close_open(p);
      finish_leaf(n);
    }
    return boxes_;
  }

 private:
  struct ByPriority {
    bool operator()(const Node& a, const Node& b) const { return a.priority < b.priority; }
  };

  unsigned active() const {
    unsigned m = 0;
    for (std::size_t p = 0; p < p_.size(); ++p)
      if (!p_[p].refuted) m |= 1u << p;
    return m;
  }

  double volume(const StateBox& b) const {
    double v = 1;
    for (std::size_t k = 0; k < 3; ++k)
      if (width_[k] > 0) v *= (b.hi[k] - b.lo[k]) / width_[k];
    return v;
  }

  Node evaluate(const StateBox& b) {
    ++boxes_;
    Node n;
    n.box = b;
    const NetDerivativeBounds nb = bounder_.bounds(b);
    for (std::size_t p = 0; p < p_.size(); ++p) {
      const iv::Interval d = nb.d[static_cast<std::size_t>(p_[p].derivative)][static_cast<std::size_t>(p_[p].direction)];
      // NaN bounds (cannot happen for a validated net) would count as undecided, never as proved.
      n.excess[p] = p_[p].direction == 0 ? d.hi : -d.lo;
      n.certain[p] = p_[p].direction == 0 ? d.lo : -d.hi;
      if (std::isnan(n.excess[p])) n.excess[p] = std::numeric_limits<double>::infinity();
    }
    return n;
  }

  // Decides the problems in `mask` for this box where its bounds decide them.
  void classify(Node& n, unsigned mask) {
    for (std::size_t p = 0; p < p_.size(); ++p) {
      if (!(mask & (1u << p))) continue;
      ProblemState& ps = p_[p];
      ++ps.boxes;
      // Decided here unless other boxes are still open for it (then close_open sets the time).
      if (!ps.refuted && ps.open_nodes == 0) ps.seconds = seconds_since(t0_);
      if (n.excess[p] <= 0) {
        ps.proved_volume += volume(n.box);
        ps.proved_worst = std::max(ps.proved_worst, n.excess[p]);
        ps.box_worst = std::max(ps.box_worst, n.excess[p]);
      } else if (n.certain[p] > 0) {
        ps.box_worst = std::max(ps.box_worst, n.excess[p]);
        ps.unresolved = true;
        if (!ps.refuted) refute_from_box(ps, n.box);
      } else {
        n.open |= 1u << p;
      }
    }
  }

  // Every state of the box violates under every history of the claim: the centre with a
  // stationary history (admissible for both claims) is a counterexample; the autodiff confirms it.
  void refute_from_box(ProblemState& ps, const StateBox& b) {
    CfState c;
    c.s = 0.5 * (b.lo[0] + b.hi[0]);
    c.v = 0.5 * (b.lo[1] + b.hi[1]);
    c.vl = c.v + 0.5 * (b.lo[2] + b.hi[2]);
    std::vector<CfState> window(static_cast<std::size_t>(net_.history_length()), c);
    const Eigen::MatrixXd d = window_derivatives(net_.spec(), net_.weights(), window, ps.derivative);
    const double exact = d(0, ps.direction);
    if (violation(ps.direction, exact) > kViolationTol) {
      // Refuted only when the finite difference of the runtime model confirms the autodiff too.
      Counterexample ce = make_counterexample(net_, window, ps.direction, ps.derivative, exact);
      if (!ce.fd_agrees) return;
      ps.refuted = true;
      ps.seconds = seconds_since(t0_);
      ps.ce = std::move(ce);
    }
  }

  void push_or_finish(Node n) {
    if ((n.open & active()) == 0) {
      finish_leaf(n);
      return;
    }
    n.priority = -std::numeric_limits<double>::infinity();
    for (std::size_t p = 0; p < p_.size(); ++p)
      if ((n.open & active()) & (1u << p)) {
        n.priority = std::max(n.priority, n.excess[p]);
        ++p_[p].open_nodes;
      }
    queue_.push(std::move(n));
  }

  // A problem's queued box left the queue; when none is left it is decided.
  void close_open(std::size_t p) {
    ProblemState& ps = p_[p];
    if (ps.refuted || ps.open_nodes == 0) return;
    // The last time this reaches 0 is when the problem was decided (no child reopens it after).
    if (--ps.open_nodes == 0) ps.seconds = seconds_since(t0_);
  }

  // The box stays a leaf for its open problems: they remain undecided there.
  void finish_leaf(const Node& n) {
    for (std::size_t p = 0; p < p_.size(); ++p)
      if (n.open & (1u << p)) {
        p_[p].unresolved = true;
        p_[p].box_worst = std::max(p_[p].box_worst, n.excess[p]);
      }
  }

  const NetModel& net_;
  const CertifyOptions& o_;
  std::vector<ProblemState>& p_;
  Clock::time_point t0_;
  NetBounder& bounder_;
  std::array<double, 3> width_{};
  std::size_t boxes_ = 0;
  std::priority_queue<Node, std::vector<Node>, ByPriority> queue_;
};

}  // namespace

std::size_t branch_and_bound(const NetModel& net, const CertifyOptions& o, std::vector<ProblemState>& problems,
                             Clock::time_point t0, NetBounder& bounder) {
  BranchAndBound bb(net, o, problems, t0, bounder);
  return bb.run();
}

}  // namespace racer
