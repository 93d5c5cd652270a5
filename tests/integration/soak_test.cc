// Load and soak: one learner and 16 worker processes on loopback train for MARLA_SOAK_SECONDS
// (default 45: the version ctest runs) under a seeded schedule of faults: every second a worker
// may be SIGKILLed and restarted half a second later, or SIGSTOPped past the learner's timeout
// and resumed; halfway through the learner itself is SIGKILLed and restarted with --resume.
// Then the same seed trains without faults to the same agent-steps, and both final policies
// play the same held-out episodes. What must hold: every accepted batch counted once across
// the resume, metrics.csv continuous, the learner's memory flat, every worker contributing
// after the resume, and the faulted team learning about as well as the fault-free one.
// Longer: MARLA_SOAK_SECONDS=600 build/bin/soak_test (docs/reliability.md).
#include <signal.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "process/checkpoint_file.h"
#include "tests/integration/cluster_fixture.h"

namespace marla {
namespace {

constexpr int kWorkers = 16;

// M = 5, as runtime_test; a batch of 4,000 steps from 16 workers of 4 envs each.
constexpr char kConfig[] = R"(
name: "soak-test"
seed: 9
env { num_processes: 5 sampling_cost: 0.01 messages: LAST_ACTION }
ppo { batch_steps: 4000 rollout_envs: 4 }
runtime { worker_timeout_ms: 2000 heartbeat_ms: 200 straggler_ms: 500 checkpoint_every: 5 keep_checkpoints: 3
          validation_episodes: 0 }
)";

// Resident memory of a process in MiB (/proc/PID/status VmRSS); 0 once it is gone.
double ResidentMiB(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmRSS:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  }
  return 0.0;
}

double SoakSeconds() {
  const char* text = std::getenv("MARLA_SOAK_SECONDS");
  return text ? std::max(20.0, std::atof(text)) : 45.0;
}

std::string WorkerName(int i) { return (i < 10 ? "w0" : "w") + std::to_string(i); }

class SoakTest : public ClusterTest {
 protected:
  SoakTest() : ClusterTest(kConfig) {}

  void StartAllWorkers() {
    for (int i = 0; i < kWorkers; ++i) StartWorker(WorkerName(i), {"--envs", "4"});
  }

  // One learner's life: the RSS samples taken after it warmed up.
  struct Life {
    std::vector<double> rss_mib;
  };
  void SampleRss(Life* life) const {
    const double rss = ResidentMiB(learner_.pid());
    if (rss > 0) life->rss_mib.push_back(rss);
  }

  // The held-out Bayes risk of the final policies of two run directories, paired: returns
  // {risk of a, risk of b, a - b, its 95% half-width}.
  std::vector<double> PairedRisks(const std::string& a, const std::string& b) {
    const std::string json = (dir_ / "paired.json").string();
    const int status =
        RunMarla({"eval", "--config", config_path_, "--sweep", "checkpoint:" + a + ",checkpoint:" + b, "--paired-with",
                  "checkpoint:" + b, "--episodes", "20000", "--seed", "777", "--json", json});
    EXPECT_TRUE(ExitedCleanly(status)) << DescribeWaitStatus(status);
    std::ifstream in(json);
    const nlohmann::json j = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
    if (j.is_discarded() || !j.contains("sweep") || j["sweep"].size() != 2) return {};
    return {j["sweep"][0].value("bayes_risk", 0.0), j["sweep"][1].value("bayes_risk", 0.0),
            j["sweep"][0].value("minus_paired_with", 0.0), j["sweep"][0].value("minus_paired_with_ci95", 0.0)};
  }
};

TEST_F(SoakTest, SixteenWorkersUnderKillsStopsAndALearnerRestartTrainAsWellAsWithoutFaults) {
  const double total_s = SoakSeconds();
  StartLearner(1'000'000'000);
  const std::string endpoint = endpoint_;
  StartAllWorkers();
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= 3; }, seconds(60))) << Ingest().dump();

  std::mt19937 schedule(17);
  std::map<std::string, Clock::time_point> restart_at, resume_at;
  int kills = 0, stops = 0;
  bool learner_restarted = false;
  Checkpoint resumed_from;
  Life first, second;
  const auto start = Clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(Clock::now() - start).count(); };
  auto next_fault = Clock::now() + seconds(1);
  while (elapsed() < total_s) {
    const auto now = Clock::now();
    for (auto it = restart_at.begin(); it != restart_at.end();) {
      if (now < it->second) {
        ++it;
        continue;
      }
      StartWorker(it->first, {"--envs", "4"});
      it = restart_at.erase(it);
    }
    for (auto it = resume_at.begin(); it != resume_at.end();) {
      if (now < it->second) {
        ++it;
        continue;
      }
      workers_[it->first].Signal(SIGCONT);
      it = resume_at.erase(it);
    }
    if (now >= next_fault) {
      next_fault = now + seconds(1);
      const std::string victim = WorkerName(static_cast<int>(schedule() % kWorkers));
      const unsigned action = schedule() % 4;
      if (!restart_at.count(victim) && !resume_at.count(victim)) {
        if (action == 0) {
          workers_[victim].Signal(SIGKILL);
          workers_[victim].WaitFor(seconds(5));
          restart_at[victim] = now + milliseconds(500);
          ++kills;
        } else if (action == 1) {
          workers_[victim].Signal(SIGSTOP);
          resume_at[victim] = now + seconds(3);  // past the 2 s worker_timeout_ms: dropped, then rejoins
          ++stops;
        }
      }
    }
    if (!learner_restarted && elapsed() >= total_s / 2) {
      learner_.Signal(SIGKILL);
      ASSERT_TRUE(learner_.WaitFor(seconds(5)));
      resumed_from = ReadLatestCheckpoint(run_dir_);
      StartLearner(1'000'000'000, endpoint, /*resume=*/true);
      learner_restarted = true;
    }
    // RSS once the learner has trained a few updates of its life (its buffers are sized then).
    const uint64_t updates = IngestValue("updates");
    if (!learner_restarted && updates >= 10) SampleRss(&first);
    if (learner_restarted && updates >= resumed_from.updates() + 10) SampleRss(&second);
    std::this_thread::sleep_for(milliseconds(100));
  }
  for (auto& [name, when] : resume_at) workers_[name].Signal(SIGCONT);
  for (auto& [name, when] : restart_at) StartWorker(name, {"--envs", "4"});
  // Every worker rejoins the resumed learner and has a batch accepted by it.
  auto all_contributed = [&] {
    const nlohmann::json ingest = Ingest();
    std::map<std::string, uint64_t> steps;
    for (const auto& w : ingest.value("workers", nlohmann::json::array())) {
      steps[w.value("name", "")] += w.value("accepted_steps", uint64_t{0});
    }
    for (int i = 0; i < kWorkers; ++i) {
      if (steps[WorkerName(i)] == 0) return false;
    }
    return true;
  };
  EXPECT_TRUE(WaitUntil(all_contributed, seconds(30))) << Ingest().dump();
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(30)));
  EXPECT_TRUE(ExitedCleanly(*learner_.status())) << DescribeWaitStatus(*learner_.status());
  workers_.clear();

  const nlohmann::json ingest = Ingest();
  std::printf("soak: %.0f s, %d worker kills, %d stops, 1 learner kill; resumed from update %llu\n", total_s, kills,
              stops, static_cast<unsigned long long>(resumed_from.updates()));
  EXPECT_GE(kills, 1);
  EXPECT_GE(stops, 1);
  EXPECT_GE(ingest.value("sessions_timed_out", 0u), 1u) << "no stopped worker outlasted the timeout";
  // The ledger: the checkpoint's steps plus what the resumed learner trained; nothing sent to
  // the dead learner counted again, and each accepted batch in exactly one session's count.
  EXPECT_EQ(ingest.value("agent_steps", 0u), resumed_from.agent_steps() + ingest.value("trained_steps", 0u));
  uint64_t session_steps = 0;
  for (const auto& w : ingest["workers"]) session_steps += w.value("accepted_steps", uint64_t{0});
  EXPECT_EQ(session_steps, ingest.value("accepted_steps", 0u)) << ingest.dump();
  EXPECT_LE(ingest.value("trained_steps", 0u), ingest.value("accepted_steps", 0u));
  // metrics.csv: one row per update, in order, across the resume.
  const std::vector<Row> rows = Metrics();
  ASSERT_GE(rows.size(), 20u);
  for (size_t i = 1; i < rows.size(); ++i) {
    ASSERT_EQ(rows[i].update, rows[i - 1].update + 1) << "metrics row " << i;
    ASSERT_GT(rows[i].agent_steps, rows[i - 1].agent_steps) << "metrics row " << i;
  }
  EXPECT_EQ(rows.back().agent_steps, ingest.value("agent_steps", 0u));
  // Memory: within a life, the learner's RSS grows by at most 16 MiB once warm.
  for (const Life* life : {&first, &second}) {
    ASSERT_GE(life->rss_mib.size(), 10u) << "too few RSS samples";
    const double low = life->rss_mib.front(), high = *std::max_element(life->rss_mib.begin(), life->rss_mib.end());
    std::printf("soak: learner RSS %.1f MiB warm, at most %.1f MiB (+%.1f) over %zu samples\n", low, high, high - low,
                life->rss_mib.size());
    EXPECT_LE(high - low, 16.0);
  }

  // The same seed without faults, to the same agent-steps.
  const std::string faulted_dir = run_dir_;
  const uint64_t steps = rows.back().agent_steps;
  run_dir_ = (dir_ / "clean").string();
  StartLearner(steps);
  StartAllWorkers();
  ASSERT_TRUE(learner_.WaitFor(seconds(static_cast<int>(3 * total_s + 60)))) << "the fault-free run did not finish";
  EXPECT_TRUE(ExitedCleanly(*learner_.status()));
  workers_.clear();
  const std::vector<double> risks = PairedRisks(faulted_dir, run_dir_);
  ASSERT_EQ(risks.size(), 4u);
  const double untrained = rows.front().bayes_risk;
  std::printf("soak: held-out Bayes risk, faulted %.4f, fault-free %.4f, difference %+.4f +- %.4f (first batch %.4f)\n",
              risks[0], risks[1], risks[2], risks[3], untrained);
  // Two distributed runs of one seed differ by their episode streams by more than the
  // evaluation's noise (docs/reliability.md), so the faulted team must have gained at least
  // half what the fault-free one did over the first batch's policy.
  EXPECT_GT(untrained - risks[1], 0.05) << "the fault-free run did not learn: nothing to compare";
  EXPECT_GE(untrained - risks[0], 0.5 * (untrained - risks[1]));
}

}  // namespace
}  // namespace marla
