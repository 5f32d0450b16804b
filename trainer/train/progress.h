#pragma once
// The training progress line on stderr: epoch/max, train and validation loss, the validation MSE
// and each RDC term (or PINN's physics MSE), s/epoch and an ETA. On a terminal the line is
// rewritten in place (\r) every epoch; in a log file (not a TTY) one line is written every
// `every` epochs, plus the first and the last, so logs stay short but show the curve.
#include <iosfwd>
#include <string>

#include "train/net_loss.h"
#include "train/trainer.h"

namespace racer {

class ProgressLine {
 public:
  ProgressLine(std::ostream& out, bool tty, int every, int max_epochs, LossKind kind);
  // After each epoch. median_s: the median epoch time so far (robust to the shared machine's hiccups).
  void epoch(const EpochRecord& rec, const TrainState& state, double median_s);
  // Ends the in-place line (a newline on a TTY) before other output.
  void finish();

  // The line's text, without \r or newline (exposed for tests).
  std::string format(const EpochRecord& rec, const TrainState& state, double median_s) const;

 private:
  std::ostream& out_;
  bool tty_;
  int every_;
  int max_epochs_;
  LossKind kind_;
  bool open_line_ = false;
};

// Whether stderr is a terminal.
bool stderr_is_tty();

// "42 s", "17 min", "1.8 h": how long a training or a catalogue has taken, or has left.
std::string duration_text(double seconds);

}  // namespace racer
