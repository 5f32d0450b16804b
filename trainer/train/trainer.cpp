#include "train/trainer.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>

#include "common/timing.h"
#include "models/net_monotone.h"
#include "net/thread_tapes.h"
#include "train/init.h"
#include "train/rollout_loss.h"
#include "train/weight_vector.h"
#include "train/windows.h"

namespace racer {
namespace {

using Clock = std::chrono::steady_clock;

// Validation rows per net_loss call: the autodiff graph's memory grows with it (every layer's gates
// of every step), and 256 windows are still wide enough for full-rate matrix products.
constexpr std::size_t kEvalChunk = 256;

// flat += share * w in the flat order of weight_vector.h, without building the flat copy.
void add_flat(const NetWeights& w, double share, Eigen::VectorXd& flat) {
  Eigen::Index at = 0;
  auto add = [&](const auto& m) {
    flat.segment(at, m.size()) += share * m.reshaped();
    at += m.size();
  };
  for (const auto& layer : w.lstm) {
    add(layer.W_ih);
    add(layer.W_hh);
    add(layer.b);
  }
  add(w.seq_W);
  add(w.seq_b);
  add(w.phy_W);
  add(w.phy_b);
  add(w.merge_W);
  add(w.merge_b);
  add(w.out_W);
  add(w.out_b);
  if (at != flat.size()) throw std::logic_error("trainer: gradient does not fit the weight vector");
}

// Loss terms of the parts of one step live on the stack up to this many threads.
constexpr std::size_t kMaxParts = 16;

}  // namespace

const char* to_string(StopReason reason) {
  switch (reason) {
    case StopReason::kEarlyStopping: return "early stopping";
    case StopReason::kMaxEpochs: return "max epochs";
    case StopReason::kInterrupted: return "interrupted";
  }
  return "?";
}

std::vector<std::pair<std::size_t, std::size_t>> batch_bounds(std::size_t n, std::size_t batch) {
  if (batch == 0) throw std::invalid_argument("batch_bounds: batch must be >= 1");
  std::vector<std::pair<std::size_t, std::size_t>> b;
  for (std::size_t begin = 0; begin < n; begin += batch) b.emplace_back(begin, std::min(n, begin + batch));
  return b;
}

LossTerms scaled(const LossTerms& t, double f) {
  LossTerms r;
  r.total = t.total * f;
  r.mse = t.mse * f;
  r.mse_physics = t.mse_physics * f;
  r.rdc_v = t.rdc_v * f;
  r.rdc_s = t.rdc_s * f;
  r.rdc_r = t.rdc_r * f;
  r.rollout = t.rollout * f;
  r.equilibrium = t.equilibrium * f;
  return r;
}

LossTerms plus(const LossTerms& a, const LossTerms& b) {
  LossTerms r;
  r.total = a.total + b.total;
  r.mse = a.mse + b.mse;
  r.mse_physics = a.mse_physics + b.mse_physics;
  r.rdc_v = a.rdc_v + b.rdc_v;
  r.rdc_s = a.rdc_s + b.rdc_s;
  r.rdc_r = a.rdc_r + b.rdc_r;
  r.rollout = a.rollout + b.rollout;
  r.equilibrium = a.equilibrium + b.equilibrium;
  return r;
}

Trainer::Trainer(NetSpec spec, TrainConfig config, const NetBatch& train, const NetBatch& val)
    : spec_(spec), config_(config), train_(train), val_(val) {
  if (config_.batch < 1) throw std::invalid_argument("batch size must be >= 1");
  if (config_.max_epochs < 1) throw std::invalid_argument("max epochs must be >= 1");
  if (config_.patience < 1) throw std::invalid_argument("patience must be >= 1");
  if (config_.threads < 1) throw std::invalid_argument("threads must be >= 1");
  if (!(config_.adam.lr > 0)) throw std::invalid_argument("learning rate must be > 0");
  if (train_.target.size() == 0 || val_.target.size() == 0) {
    throw std::invalid_argument("the train and validation sets must not be empty");
  }
  streams_ = spec_.streaming && config_.stream.enabled();
  if (streams_ && config_.stream.starts < 1) throw std::invalid_argument("stream starts must be >= 1");
  pool_ = std::make_unique<WorkerPool>(config_.threads);
  shape_ = zero_weights(spec_);
  step_weights_ = shape_;
  part_grads_.assign(static_cast<std::size_t>(config_.threads), shape_);
  part_batches_.resize(static_cast<std::size_t>(config_.threads));
  if (spec_.monotone) {
    // The sign pattern in the flat order: mark each constrained entry with its sign, flatten once.
    NetWeights marks = shape_;
    for_each_monotone_entry(marks, [](double& x, int sign, const char*, Eigen::Index, Eigen::Index) { x = sign; });
    const Eigen::VectorXd flat = flatten(marks);
    for (Eigen::Index i = 0; i < flat.size(); ++i)
      if (flat(i) != 0) sign_constraints_.emplace_back(i, flat(i) > 0 ? 1 : -1);
  }
}

TrainState Trainer::initial_state() const {
  SeededRng rng(config_.seed);
  TrainState s;
  NetWeights init = init_weights(spec_, rng);
  if (spec_.monotone) sign_initial_weights(init);
  // racer-phys starts as exactly its calibrated physics: a zero merge layer (weights and bias)
  // makes every merge activation tanh(0) = 0 and the correction c = out_b = 0 for every input.
  // Not the output layer: out_W is sign-constrained (>= 0), and from zero the projection after
  // each step held every entry at 0 (the BMW i3 runs: out_W still all zero after 3 epochs, the
  // train loss never left the physics'). With out_W kept at its seed's positive draws, the merge
  // layer's gradient (dL/dc out_W_j times the branch activations) is not zero, its sequence half
  // is sign-free, and from the first step on the branches below learn through it.
  if (spec_.physics) {
    init.merge_W.setZero();
    init.merge_b.setZero();
    init.out_b.setZero();
  }
  s.params = flatten(init);
  s.epoch_rng = rng.state();
  s.adam.m = Eigen::VectorXd::Zero(s.params.size());
  s.adam.v = Eigen::VectorXd::Zero(s.params.size());
  return s;
}

NetWeights Trainer::weights(const Eigen::VectorXd& flat) const {
  NetWeights w = shape_;
  unflatten(flat, w);
  return w;
}

void Trainer::release_memory() {
  pool_->run([](int) {
    release_thread_tapes();
    release_rollout_tapes();
  });
}

NetWeights Trainer::best_weights(const TrainState& state) const {
  if (state.best_params.size() == 0) {
    throw std::runtime_error("training produced no finite validation loss, so there are no best weights");
  }
  return weights(state.best_params);
}

LossTerms Trainer::evaluate(const NetWeights& w, const NetBatch& batch) {
  const auto n = static_cast<std::size_t>(batch.target.size());
  const std::size_t chunks = (n + kEvalChunk - 1) / kEvalChunk;
  // At least one chunk per thread, so a validation set smaller than kEvalChunk still uses them all.
  const std::size_t parts = std::max<std::size_t>(chunks, static_cast<std::size_t>(pool_->threads()));
  std::vector<LossTerms> sums(parts);
  const auto threads = static_cast<std::size_t>(pool_->threads());
  pool_->run([&](int part) {
    for (std::size_t c = static_cast<std::size_t>(part); c < parts; c += threads) {
      const std::size_t lo = n * c / parts, hi = n * (c + 1) / parts;
      if (hi == lo) continue;
      NetBatch sub;
      const auto len = static_cast<Eigen::Index>(hi - lo);
      const auto at = static_cast<Eigen::Index>(lo);
      sub.seq = batch.seq.middleRows(at, len);
      sub.phy = batch.phy.middleRows(at, len);
      sub.target = batch.target.segment(at, len);
      if (batch.target_physics.size() > 0) sub.target_physics = batch.target_physics.segment(at, len);
      sums[c] = scaled(net_loss(spec_, w, sub, config_.loss, nullptr), static_cast<double>(hi - lo));
    }
  });
  LossTerms total;
  for (const auto& s : sums) total = plus(total, s);  // in chunk order: deterministic
  return scaled(total, 1.0 / static_cast<double>(n));
}

LossTerms Trainer::train_step(TrainState& state, const std::vector<std::size_t>& order, std::size_t begin,
                              std::size_t end, Adam& adam) {
  unflatten(state.params, step_weights_);
  const std::size_t rows = end - begin;
  const std::size_t parts = std::min(rows, static_cast<std::size_t>(pool_->threads()));
  std::array<LossTerms, kMaxParts> terms_buf{};
  std::vector<LossTerms> terms_heap;
  LossTerms* terms = terms_buf.data();
  if (parts > kMaxParts) {
    terms_heap.resize(parts);
    terms = terms_heap.data();
  }
  Eigen::VectorXd& grad = step_grad_;
  grad.setZero(state.params.size());
  LossTerms batch_terms;
  // A streaming network's data term comes from its streams; its windows then carry only the RDC
  // penalties, when there are any (the window network on the batch is the stream's warm-up).
  const bool windows = !streams_ || config_.loss.kind == LossKind::kRacer;
  if (windows) {
    // Each part runs on its own thread with its own thread_local tape (net/thread_tapes.cpp) and its own
    // batch and gradient buffers, reused across steps so a step allocates nothing.
    pool_->run([&](int p) {
      const auto part = static_cast<std::size_t>(p);
      if (part >= parts) return;
      const std::size_t lo = begin + rows * part / parts, hi = begin + rows * (part + 1) / parts;
      gather_rows_into(train_, std::span<const std::size_t>(order.data() + lo, hi - lo), part_batches_[part]);
      terms[part] = net_loss(spec_, step_weights_, part_batches_[part], config_.loss, &part_grads_[part]);
    });
    // Every loss term is a mean over the batch, so the whole batch's mean gradient is the parts'
    // gradients weighted by their share of the rows.
    for (std::size_t part = 0; part < parts; ++part) {
      const std::size_t lo = rows * part / parts, hi = rows * (part + 1) / parts;
      const double share = static_cast<double>(hi - lo) / static_cast<double>(rows);
      add_flat(part_grads_[part], share, grad);
      batch_terms = plus(batch_terms, scaled(terms[part], share));
    }
  }
  if (streams_) add_stream_step(state, batch_terms, grad);
  if (rollout_set_ != nullptr && config_.rollout.enabled()) add_rollout_step(state, batch_terms, grad);
  if (!std::isfinite(batch_terms.total) || !grad.allFinite()) {
    throw std::runtime_error("training diverged: the loss or its gradient is not finite in epoch " +
                             std::to_string(state.epochs_done + 1) + " (try a lower --lr)");
  }
  adam.step(state.params, grad);
  // Projected Adam: back onto the monotone sign pattern after every step, so every set of weights
  // the run can keep (best epoch, checkpoint) is rational by construction.
  for (const auto& [i, sign] : sign_constraints_) {
    double& x = state.params(i);
    x = sign > 0 ? std::max(x, 0.0) : std::min(x, 0.0);
  }
  return batch_terms;
}

void Trainer::add_rollout_step(const TrainState& state, LossTerms& batch_terms, Eigen::VectorXd& grad) {
  const RolloutConfig& rc = config_.rollout;
  const int epoch = state.epochs_done + 1;
  const int K = rc.steps_for_epoch(epoch);
  const int h = spec_.history_length();
  const std::vector<std::size_t> starts =
      draw_rollout_starts(*rollout_set_, h, K, rc.starts_for(K), config_.seed, epoch, state.batches_done);
  if (starts.empty()) return;  // the train split is shorter than the window plus K steps
  const std::size_t n = starts.size();
  const std::size_t parts = std::min(n, static_cast<std::size_t>(pool_->threads()));
  if (rollout_grads_.size() < parts) rollout_grads_.resize(parts, shape_);
  std::vector<RolloutTerms> terms(parts);
  pool_->run([&](int p) {
    const auto part = static_cast<std::size_t>(p);
    if (part >= parts) return;
    const std::size_t lo = n * part / parts, hi = n * (part + 1) / parts;
    terms[part] = rollout_loss(spec_, step_weights_, *rollout_set_, std::span(starts).subspan(lo, hi - lo), K,
                               config_.loss.precision, &rollout_grads_[part]);
  });
  double mse = 0;
  for (std::size_t part = 0; part < parts; ++part) {
    const std::size_t lo = n * part / parts, hi = n * (part + 1) / parts;
    const double share = static_cast<double>(hi - lo) / static_cast<double>(n);
    add_flat(rollout_grads_[part], rc.weight * share, grad);
    mse += share * terms[part].spacing_mse;
  }
  batch_terms.rollout = mse;
  batch_terms.total += rc.weight * mse;
}

void Trainer::add_stream_step(const TrainState& state, LossTerms& batch_terms, Eigen::VectorXd& grad) {
  if (rollout_set_ == nullptr) throw std::logic_error("stream training needs set_rollout_data()");
  const StreamConfig& sc = config_.stream;
  const int epoch = state.epochs_done + 1;
  // A stream needs seq_len warm-up rows before its start: the same room as a rollout's window.
  const std::vector<std::size_t> starts = draw_rollout_starts(*rollout_set_, spec_.history_length(), sc.steps - 1,
                                                              sc.starts, config_.seed, epoch, state.batches_done, kStreamSalt);
  if (starts.empty()) throw std::runtime_error("the train rows are too few for a stream of " + std::to_string(sc.steps) + " rows");
  const std::size_t n = starts.size();
  const std::size_t parts = std::min(n, static_cast<std::size_t>(pool_->threads()));
  if (rollout_grads_.size() < parts) rollout_grads_.resize(parts, shape_);
  std::vector<StreamTerms> terms(parts);
  pool_->run([&](int p) {
    const auto part = static_cast<std::size_t>(p);
    if (part >= parts) return;
    const std::size_t lo = n * part / parts, hi = n * (part + 1) / parts;
    terms[part] = stream_loss(spec_, step_weights_, *rollout_set_, std::span(starts).subspan(lo, hi - lo), sc.steps,
                              config_.loss.precision, &rollout_grads_[part]);
  });
  // Each part's MSE is a mean over its scored rows: weight the parts by their rows.
  std::size_t rows = 0;
  for (const auto& t : terms) rows += t.rows;
  double mse = 0;
  for (std::size_t part = 0; part < parts; ++part) {
    const double share = static_cast<double>(terms[part].rows) / static_cast<double>(rows);
    add_flat(rollout_grads_[part], share, grad);
    mse += share * terms[part].mse;
  }
  // On top of the window part's total, if any (with loss.mse_weight 0 only its penalties); the
  // data MSE reported is the streams'.
  batch_terms.total += mse;
  batch_terms.mse = mse;
}

LossTerms Trainer::validation_loss(const NetWeights& w) {
  if (!streams_) return evaluate(w, val_);
  if (validation_rows_ == nullptr) throw std::logic_error("stream training needs set_validation_rows()");
  const auto L = static_cast<std::size_t>(spec_.seq_len);
  // One stream through each stretch (file) long enough for the warm-up and a row; the MSE over
  // the rows of all of them together.
  if (validation_rows_->a.size() != validation_rows_->size()) {
    throw std::invalid_argument("stream training: the validation rows have no acceleration targets");
  }
  double sum = 0;
  std::size_t rows = 0;
  for (const auto& [begin, end] : validation_rows_->stretches()) {
    if (end - begin <= L) continue;
    const std::size_t start = begin + L;
    const auto a = validation_rows_->a.begin();
    if (std::none_of(a + static_cast<std::ptrdiff_t>(start), a + static_cast<std::ptrdiff_t>(end),
                     [](double x) { return std::isfinite(x); })) {
      continue;  // no target in it (a stretch shorter than the target interval)
    }
    const StreamTerms st = stream_loss(spec_, w, *validation_rows_, std::span(&start, 1), static_cast<int>(end - start),
                                       config_.loss.precision, nullptr);
    sum += st.mse * static_cast<double>(st.rows);
    rows += st.rows;
  }
  if (rows == 0) throw std::runtime_error("the validation rows are too few for one stream");
  LossTerms terms;
  terms.mse = terms.total = sum / static_cast<double>(rows);
  return terms;
}

StopReason Trainer::run(TrainState& state, const std::function<bool()>& should_stop, const EpochCallback& on_epoch) {
  const auto n_params = static_cast<Eigen::Index>(weight_count(shape_));
  if (state.params.size() != n_params) throw std::invalid_argument("training state does not fit the network");
  Adam adam(config_.adam, n_params);
  adam.set_state(state.adam);
  const auto n = static_cast<std::size_t>(train_.target.size());
  const auto bounds = batch_bounds(n, static_cast<std::size_t>(config_.batch));
  const std::size_t n_batches = bounds.size();
  if (state.batches_done > n_batches) throw std::invalid_argument("training state is past the end of its epoch");
  auto interrupted = [&] {
    state.adam = adam.state();
    return StopReason::kInterrupted;
  };
  if (state.finished) {
    return state.wait >= config_.patience ? StopReason::kEarlyStopping : StopReason::kMaxEpochs;
  }
  // The selection score of weights (lower is better): select_score, NaN counting as +inf, or the
  // validation loss. Fills rec.val and rec.score.
  auto score_of = [&](const Eigen::VectorXd& params, EpochRecord& rec) {
    rec.val = validation_loss(weights(params));
    if (!config_.select_score) return rec.val.total;
    rec.score = config_.select_score(weights(params));
    return std::isnan(rec.score) ? std::numeric_limits<double>::infinity() : rec.score;
  };
  if (config_.select_initial && !state.initial && state.epochs_done == 0 && state.batches_done == 0) {
    const auto t0 = Clock::now();
    EpochRecord rec;  // epoch 0: the untrained weights
    const double score = score_of(state.params, rec);
    rec.seconds = seconds_since(t0);
    state.initial = rec;
    if (score < state.best_val) {
      state.best_val = score;
      state.best_epoch = 0;
      state.best_params = state.params;
      state.wait = 0;
    }
  }
  while (state.epochs_done < config_.max_epochs) {
    const auto t0 = Clock::now();
    SeededRng rng;
    rng.set_state(state.epoch_rng);
    const std::vector<std::size_t> order = random_permutation(n, rng);
    for (std::size_t b = state.batches_done; b < n_batches; ++b) {
      const auto [begin, end] = bounds[b];
      const LossTerms t = train_step(state, order, begin, end, adam);
      state.partial_sum = plus(state.partial_sum, scaled(t, static_cast<double>(end - begin)));
      state.batches_done = b + 1;
      if (b + 1 < n_batches && should_stop && should_stop()) {
        state.partial_seconds += seconds_since(t0);
        return interrupted();
      }
    }
    EpochRecord rec;
    rec.epoch = state.epochs_done + 1;
    rec.train = scaled(state.partial_sum, 1.0 / static_cast<double>(n));
    const double score = score_of(state.params, rec);
    rec.seconds = state.partial_seconds + seconds_since(t0);  // the score is part of the epoch's cost
    state.epochs_done += 1;
    state.batches_done = 0;
    state.partial_sum = LossTerms{};
    state.partial_seconds = 0;
    state.epoch_rng = rng.state();
    // Strictly better only, as the reference: ties keep the earlier (already restored) weights.
    if (score < state.best_val) {
      state.best_val = score;
      state.best_epoch = rec.epoch;
      state.best_params = state.params;
      state.wait = 0;
    } else {
      state.wait += 1;
    }
    state.history.push_back(rec);
    state.adam = adam.state();
    const bool early = state.wait >= config_.patience;
    if (early || state.epochs_done >= config_.max_epochs) state.finished = true;
    if (on_epoch) on_epoch(rec, state);
    if (early) return StopReason::kEarlyStopping;
    if (state.epochs_done < config_.max_epochs && should_stop && should_stop()) return interrupted();
  }
  state.finished = true;
  state.adam = adam.state();
  return StopReason::kMaxEpochs;
}

}  // namespace racer
