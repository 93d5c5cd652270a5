// ChildProcess: a child started with fork + exec, for `marla train --workers N` and for the
// integration tests that kill real processes. Waiting is always bounded by a deadline.
#ifndef MARLA_PROCESS_SUBPROCESS_H_
#define MARLA_PROCESS_SUBPROCESS_H_

#include <sys/types.h>

#include <chrono>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace marla {

class ChildProcess {
 public:
  ChildProcess() = default;
  // Starts argv[0] (a path) with argv. stdout and stderr go to `log_path` (appended) when it is
  // not empty, else they are inherited. Throws std::runtime_error if it cannot start.
  static ChildProcess Spawn(const std::vector<std::string>& argv, const std::string& log_path = "");

  ChildProcess(ChildProcess&& other) noexcept { *this = std::move(other); }
  ChildProcess& operator=(ChildProcess&& other) noexcept;
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;
  ~ChildProcess();  // a child still running is killed (SIGKILL) and reaped

  pid_t pid() const { return pid_; }
  bool running();                                        // false once it has exited (then status() is set)
  std::optional<int> status() const { return status_; }  // raw wait status
  void Signal(int signal) const;                         // no-op once it has exited
  // Waits until it exits or `timeout` passes; returns whether it exited.
  bool WaitFor(std::chrono::milliseconds timeout);
  // SIGTERM, then SIGKILL if it has not exited within `grace`; always reaps.
  void Stop(std::chrono::milliseconds grace);

 private:
  pid_t pid_ = -1;
  std::optional<int> status_;
};

// "exit status 3", "killed by signal 9 (Killed)".
std::string DescribeWaitStatus(int status);
// True for a normal exit with status 0.
bool ExitedCleanly(int status);

}  // namespace marla

#endif  // MARLA_PROCESS_SUBPROCESS_H_
