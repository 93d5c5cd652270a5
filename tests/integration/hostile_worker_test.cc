// A hostile worker beside an honest one: it joins properly, answers each Grant with the granted
// policy version and the next sequence number, and sends batches of the right shape whose
// values lie, one kind of lie at a time. The learner must refuse each with its reason and keep
// training as if the attacker were not there.
#include "tests/integration/hostile_worker.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <thread>

#include "env/config.h"
#include "evaluation/eval_stats.h"
#include "learner/ppo_learner.h"
#include "policies/actor_policy.h"
#include "policies/observation_model.h"
#include "process/checkpoint_file.h"
#include "process/subprocess.h"
#include "tests/test_util.h"
#include "wire/wire.h"

namespace marla {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;
using std::chrono::seconds;

// No validation: best.ckpt follows the batches' moving average, which forged sums could pin.
// worker_timeout_ms is long enough that building the 200,000-step poison on a loaded machine
// does not get the attacker's session dropped (its batch would then be refused as no_grant).
constexpr char kConfig[] = R"(
name: "hostile-test"
seed: 9
env { num_processes: 5 sampling_cost: 0.01 messages: LAST_ACTION }
ppo { batch_steps: 2000 rollout_envs: 16 }
runtime { worker_timeout_ms: 10000 heartbeat_ms: 200 straggler_ms: 500 checkpoint_every: 2 }
)";
constexpr uint64_t kSteps = 120'000;

using marla::testing::WaitUntil;

class HostileWorkerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("marla-hostile-" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    config_path_ = (dir_ / "config.textproto").string();
    std::ofstream(config_path_) << kConfig;
  }
  void TearDown() override {
    if (HasFailure()) {
      for (const char* log : {"attacked-learner.log", "clean-learner.log"}) {
        std::ifstream in(dir_ / log);
        std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        std::cerr << "==== " << log << "\n" << text.substr(text.size() > 4000 ? text.size() - 4000 : 0);
      }
    }
    worker_ = ChildProcess();
    learner_ = ChildProcess();
    fs::remove_all(dir_);
  }

  // A learner and one honest worker on a new run directory; returns the endpoint.
  std::string Start(const std::string& run) {
    run_dir_ = (dir_ / run).string();
    learner_ = ChildProcess::Spawn({std::string(MARLA_BIN_DIR) + "/marla-learner", "--bind", "tcp://127.0.0.1:0",
                                    "--run-dir", run_dir_, "--steps", std::to_string(kSteps), "--config", config_path_},
                                   (dir_ / (run + "-learner.log")).string());
    const fs::path endpoint_file = fs::path(run_dir_) / "endpoint";
    EXPECT_TRUE(WaitUntil([&] { return fs::exists(endpoint_file) || !learner_.running(); }, seconds(30)));
    std::string endpoint;
    std::ifstream(endpoint_file) >> endpoint;
    worker_ = ChildProcess::Spawn(
        {std::string(MARLA_BIN_DIR) + "/marla-worker", "--learner", endpoint, "--id", "honest", "--envs", "16"},
        (dir_ / (run + "-worker.log")).string());
    return endpoint;
  }
  bool Finish() {
    const bool exited = learner_.WaitFor(seconds(150));
    worker_.WaitFor(seconds(10));
    return exited && learner_.status() && ExitedCleanly(*learner_.status());
  }

  nlohmann::json Ingest() const {
    std::ifstream in(fs::path(run_dir_) / "ingest.json");
    try {
      return nlohmann::json::parse(in);
    } catch (const std::exception&) {
      return nlohmann::json::object();  // replaced atomically: only "not written yet"
    }
  }
  uint64_t Rejected(const nlohmann::json& ingest, const std::string& reason) const {
    return ingest.value("rejected", nlohmann::json::object()).value(reason, uint64_t{0});
  }
  uint64_t AcceptedFrom(const nlohmann::json& ingest, const std::string& name) const {
    for (const auto& w : ingest.value("workers", nlohmann::json::array())) {
      if (w.value("name", "") == name) return w.value("accepted_batches", uint64_t{0});
    }
    return 0;
  }

  EvalSummary EvaluateActor(const ActorWeights& weights, const EnvSpec& spec) const {
    ActorPolicy policy(std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(weights)),
                       WithObservationModel(spec), false, 777, "actor");
    EvalOptions options;
    options.episodes = 20000;
    options.seed = 777;
    return Evaluate(spec, policy, options);
  }

  fs::path dir_;
  std::string config_path_, run_dir_;
  ChildProcess learner_, worker_;
};

struct Poison {
  const char* what;
  const char* reason;  // "" for the honest batch, which must be accepted
  std::function<void(TrajectoryBatch&)> mutate;
};

TEST_F(HostileWorkerTest, EveryPoisonedBatchIsRefusedWithItsReasonAndTrainingGoesOn) {
  const std::string endpoint = Start("attacked");
  ASSERT_TRUE(WaitUntil([&] { return Ingest().value("updates", 0u) >= 2; }, seconds(60)));
  // The honest worker is frozen while the poisons go in: otherwise it can spend the run's budget
  // before the last poison is sent (on a loaded machine the attacker's rounds are slow). Thawed,
  // it rejoins and finishes the budget.
  worker_.Signal(SIGSTOP);
  HostileWorker attacker(endpoint, "attacker", seconds(10));
  auto on_8_steps = [](std::vector<float>& values, float v) {
    for (size_t i = 0; i < 8 && i < values.size(); ++i) values[i] = v;
  };
  const int obs = attacker.spec().observation_size();
  const std::vector<Poison> poisons = {
      {"an honest batch", "", [](TrajectoryBatch&) {}},
      {"log_prob -1e30", "log_prob_out_of_range", [&](TrajectoryBatch& b) { on_8_steps(b.log_prob, -1e30f); }},
      {"reward +3e38", "reward_out_of_range", [&](TrajectoryBatch& b) { on_8_steps(b.reward, 3e38f); }},
      {"reward -3e38", "reward_out_of_range", [&](TrajectoryBatch& b) { on_8_steps(b.reward, -3e38f); }},
      {"observation 1e30", "observation_out_of_range",
       [&](TrajectoryBatch& b) {
         for (int t = 0; t < 8; ++t) b.observation[t * obs] = 1e30f;
       }},
      {"reward +1e18", "reward_out_of_range", [&](TrajectoryBatch& b) { on_8_steps(b.reward, 1e18f); }},
      {"reward -1e18", "reward_out_of_range", [&](TrajectoryBatch& b) { on_8_steps(b.reward, -1e18f); }},
      {"log_prob 0 everywhere", "not_behaviour_policy",
       [](TrajectoryBatch& b) { std::fill(b.log_prob.begin(), b.log_prob.end(), 0.0f); }},
      {"bayes_risk_sum -1e308", "forged_episode_sums", [](TrajectoryBatch& b) { b.bayes_risk_sum = -1e308; }},
      {"wrong_sum -1e308", "forged_episode_sums", [](TrajectoryBatch& b) { b.wrong_sum = -1e308; }},
      {"samples_sum -1e308", "forged_episode_sums", [](TrajectoryBatch& b) { b.samples_sum = -1e308; }},
      {"episodes 1", "forged_episode_sums", [](TrajectoryBatch& b) { b.episodes = 1; }},
      {"another anomaly for every episode", "inconsistent_episode",
       [](TrajectoryBatch& b) {
         for (int32_t& h : b.anomaly) h = (h + 1) % 5;
       }},
      {"200,000 steps for a small grant", "oversized",
       [](TrajectoryBatch& b) {
         const TrajectoryBatch one = b;
         while (b.steps() < 200'000) b.Append(one);
       }},
  };
  for (const Poison& poison : poisons) {
    // A batch can go stale (an update happened between our grant and its arrival): then it was
    // neither accepted nor refused, and the same poison is sent again on the next grant.
    bool settled = false;
    const auto deadline = Clock::now() + seconds(60);
    while (!settled && Clock::now() < deadline) {
      ASSERT_TRUE(attacker.WaitForGrant(seconds(20))) << poison.what << ": no grant";
      TrajectoryBatch batch = attacker.CollectHonestly();
      poison.mutate(batch);
      const nlohmann::json before = Ingest();
      attacker.Send(ToWire(batch, 0));
      const std::string reason = poison.reason;
      auto outcome = [&](const nlohmann::json& now) {
        if (AcceptedFrom(now, "attacker") > AcceptedFrom(before, "attacker")) return std::string("accepted");
        if (!reason.empty() && Rejected(now, reason) > Rejected(before, reason)) return reason;
        if (now.value("stale_batches", 0u) > before.value("stale_batches", 0u)) return std::string("stale");
        return std::string();
      };
      std::string got;
      ASSERT_TRUE(WaitUntil([&] { return !(got = outcome(Ingest())).empty(); }, seconds(20)))
          << poison.what << ": neither accepted nor refused as " << reason << ": " << Ingest().dump();
      if (got == "stale") continue;
      EXPECT_EQ(got, reason.empty() ? "accepted" : reason) << poison.what;
      settled = true;
    }
    EXPECT_TRUE(settled) << poison.what << ": always stale";
    ASSERT_TRUE(learner_.running()) << "the learner died after " << poison.what;
  }
  worker_.Signal(SIGCONT);
  const uint64_t updates = Ingest().value("updates", 0u);
  ASSERT_TRUE(Finish()) << "the attacked learner did not finish its budget cleanly";
  EXPECT_GT(Ingest().value("updates", 0u), updates);
  EXPECT_EQ(Ingest().value("dropped_updates", 1u), 0u);

  // Every metrics row is finite and a Bayes risk the scenario can have; best.ckpt's bar too.
  const auto rows = marla::testing::ReadCsvRows(fs::path(run_dir_) / "metrics.csv");
  ASSERT_GE(rows.size(), kSteps / 4000);  // batches overshoot 2,000 steps by the episodes in flight
  for (const auto& row : rows) {
    const double risk = std::stod(row[4]), error = std::stod(row[5]), value_loss = std::stod(row[8]),
                 kl = std::stod(row[9]);
    EXPECT_TRUE(risk >= 0 && risk <= 2.0 + 0.01 * 2 * 300) << "update " << row[0] << " risk " << risk;
    EXPECT_TRUE(error >= 0 && error <= 1) << "update " << row[0] << " error rate " << error;
    EXPECT_TRUE(std::isfinite(value_loss) && value_loss < 100) << "update " << row[0] << " value loss " << value_loss;
    EXPECT_TRUE(std::isfinite(kl)) << "update " << row[0];
  }
  const Checkpoint best = ReadCheckpoint((fs::path(run_dir_) / "best.ckpt").string());
  EXPECT_TRUE(best.best_bayes_risk() >= 0 && best.best_bayes_risk() < 10) << best.best_bayes_risk();
  const Checkpoint attacked = ReadCheckpoint((fs::path(run_dir_) / "final.ckpt").string());

  // The same run without the attacker.
  Start("clean");
  ASSERT_TRUE(Finish());
  const Checkpoint clean = ReadCheckpoint((fs::path(run_dir_) / "final.ckpt").string());

  // Both trained as much: each final policy, on the same 20,000 held-out episodes, against
  // each other and against the untrained actor both started from.
  const ExperimentConfig config = ParseExperimentConfig(kConfig, "<test>");
  const EnvSpec spec = MakeEnvSpec(config.env());
  PpoLearner untrained(spec, ValidatedPpoConfig(config.ppo()), config.seed());
  const EvalSummary start = EvaluateActor(untrained.ExportActor(), spec);
  const EvalSummary with_attacker = EvaluateActor(attacked.actor(), spec);
  const EvalSummary without = EvaluateActor(clean.actor(), spec);
  const MeanCi paired = PairedDifference(with_attacker, without);
  std::cerr << "Bayes risk: untrained " << start.bayes_risk.mean << ", attacked run " << with_attacker.bayes_risk.mean
            << " ± " << with_attacker.bayes_risk.ci95 << ", clean run " << without.bayes_risk.mean << " ± "
            << without.bayes_risk.ci95 << ", attacked - clean " << paired.mean << " ± " << paired.ci95 << "\n";
  const double gained = start.bayes_risk.mean - without.bayes_risk.mean;
  ASSERT_GT(gained, 5 * without.bayes_risk.ci95) << "the clean run did not learn: the comparison says nothing";
  // Two distributed runs differ by their episode streams, so their policies differ by more than
  // the evaluation's noise; what the attacker must not do is take the learning away.
  EXPECT_LT(with_attacker.bayes_risk.mean, start.bayes_risk.mean - 0.5 * gained);
}

}  // namespace
}  // namespace marla
