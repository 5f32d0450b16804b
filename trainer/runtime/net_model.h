#pragma once
// Inference-only evaluation of the learned network (NN, PINN, RACER, ...; architecture and weight
// layout in models/net_spec.h). No autodiff: batched over vehicles, for the offline evaluator and
// the SUMO controller. The differentiable version on the tape (net/net_eval.*) computes the same
// function; the two are cross-checked, so every formula here follows net_spec.h literally.
//
// Two precisions. kFloat (the default, what model files load as) runs the fp32 kernels of
// runtime/net_kernels.h with the weights packed once at construction: what makes a batched call
// for a thousand SUMO vehicles cheap. kDouble is the plain-Eigen reference the tests hold both the
// trainer and the fp32 path to (fp32 agrees with it within 1e-5 m/s^2 per call, tested).
//
// Thread safety: const member functions may be called concurrently from any number of threads, on
// the same object or on different ones. The forward pass keeps its scratch buffers thread_local
// (one set per thread, reused across calls), so steady-state calls do not allocate. With
// set_threads(T > 1) a call large enough to pay for it splits its vehicle blocks over a pool of T
// threads (common/worker_pool.h); a call made while another holds the pool runs on its own thread.
#include <functional>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "common/json_fields.h"
#include "common/worker_pool.h"
#include "models/car_following_model.h"
#include "models/net_spec.h"

namespace racer {

// kFloatApproxTanh: the fp32 kernels with Eigen's approximate tanh in the dense layers instead of
// the monotone one (runtime/monotone_tanh.h). Its rounding breaks monotonicity, so it exists only
// to show that (certify's fp32 check refutes a sign it breaks; bench_runtime prices the two).
enum class NetPrecision { kFloat, kDouble, kFloatApproxTanh };

class NetModel final : public CarFollowingModel {
 public:
  // The kinds a network can be saved as; the kind records how it was trained (the architecture is
  // the same). "racer-past" is the past-only-window RACER variant and requires
  // spec.seq_sees_current == false; "racer-m" is past-only and monotone (models/net_monotone.h);
  // "racer-mi" is monotone with a change-reading LSTM (spec.seq_increments, see net_spec.h);
  // "racer-s" is racer-m's network with its LSTM state carried from step to step (spec.streaming);
  // "racer-phys" is racer-m's network as a bounded, fading correction of a calibrated OVRV
  // (spec.physics, models/physics_head.h).
  static const std::vector<std::string>& kinds();  // {"nn", ..., "racer-mi", "racer-s", "racer-phys"}

  // Validates the kind, the spec's sizes and every weight's shape (finite values, std > 0); throws
  // InputError naming the offending field on any mismatch.
  NetModel(std::string kind, NetSpec spec, NetWeights weights, NetPrecision precision = NetPrecision::kFloat);

  std::string kind() const override { return kind_; }
  bool learned() const override { return true; }
  int history_length() const override { return spec_.history_length(); }

  // history: exactly history_length() states, oldest first (std::invalid_argument otherwise).
  // Never throws on values: a NaN input gives a NaN output; an infinite one saturates the
  // activations and may give a finite output, so callers must check their inputs themselves.
  // Each vehicle's result depends only on its own window, bit for bit.
  double acceleration(std::span<const CfState> history) const override;

  // One batched pass for out.size() vehicles; histories holds out.size() consecutive windows of
  // history_length() states (std::invalid_argument if the sizes disagree).
  void acceleration_batch(std::span<const CfState> histories, std::span<double> out) const override;

  // Streaming kinds (spec.streaming) only; see CarFollowingModel. A vehicle's state is, per LSTM
  // layer, h then c (hidden doubles each), then the merge doubles of the head's state part q
  // computed from the last layer's h: recurrent_size() = 2 x layers x hidden + merge.
  std::size_t recurrent_size() const override;
  void start_states(std::span<const CfState> windows, std::span<double* const> states) const override;
  void step_accelerations(std::span<const CfState> current, std::span<const double* const> states,
                          std::span<double> out) const override;
  void advance_states(std::span<const CfState> current, std::span<double* const> states) const override;

  void set_threads(int threads) override;  // >= 1
  int threads() const { return runner_.threads(); }
  NetPrecision precision() const { return precision_; }

  // {"spec": {layers, hidden, seq_len, dense, merge, seq_sees_current, normalisation: {...}},
  //  "weights": {lstm: [{W_ih, W_hh, b}...], seq_W, seq_b, phy_W, phy_b, merge_W, merge_b, out_W,
  //              out_b}}; every matrix (vectors too) is {"rows", "cols", "data": row-major}.
  nlohmann::json params_json() const override;
  std::unique_ptr<CarFollowingModel> clone() const override;

  const NetSpec& spec() const { return spec_; }
  const NetWeights& weights() const { return weights_; }

  // The multiply-adds of one vehicle's evaluation (the matrix products, padding not counted): of a
  // whole window (acceleration_batch), of one streaming step's acceleration and of its advance.
  // What bench_runtime counts as 2 flops each.
  struct MultiplyAdds {
    double window = 0, step = 0, advance = 0;
  };
  MultiplyAdds multiply_adds() const;

  // Builds a model of `kind` from a file's "params" object, validating every field; errors name the
  // file and the field path (e.g. "params.weights.lstm[1].W_hh: expected 256x64, got 256x63").
  // The model file's factory signature does not carry the kind, hence factory() below.
  static std::unique_ptr<CarFollowingModel> from_json(const std::string& kind, const nlohmann::json& params,
                                                      const JsonFields& f);
  // A model-file factory (runtime/model_file.h ModelFactory) that builds NetModels of `kind`.
  static std::function<std::unique_ptr<CarFollowingModel>(const nlohmann::json&, const JsonFields&)> factory(
      std::string kind);

 private:
  // Splits a call's vehicle blocks over a lazily started worker pool. Copies share no pool (a copy
  // starts its own with the same thread count), so the model stays copyable.
  class BlockRunner {
   public:
    BlockRunner() = default;
    BlockRunner(const BlockRunner& other) : threads_(other.threads_) {}
    BlockRunner& operator=(const BlockRunner& other);
    void set_threads(int threads);
    int threads() const { return threads_; }
    // Calls job(first, count) over [0, total) in blocks of `block` vehicles; on the pool when
    // threads > 1, there is more than one block and the call's work (multiply-adds) pays for it.
    void run(std::size_t total, std::size_t block, double work,
             const std::function<void(std::size_t, std::size_t)>& job) const;

   private:
    int threads_ = 1;
    mutable std::mutex mutex_;
    mutable std::unique_ptr<WorkerPool> pool_;
  };
  struct FloatNet;  // the packed fp32 weights (net_model.cpp)

  template <class Job>
  void for_blocks(std::size_t total, double work_per_vehicle, const Job& job) const;
  void check_streaming(const char* call) const;

  std::string kind_;
  NetSpec spec_;
  NetWeights weights_;
  NetPrecision precision_;
  // kDouble only, derived once from weights_ so that each LSTM step is one product:
  // [W_ih W_hh] * [x; h_prev]. The cell-candidate (g) rows are scaled by 2 (exact), see net_model.cpp.
  std::vector<Eigen::MatrixXd> lstm_w_cat_;
  std::vector<Eigen::VectorXd> lstm_b_;
  std::shared_ptr<const FloatNet> float_;  // the fp32 precisions only; immutable, so copies may share it
  BlockRunner runner_;
};

// The size limits a loaded file must respect (ranges are inclusive). They bound memory and time
// before anything is allocated, so a hostile file cannot exhaust either.
struct NetLimits {
  static constexpr int kMaxLayers = 16;
  static constexpr int kMaxHidden = 1024;
  static constexpr int kMaxSeqLen = 1000;
  static constexpr int kMaxDense = 4096;  // dense and merge
};

// Spec and weights <-> the "params" JSON object (used by NetModel; exposed so the trainer's
// checkpoints store networks in exactly the same form).
nlohmann::json net_params_to_json(const NetSpec& spec, const NetWeights& weights);
// spec.physics as the file stores it ({"law": "ovrv", k1, k2, eta, tau, bound, envelope, ramp}).
nlohmann::json physics_head_to_json(const PhysicsHead& head);
NetSpec net_spec_from_json(const nlohmann::json& params, const JsonFields& f);
NetWeights net_weights_from_json(const nlohmann::json& params, const NetSpec& spec, const JsonFields& f);

// Throws InputError (through `where`) unless the spec's sizes are in range, std > 0, everything is
// finite and every weight has the shape net_spec.h prescribes for the spec.
// For a monotone spec also the sign pattern of models/net_monotone.h.
void validate_net(const NetSpec& spec, const NetWeights& weights, const JsonFields& where);

// Throws InputError unless the spec fits what the kind promises: racer-past, racer-m, racer-s and
// racer-phys read a past-only window; racer-m, racer-mi, racer-s and racer-phys, and only they, are
// monotone; racer-mi and racer-phys read changes (racer-mi up to the current row, racer-phys between
// past rows); racer-s, and only racer-s, streams; racer-phys, and only racer-phys, has a physics head.
void check_net_kind(const std::string& kind, const NetSpec& spec, const JsonFields& where);

}  // namespace racer
