// The stop flag of the mains: SIGINT and SIGTERM set it (and nothing else), the long-running
// loops poll it and finish cleanly (final checkpoint, peers told, exit 0).
#ifndef MARLA_PROCESS_STOP_SIGNAL_H_
#define MARLA_PROCESS_STOP_SIGNAL_H_

#include <atomic>
#include <stdexcept>

namespace marla {

// Installs the handlers (idempotent) and returns the flag they set. SIGPIPE is ignored too,
// so a closed pipe is an error return, not a death.
const std::atomic<bool>& InstallStopOnSignals();

// The flag those handlers set: false until they are installed and a signal comes. Long work
// inside the libraries that has no stop option of its own (the peer-evidence fit, which runs
// where an env is first made for a scenario) polls it, so SIGINT/SIGTERM does not wait for it.
const std::atomic<bool>& StopFlag();

// Thrown by such work when the flag is set: the process was asked to stop.
class Interrupted : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace marla

#endif  // MARLA_PROCESS_STOP_SIGNAL_H_
