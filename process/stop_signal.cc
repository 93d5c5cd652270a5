#include "process/stop_signal.h"

#include <csignal>

namespace marla {
namespace {

std::atomic<bool> g_stop{false};
extern "C" void OnStopSignal(int) { g_stop.store(true); }

}  // namespace

const std::atomic<bool>& InstallStopOnSignals() {
  std::signal(SIGINT, OnStopSignal);
  std::signal(SIGTERM, OnStopSignal);
  std::signal(SIGPIPE, SIG_IGN);
  return g_stop;
}

const std::atomic<bool>& StopFlag() { return g_stop; }

}  // namespace marla
