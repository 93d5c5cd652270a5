// FaultProxy: a TCP proxy on 127.0.0.1 for the runtime tests, put between a worker and the
// learner to make network faults on demand: delay every byte, blackhole the
// link (nothing moves either way and nothing is lost: what was sent arrives once it heals, as
// with a cut cable), reset every connection (RST), or corrupt bytes (each chunk read has one
// byte flipped with a given probability; seeded, so a schedule of faults repeats).
// One thread; each accepted connection gets its own upstream connection.
#ifndef MARLA_TESTS_INTEGRATION_FAULT_PROXY_H_
#define MARLA_TESTS_INTEGRATION_FAULT_PROXY_H_

#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>

namespace marla {

class FaultProxy {
 public:
  enum class Mode { kPass, kDelay, kBlackhole, kCorrupt };

  // Listens on 127.0.0.1 (a free port) and forwards to upstream_port on 127.0.0.1.
  FaultProxy(int upstream_port, uint64_t seed);
  ~FaultProxy();
  FaultProxy(const FaultProxy&) = delete;
  FaultProxy& operator=(const FaultProxy&) = delete;

  int port() const { return port_; }
  std::string endpoint() const { return "tcp://127.0.0.1:" + std::to_string(port_); }
  // delay_ms for kDelay; corrupt_probability (per chunk read) for kCorrupt.
  void SetMode(Mode mode, int delay_ms = 0, double corrupt_probability = 0);
  // Closes every open connection with a TCP reset; new connections are accepted as before.
  void ResetAll() { reset_requested_ = true; }

  uint64_t connections() const { return connections_; }
  uint64_t bytes_forwarded() const { return bytes_forwarded_; }
  uint64_t bytes_corrupted() const { return bytes_corrupted_; }

 private:
  void Loop();

  int listen_fd_ = -1, port_ = 0, upstream_port_ = 0;
  uint64_t seed_;
  std::mutex mutex_;  // guards mode_, delay_ms_, corrupt_probability_
  Mode mode_ = Mode::kPass;
  int delay_ms_ = 0;
  double corrupt_probability_ = 0;
  std::atomic<bool> stop_{false}, reset_requested_{false};
  std::atomic<uint64_t> connections_{0}, bytes_forwarded_{0}, bytes_corrupted_{0};
  std::thread thread_;
};

}  // namespace marla

#endif  // MARLA_TESTS_INTEGRATION_FAULT_PROXY_H_
