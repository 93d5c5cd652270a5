// What the learner writes to its log about messages it refused. Everything here comes off the
// network, so names are made printable and warnings are rate-limited: a flood of bad messages
// costs a bounded amount of log.
#ifndef MARLA_LEARNER_REJECTION_LOG_H_
#define MARLA_LEARNER_REJECTION_LOG_H_

#include <chrono>
#include <cstdint>
#include <string>
#include <unordered_map>

namespace marla {

// A worker's name as it may reach a log: at most 64 printable characters, "unnamed" if empty.
std::string SafeName(const std::string& name);

// At most one warning per (reason, sender) every 5 s, with the count of those suppressed.
class WarningLimiter {
 public:
  using Clock = std::chrono::steady_clock;
  void Warn(const std::string& reason, const std::string& sender, const std::string& detail,
            Clock::time_point now = Clock::now());

 private:
  struct Entry {
    Clock::time_point last;
    uint64_t suppressed = 0;
    bool printed = false;
  };
  std::unordered_map<std::string, Entry> entries_;
};

}  // namespace marla

#endif  // MARLA_LEARNER_REJECTION_LOG_H_
