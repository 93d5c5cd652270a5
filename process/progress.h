// ProgressLine: the live progress line of a training run (in-process trainer and marla-learner).
// On a terminal it redraws in place after every update; into a log it prints a line every few
// seconds, so logs stay readable.
#ifndef MARLA_PROCESS_PROGRESS_H_
#define MARLA_PROCESS_PROGRESS_H_

#include <cstdint>
#include <cstdio>
#include <limits>
#include <string>

namespace marla {

struct TrainProgress {
  uint64_t agent_steps = 0, total_steps = 0, episodes = 0, updates = 0, policy_version = 0;
  double wall_seconds = 0, steps_per_second = 0;
  double bayes_risk_avg = 0, error_rate_avg = 0;  // moving averages over recent batches
  int workers = 1;
  // Of the last validation (runtime.validation_episodes > 0); NaN when there was none.
  double validation_risk = std::numeric_limits<double>::quiet_NaN();
  double best_validation_risk = std::numeric_limits<double>::quiet_NaN();
};

std::string FormatDuration(double seconds);  // "3m07s", "1h02m"

class ProgressLine {
 public:
  // `out` is usually stderr; `tty` decides between redrawing and periodic lines.
  ProgressLine(std::FILE* out, bool tty, double log_every_seconds = 5.0);
  void Update(const TrainProgress& progress);
  // Ends a redrawn line with a newline (call before printing anything else).
  void Finish();

 private:
  std::FILE* out_;
  bool tty_;
  double log_every_, last_print_ = -1e18;
  bool drawn_ = false;
};

}  // namespace marla

#endif  // MARLA_PROCESS_PROGRESS_H_
