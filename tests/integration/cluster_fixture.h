// ClusterTest: the fixture of the tests that run marla-learner and marla-worker as real
// processes on loopback (runtime_test, soak_test): start, signal, restart, and read what the
// run directory says (ingest.json, metrics.csv, validation.csv). Every wait is a condition
// polled against a deadline. Needs MARLA_BIN_DIR.
#ifndef MARLA_TESTS_INTEGRATION_CLUSTER_FIXTURE_H_
#define MARLA_TESTS_INTEGRATION_CLUSTER_FIXTURE_H_

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "process/subprocess.h"
#include "tests/test_util.h"

namespace marla {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;
using std::chrono::seconds;

using marla::testing::WaitUntil;

// CPU seconds (user + system) a process has used, from /proc/PID/stat.
inline double CpuSeconds(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
  std::string stat((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::istringstream fields(stat.substr(stat.rfind(')') + 2));
  std::string field;
  double ticks = 0;
  for (int i = 3; i <= 15 && fields >> field; ++i) {
    if (i == 14 || i == 15) ticks += std::stod(field);
  }
  return ticks / static_cast<double>(sysconf(_SC_CLK_TCK));
}

// A learner and workers as child processes of the test, in a fresh directory per test (its logs
// printed when the test fails). SetUp writes `config_text` (the constructor's) as the config.
class ClusterTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("marla-runtime-" + std::to_string(getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    run_dir_ = (dir_ / "run").string();
    config_path_ = (dir_ / "config.textproto").string();
    std::ofstream(config_path_) << config_text_;
  }
  void TearDown() override {
    if (HasFailure()) {
      for (const auto& entry : fs::directory_iterator(dir_)) {
        if (entry.path().extension() != ".log") continue;
        std::ifstream in(entry.path());
        std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        std::cerr << "==== " << entry.path() << " (last 3000 bytes)\n"
                  << text.substr(text.size() > 3000 ? text.size() - 3000 : 0);
      }
    }
    workers_.clear();
    learner_ = ChildProcess();
    fs::remove_all(dir_);
  }

  // Starts a learner (new run or --resume) and waits for its endpoint.
  void StartLearner(uint64_t steps, const std::string& bind = "tcp://127.0.0.1:0", bool resume = false,
                    const std::vector<std::string>& extra = {}) {
    fs::remove(fs::path(run_dir_) / "endpoint");
    std::vector<std::string> argv = {std::string(MARLA_BIN_DIR) + "/marla-learner",
                                     "--bind",
                                     bind,
                                     "--run-dir",
                                     run_dir_,
                                     "--steps",
                                     std::to_string(steps)};
    argv.insert(argv.end(), extra.begin(), extra.end());
    if (resume) {
      argv.insert(argv.end(), {"--resume", run_dir_});
    } else {
      argv.insert(argv.end(), {"--config", config_path_});
    }
    argv.insert(argv.begin(), learner_prefix_.begin(), learner_prefix_.end());
    learner_ = ChildProcess::Spawn(argv, (dir_ / "learner.log").string());
    ASSERT_TRUE(
        WaitUntil([&] { return fs::exists(fs::path(run_dir_) / "endpoint") || !learner_.running(); }, seconds(30)));
    ASSERT_TRUE(learner_.running()) << "learner exited: " << DescribeWaitStatus(*learner_.status());
    std::ifstream in(fs::path(run_dir_) / "endpoint");
    std::getline(in, endpoint_);
    ASSERT_FALSE(endpoint_.empty());
  }

  ChildProcess& StartWorker(const std::string& name, const std::vector<std::string>& extra = {},
                            const std::vector<std::string>& prefix = {}, const std::string& endpoint = "") {
    std::vector<std::string> argv = {std::string(MARLA_BIN_DIR) + "/marla-worker", "--learner",
                                     endpoint.empty() ? endpoint_ : endpoint, "--id", name};
    if (std::find(extra.begin(), extra.end(), "--envs") == extra.end()) argv.insert(argv.end(), {"--envs", "16"});
    argv.insert(argv.end(), extra.begin(), extra.end());
    argv.insert(argv.begin(), prefix.begin(), prefix.end());
    workers_[name] = ChildProcess::Spawn(argv, (dir_ / (name + ".log")).string());
    return workers_[name];
  }

  // Runs `marla ARGS...` to completion; returns its wait status, its output in *output.
  int RunMarla(const std::vector<std::string>& args, std::string* output = nullptr) {
    std::vector<std::string> argv = {std::string(MARLA_BIN_DIR) + "/marla"};
    argv.insert(argv.end(), args.begin(), args.end());
    const std::string log = (dir_ / "marla-cli.out").string();
    fs::remove(log);
    ChildProcess child = ChildProcess::Spawn(argv, log);
    EXPECT_TRUE(child.WaitFor(seconds(30)));
    if (output) {
      std::ifstream in(log);
      output->assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }
    return child.status().value_or(-1);
  }

  nlohmann::json Ingest() const {
    std::ifstream in(fs::path(run_dir_) / "ingest.json");
    if (!in) return nlohmann::json::object();
    try {
      return nlohmann::json::parse(in);
    } catch (const nlohmann::json::exception&) {
      return nlohmann::json::object();  // replaced atomically, so this is only "not yet written"
    }
  }
  uint64_t IngestValue(const char* key) const { return Ingest().value(key, uint64_t{0}); }
  // The ingest entry of the worker session named `name` (alive or departed, as asked).
  nlohmann::json WorkerEntry(const std::string& name, std::optional<bool> alive) const {
    for (const auto& w : Ingest().value("workers", nlohmann::json::array())) {
      if (w.value("name", "") == name && (!alive || w.value("alive", false) == *alive)) return w;
    }
    return nullptr;
  }

  // metrics.csv rows as (update, agent_steps, bayes_risk, workers).
  struct Row {
    uint64_t update, agent_steps;
    double bayes_risk;
    int workers;
  };
  std::vector<Row> Metrics() const {
    std::vector<Row> rows;
    for (const auto& f : marla::testing::ReadCsvRows(fs::path(run_dir_) / "metrics.csv")) {
      if (f.size() < 18) continue;
      rows.push_back({std::stoull(f[0]), std::stoull(f[1]), std::stod(f[4]), std::stoi(f[17])});
    }
    return rows;
  }
  // validation.csv rows as (update, best flag).
  std::vector<std::pair<uint64_t, bool>> Validations() const {
    std::vector<std::pair<uint64_t, bool>> rows;
    for (const auto& f : marla::testing::ReadCsvRows(fs::path(run_dir_) / "validation.csv")) {
      if (f.size() == 8) rows.emplace_back(std::stoull(f[0]), f[7] == "1");
    }
    return rows;
  }

  explicit ClusterTest(std::string config_text) : config_text_(std::move(config_text)) {}

  std::string config_text_;
  fs::path dir_;
  std::string run_dir_, config_path_, endpoint_;
  std::vector<std::string> learner_prefix_;  // e.g. {"ip", "netns", "exec", NS}
  ChildProcess learner_;
  std::map<std::string, ChildProcess> workers_;
};

}  // namespace marla

#endif  // MARLA_TESTS_INTEGRATION_CLUSTER_FIXTURE_H_
