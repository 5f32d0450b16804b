#include "train/progress.h"

#include <cmath>

#include <cstdio>
#include <ostream>

#include <unistd.h>

namespace racer {
namespace {

std::string num(const char* f, double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, x);
  return buf;
}

}  // namespace

std::string duration_text(double s) {
  if (s < 60) return num("%.0f s", s);
  if (s < 3600) return num("%.0f", s / 60) + " min";
  return num("%.1f h", s / 3600);
}

bool stderr_is_tty() { return isatty(STDERR_FILENO) == 1; }

ProgressLine::ProgressLine(std::ostream& out, bool tty, int every, int max_epochs, LossKind kind)
    : out_(out), tty_(tty), every_(every < 1 ? 1 : every), max_epochs_(max_epochs), kind_(kind) {}

std::string ProgressLine::format(const EpochRecord& rec, const TrainState& state, double median_s) const {
  std::string line = "epoch " + std::to_string(rec.epoch) + "/" + std::to_string(max_epochs_) +
                     "  train " + num("%.5f", rec.train.total) + "  val " + num("%.5f", rec.val.total);
  // With closed-loop selection, "best" is the validation spacing RMSE of the best epoch so far.
  if (!std::isnan(rec.score)) {
    line += "  val CL spacing " + num("%.3f", rec.score) + " m (best " + num("%.3f", state.best_val) + " @" +
            std::to_string(state.best_epoch) + ")";
  } else {
    line += " (best " + num("%.5f", state.best_val) + " @" + std::to_string(state.best_epoch) + ")";
  }
  line += "  val mse " + num("%.5f", rec.val.mse);
  if (rec.train.rollout > 0) line += "  train rollout spacing RMSE " + num("%.3f", std::sqrt(rec.train.rollout)) + " m";
  if (kind_ == LossKind::kPinn) line += "  physics-mse " + num("%.5f", rec.val.mse_physics);
  // racer-phys's anchor: how far from zero its correction is at the physics' equilibrium (RMS, m/s^2).
  if (rec.train.equilibrium > 0) line += "  eq correction " + num("%.3f", std::sqrt(rec.train.equilibrium)) + " m/s^2";
  if (kind_ == LossKind::kRacer) {
    line += "  rdc v " + num("%.2e", rec.val.rdc_v) + " s " + num("%.2e", rec.val.rdc_s) + " r " +
            num("%.2e", rec.val.rdc_r);
  }
  // Early stopping usually ends the run sooner; the ETA is the bound of max epochs and of patience.
  const int left_max = max_epochs_ - rec.epoch;
  line += "  " + num("%.3f", median_s) + " s/epoch  ETA <= " + duration_text(median_s * left_max);
  return line;
}

void ProgressLine::epoch(const EpochRecord& rec, const TrainState& state, double median_s) {
  const std::string line = format(rec, state, median_s);
  if (tty_) {
    // \033[K clears what a longer previous line left behind.
    out_ << "\r" << line << "\033[K" << std::flush;
    open_line_ = true;
  } else if (rec.epoch == 1 || rec.epoch % every_ == 0 || rec.epoch == max_epochs_ || state.finished) {
    out_ << line << "\n" << std::flush;
  }
}

void ProgressLine::finish() {
  if (open_line_) out_ << "\n" << std::flush;
  open_line_ = false;
}

}  // namespace racer
