// racer._racer: the Python binding of the model runtime and the certifier (docs/python.md).
//
// Thin on purpose: every number comes from the libraries racer-train and racer-sumo link
// (load_model, CarFollowingModel's calls, EnvelopePolicy, certify), called the way the offline
// evaluator calls them (eval/closed_loop.cpp), so Python sees the C++ tools' numbers. The
// argument checking that is about Python values (shapes, scalars, NaNs) lives in the pure-Python
// layer (python/racer/_model.py); this file only re-checks sizes so that a wrong call is a Python
// exception, never a read past a buffer.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "certify/certify.h"
#include "certify/state_box.h"
#include "common/error.h"
#include "eval/envelope.h"
#include "runtime/model_file.h"
#include "runtime/net_model.h"
#include "runtime/support_blend.h"

namespace py = pybind11;

namespace racer::python {
namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

// A loaded model file: the model as the C++ tools load it (or its double-precision twin), its meta
// and the envelope policy `evaluate --envelope model` and the SUMO controller feed it through.
class Model {
 public:
  Model(const std::string& path, const std::string& precision) : path_(path) {
    if (precision != "float" && precision != "double") {
      throw std::invalid_argument("precision must be 'float' or 'double', not '" + precision + "'");
    }
    LoadedModel loaded = load_model(path);
    meta_ = std::move(loaded.meta);
    model_ = std::move(loaded.model);
    // load_model builds networks on the fp32 kernels (what evaluate and SUMO run); "double" rebuilds
    // the same spec and weights on the double reference path, inside the same blend if there is one.
    if (const NetModel* net = network_of(*model_); net != nullptr) {
      precision_ = precision;
      if (precision == "double") {
        auto twin = std::make_unique<NetModel>(net->kind(), net->spec(), net->weights(), NetPrecision::kDouble);
        if (const auto* blended = dynamic_cast<const SupportBlendModel*>(model_.get())) {
          model_ = std::make_unique<SupportBlendModel>(std::move(twin), blended->blend());
        } else {
          model_ = std::move(twin);
        }
      }
    }
    // Read once, as the controller does: a model defined everywhere is fed the true state.
    if (!model_->defined_everywhere()) policy_.emplace(Envelope::from_meta(meta_, path));
  }

  const CarFollowingModel& model() const { return *model_; }
  const nlohmann::json& meta() const { return meta_; }
  const std::string& path() const { return path_; }
  const std::string& precision() const { return precision_; }

  std::string meta_json() const { return meta_.dump(); }
  std::string params_json() const { return model_->params_json().dump(); }
  std::optional<std::string> blend_json() const {
    if (const auto* b = dynamic_cast<const SupportBlendModel*>(model_.get())) return b->blend().to_json().dump();
    return std::nullopt;
  }
  // The envelope the file stores: a blend's (what its learned part is clamped into), else the
  // meta's training envelope; none for a law or a network whose file has none.
  std::optional<std::string> envelope_json() const {
    if (const auto* b = dynamic_cast<const SupportBlendModel*>(model_.get())) return b->blend().envelope.to_json().dump();
    const Envelope e = Envelope::from_meta(meta_, path_);
    if (!e.from_model) return std::nullopt;
    return e.to_json().dump();
  }
  std::pair<std::vector<double>, std::vector<double>> runtime_box() const {
    const StateBox b = runtime_state_box(*model_, meta_, path_);
    return {{b.lo.begin(), b.lo.end()}, {b.hi.begin(), b.hi.end()}};
  }

  // histories: (n, history_length, 3) rows of (s, v, vl), oldest first; set_speed: (n,).
  py::array_t<double> acceleration(const Array& histories, const Array& set_speed, bool envelope) const {
    const std::size_t n = batch_of(histories, set_speed, static_cast<std::size_t>(model_->history_length()));
    std::vector<CfState> rows = states_of(histories, set_speed, n, envelope);
    py::array_t<double> out(static_cast<py::ssize_t>(n));
    std::span<double> a(out.mutable_data(), n);
    {
      py::gil_scoped_release release;
      model_->acceleration_batch(rows, a);
    }
    return out;
  }

  py::array_t<double> learned_shares(const Array& current, const Array& set_speed, bool envelope) const {
    const std::size_t n = batch_of(current, set_speed, 1);
    std::vector<CfState> rows = states_of(current, set_speed, n, envelope);
    py::array_t<double> out(static_cast<py::ssize_t>(n));
    model_->learned_shares(rows, std::span<double>(out.mutable_data(), n));
    return out;
  }

  // The states the model reads: each row with its set speed, through the envelope policy when
  // asked and the model is not defined everywhere (closed_loop's rule).
  std::vector<CfState> states_of(const Array& rows3, const Array& set_speed, std::size_t n, bool envelope) const {
    const std::size_t total = static_cast<std::size_t>(rows3.size()) / 3, per = n == 0 ? 0 : total / n;
    std::vector<CfState> rows(total);
    const double* x = rows3.data();
    const double* sp = set_speed.data();
    for (std::size_t i = 0; i < total; ++i) {
      rows[i].s = x[3 * i];
      rows[i].v = x[3 * i + 1];
      rows[i].vl = x[3 * i + 2];
      rows[i].set_speed = sp[i / per];
    }
    if (envelope && policy_) policy_->feed(std::span<CfState>(rows));
    return rows;
  }

 private:
  static std::size_t batch_of(const Array& rows3, const Array& set_speed, std::size_t per_vehicle) {
    if (rows3.ndim() != 3 || rows3.shape(2) != 3 || static_cast<std::size_t>(rows3.shape(1)) != per_vehicle) {
      throw std::invalid_argument("internal: expected states of shape (n, " + std::to_string(per_vehicle) + ", 3)");
    }
    const auto n = static_cast<std::size_t>(rows3.shape(0));
    if (set_speed.ndim() != 1 || static_cast<std::size_t>(set_speed.shape(0)) != n) {
      throw std::invalid_argument("internal: set_speed must have one value per vehicle");
    }
    return n;
  }

  std::string path_;
  std::string precision_ = "double";  // a physical law computes in double whatever is asked
  std::unique_ptr<CarFollowingModel> model_;
  nlohmann::json meta_;
  std::optional<EnvelopePolicy> policy_;
};

// The recurrent states of a batch of vehicles driven by a streaming model (racer-s), with the
// calls in RecurrentVehicle::step's order (eval/closed_loop.cpp), which is the SUMO controller's:
// the first step starts every state from its window, each step then reads the current states with
// step_accelerations and advances the states past them.
class StreamState {
 public:
  StreamState(std::shared_ptr<Model> model, std::size_t batch) : model_(std::move(model)), batch_(batch) {
    if (!model_->model().recurrent()) {
      throw std::invalid_argument(model_->path() + ": kind '" + model_->model().kind() +
                                  "' carries no recurrent state (only streaming kinds, e.g. racer-s, do)");
    }
    buffer_.assign(batch_ * model_->model().recurrent_size(), 0.0);
  }
  std::size_t batch() const { return batch_; }
  bool started() const { return started_; }
  void reset() { started_ = false; }
  const Model& model() const { return *model_; }

  // windows: (n, history_length, 3) for the first step (the warm-up), (n, 1, 3) after it.
  py::array_t<double> step(const Array& rows3, const Array& set_speed, bool envelope) {
    const CarFollowingModel& m = model_->model();
    const std::size_t per = started_ ? 1 : static_cast<std::size_t>(m.history_length());
    if (rows3.ndim() != 3 || rows3.shape(2) != 3 || static_cast<std::size_t>(rows3.shape(0)) != batch_ ||
        static_cast<std::size_t>(rows3.shape(1)) != per || set_speed.ndim() != 1 ||
        static_cast<std::size_t>(set_speed.shape(0)) != batch_) {
      throw std::invalid_argument("internal: a stream step of a batch of " + std::to_string(batch_) + " needs (" +
                                  std::to_string(batch_) + ", " + std::to_string(per) + ", 3) states");
    }
    std::vector<CfState> rows = model_->states_of(rows3, set_speed, batch_, envelope);
    const std::size_t rs = m.recurrent_size();
    std::vector<double*> states(batch_);
    for (std::size_t i = 0; i < batch_; ++i) states[i] = buffer_.data() + i * rs;
    const std::vector<const double*> read(states.begin(), states.end());
    std::vector<CfState> current(batch_);
    for (std::size_t i = 0; i < batch_; ++i) current[i] = rows[(i + 1) * per - 1];
    py::array_t<double> out(static_cast<py::ssize_t>(batch_));
    {
      py::gil_scoped_release release;
      if (!started_) m.start_states(rows, states);
      m.step_accelerations(current, read, std::span<double>(out.mutable_data(), batch_));
      m.advance_states(current, states);
    }
    started_ = true;
    return out;
  }

 private:
  std::shared_ptr<Model> model_;
  std::size_t batch_;
  std::vector<double> buffer_;
  bool started_ = false;
};

// certify() as `racer-train certify` runs it: the box parsed by the CLI's parser over the runtime
// box (so a Python box is validated by the same code as --box), the report as its JSON.
std::string certify_json(const Model& m, const std::string& box, double budget_s, std::size_t max_boxes,
                         std::uint64_t seed, int samples, const std::string& history, const std::string& derivative) {
  if (history != "any" && history != "box") throw std::invalid_argument("history must be 'any' or 'box', not '" + history + "'");
  if (derivative != "both" && derivative != "total" && derivative != "phy") {
    throw std::invalid_argument("derivative must be 'both', 'total' or 'phy', not '" + derivative + "'");
  }
  if (!(budget_s > 0) || !std::isfinite(budget_s)) throw std::invalid_argument("budget_s must be a positive number of seconds");
  if (max_boxes == 0) throw std::invalid_argument("max_boxes must be positive");
  if (samples <= 0) throw std::invalid_argument("samples must be positive");
  CertifyOptions o;
  const StateBox runtime = runtime_state_box(m.model(), m.meta(), m.path());
  o.box = box.empty() ? runtime : parse_state_box(box, runtime);
  o.history = history == "box" ? HistoryClaim::kBox : HistoryClaim::kAny;
  o.derivatives = derivative == "total" ? DerivativeSet::kTotal : derivative == "phy" ? DerivativeSet::kPhy : DerivativeSet::kBoth;
  o.budget_s = budget_s;
  o.max_boxes = max_boxes;
  o.seed = seed;
  o.search_samples = samples;
  CertifyReport rep;
  {
    py::gil_scoped_release release;
    rep = certify(m.model(), o);
  }
  nlohmann::json doc = rep.to_json();
  // The same top-level fields `racer-train certify --json` adds.
  doc["command"] = "certify";
  doc["model"] = {{"file", m.path()}, {"kind", rep.kind}};
  return doc.dump();
}

}  // namespace

#ifdef RACER_PY_WITH_SUMO
void bind_sumo(py::module_& m);  // sumo_controller.cpp: racer.sumo.Controller's C++ side
#endif

}  // namespace racer::python

PYBIND11_MODULE(_racer, m) {
  using namespace racer::python;
  m.doc() = "racer's model runtime and certifier (use the racer package, not this module)";

  // racer::InputError (file, line, field) -> racer.InputError, a ValueError with those attributes.
  static py::exception<racer::InputError> input_error(m, "InputError", PyExc_ValueError);
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const racer::InputError& e) {
      // (py::exception's own call operator only sets the message; an instance carries attributes.)
      const auto cls = py::reinterpret_borrow<py::object>(input_error.ptr());
      py::object err = cls(e.what());
      err.attr("file") = e.file();
      err.attr("line") = e.line();
      err.attr("field") = e.field();
      PyErr_SetObject(input_error.ptr(), err.ptr());
    } catch (const std::logic_error& e) {
      // A call the model does not support (e.g. a window call shape it rejects): the caller's
      // argument, not racer's state.
      PyErr_SetString(PyExc_ValueError, e.what());
    }
  });

  py::class_<Model, std::shared_ptr<Model>>(m, "Model")
      .def(py::init<const std::string&, const std::string&>(), py::arg("path"), py::arg("precision") = "float")
      .def_property_readonly("path", &Model::path)
      .def_property_readonly("kind", [](const Model& x) { return x.model().kind(); })
      .def_property_readonly("history_length", [](const Model& x) { return x.model().history_length(); })
      .def_property_readonly("recurrent_size", [](const Model& x) { return x.model().recurrent_size(); })
      .def_property_readonly("defined_everywhere", [](const Model& x) { return x.model().defined_everywhere(); })
      .def_property_readonly("learned", [](const Model& x) { return x.model().learned(); })
      .def_property_readonly("precision", &Model::precision)
      .def("meta_json", &Model::meta_json)
      .def("params_json", &Model::params_json)
      .def("blend_json", &Model::blend_json)
      .def("envelope_json", &Model::envelope_json)
      .def("runtime_box", &Model::runtime_box)
      .def("acceleration", &Model::acceleration, py::arg("histories"), py::arg("set_speed"), py::arg("envelope"))
      .def("learned_shares", &Model::learned_shares, py::arg("current"), py::arg("set_speed"), py::arg("envelope"));

  py::class_<StreamState>(m, "StreamState")
      .def(py::init<std::shared_ptr<Model>, std::size_t>(), py::arg("model"), py::arg("batch"))
      .def_property_readonly("batch", &StreamState::batch)
      .def_property_readonly("started", &StreamState::started)
      .def("reset", &StreamState::reset)
      .def("step", &StreamState::step, py::arg("rows"), py::arg("set_speed"), py::arg("envelope"));

  m.def("certify_json", &certify_json, py::arg("model"), py::arg("box"), py::arg("budget_s"), py::arg("max_boxes"),
        py::arg("seed"), py::arg("samples"), py::arg("history"), py::arg("derivative"));
#ifdef RACER_PY_WITH_SUMO
  bind_sumo(m);
#endif
}
