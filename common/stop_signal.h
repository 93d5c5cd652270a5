// The stop flag of the mains: SIGINT and SIGTERM set it (and nothing else), the long-running
// loops poll it and finish cleanly (final checkpoint, peers told, exit 0).
#ifndef MARLA_COMMON_STOP_SIGNAL_H_
#define MARLA_COMMON_STOP_SIGNAL_H_

#include <atomic>

namespace marla {

// Installs the handlers (idempotent) and returns the flag they set. SIGPIPE is ignored too,
// so a closed pipe is an error return, not a death.
const std::atomic<bool>& InstallStopOnSignals();

}  // namespace marla

#endif  // MARLA_COMMON_STOP_SIGNAL_H_
