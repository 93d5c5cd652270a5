#include "process/progress.h"

#include <algorithm>
#include <cmath>

namespace marla {

std::string FormatDuration(double seconds) {
  char buf[32];
  const long s = static_cast<long>(std::max(0.0, seconds));
  if (s >= 3600)
    std::snprintf(buf, sizeof buf, "%ldh%02ldm", s / 3600, (s / 60) % 60);
  else
    std::snprintf(buf, sizeof buf, "%ldm%02lds", s / 60, s % 60);
  return buf;
}

ProgressLine::ProgressLine(std::FILE* out, bool tty, double log_every_seconds)
    : out_(out), tty_(tty), log_every_(log_every_seconds) {}

void ProgressLine::Update(const TrainProgress& p) {
  const bool done = p.agent_steps >= p.total_steps;
  if (!tty_ && p.wall_seconds - last_print_ < log_every_ && !done) return;
  last_print_ = p.wall_seconds;
  const double left = static_cast<double>(p.total_steps - std::min(p.agent_steps, p.total_steps));
  const double eta = p.steps_per_second > 0 ? left / p.steps_per_second : 0;
  char validation[64] = "";
  if (!std::isnan(p.validation_risk)) {
    std::snprintf(validation, sizeof validation, " | validation %.4f (best %.4f)", p.validation_risk,
                  p.best_validation_risk);
  }
  std::fprintf(out_,
               "%ssteps %llu/%llu (%.0f%%) | %.0f steps/s | episodes %llu | policy v%llu | workers %d | "
               "Bayes risk %.4f | error %.4f%s | ETA %s%s",
               tty_ ? "\r\033[K" : "", static_cast<unsigned long long>(p.agent_steps),
               static_cast<unsigned long long>(p.total_steps),
               p.total_steps ? 100.0 * static_cast<double>(p.agent_steps) / static_cast<double>(p.total_steps) : 0.0,
               p.steps_per_second, static_cast<unsigned long long>(p.episodes),
               static_cast<unsigned long long>(p.policy_version), p.workers, p.bayes_risk_avg, p.error_rate_avg,
               validation, FormatDuration(eta).c_str(), tty_ ? "" : "\n");
  std::fflush(out_);
  drawn_ = tty_;
}

void ProgressLine::Finish() {
  if (drawn_) std::fprintf(out_, "\n");
  drawn_ = false;
}

}  // namespace marla
