#include "learner/rejection_log.h"

#include <spdlog/spdlog.h>

#include <cctype>

namespace marla {

std::string SafeName(const std::string& name) {
  std::string out;
  for (char c : name) {
    if (out.size() >= 64) break;
    out += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.' || c == ':' || c == ' ')
               ? c
               : '?';
  }
  return out.empty() ? "unnamed" : out;
}

void WarningLimiter::Warn(const std::string& reason, const std::string& sender, const std::string& detail,
                          Clock::time_point now) {
  const std::string key = reason + "|" + sender;
  Entry& entry = entries_[key];
  if (entry.printed && now - entry.last < std::chrono::seconds(5)) {
    ++entry.suppressed;
    return;
  }
  spdlog::warn("rejected message from {} ({}): {}{}", sender, reason, detail,
               entry.suppressed ? " (+" + std::to_string(entry.suppressed) + " similar suppressed)" : "");
  if (entries_.size() > 10000) entries_.clear();  // bounded even under a flood of senders
  entries_[key] = {now, 0, true};
}

}  // namespace marla
