// Helpers shared by the tests: specs from config text, the run directory's CSV files.
#ifndef MARLA_TESTS_TEST_UTIL_H_
#define MARLA_TESTS_TEST_UTIL_H_

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <mutex>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "env/config.h"

namespace marla::testing {

inline EnvSpec SpecFromText(const std::string& env_body) {
  return MakeEnvSpec(ParseExperimentConfig("env { " + env_body + " }", "<test>").env(), "<test>");
}

// The lines of a CSV file split at commas (the run directory's CSVs quote nothing), the header
// line included unless `skip_header`. A missing file has no rows.
inline std::vector<std::vector<std::string>> ReadCsvRows(const std::filesystem::path& path, bool skip_header = true) {
  std::ifstream in(path);
  std::vector<std::vector<std::string>> rows;
  std::string line;
  if (skip_header) std::getline(in, line);
  while (std::getline(in, line)) {
    std::vector<std::string>& cells = rows.emplace_back();
    std::stringstream ss(line);
    for (std::string cell; std::getline(ss, cell, ',');) cells.push_back(cell);
  }
  return rows;
}

// The whole file as bytes; "" if it cannot be read.
inline std::string ReadTextFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// The paths TempDir handed out, removed when the test process exits normally (a crashed run's are
// removed by the next TempDir of the same name and pid, or left for the system's temp cleaning).
class TempDirsRemovedAtExit {
 public:
  static TempDirsRemovedAtExit& Instance() {
    static TempDirsRemovedAtExit instance;
    return instance;
  }
  void Add(const std::filesystem::path& dir) {
    std::lock_guard<std::mutex> lock(mutex_);
    dirs_.insert(dir);
  }
  ~TempDirsRemovedAtExit() {
    for (const auto& dir : dirs_) {
      std::error_code ignored;
      std::filesystem::remove_all(dir, ignored);
    }
  }

 private:
  std::mutex mutex_;
  std::set<std::filesystem::path> dirs_;
};

// A path in the system's temp directory, unique to this process and `name`, with nothing there
// (what a crashed run left behind is removed); created empty when `create`. It is removed, with
// whatever the test left in it, when the process exits.
inline std::filesystem::path TempDir(const std::string& name, bool create = false) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("marla-" + name + "-" + std::to_string(::getpid()));
  TempDirsRemovedAtExit::Instance().Add(dir);
  std::filesystem::remove_all(dir);
  if (create) std::filesystem::create_directories(dir);
  return dir;
}

// Polls `condition` until it holds or `timeout` passes; returns whether it held.
inline bool WaitUntil(const std::function<bool()>& condition, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!condition()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return true;
}

}  // namespace marla::testing

#endif  // MARLA_TESTS_TEST_UTIL_H_
