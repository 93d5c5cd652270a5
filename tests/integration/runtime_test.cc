// The distributed runtime with real processes on loopback: marla-learner and marla-worker
// started as children, killed with SIGKILL, restarted; a hostile client in the test itself.
// Every wait is a condition polled against a deadline.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <sstream>
#include <thread>
#include <zmq.hpp>

#include "process/checkpoint_file.h"
#include "process/subprocess.h"
#include "tests/integration/cluster_fixture.h"
#include "tests/integration/fault_proxy.h"
#include "tests/test_util.h"
#include "wire/wire.h"

namespace marla {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using marla::testing::WaitUntil;
using std::chrono::milliseconds;
using std::chrono::seconds;

// Small and fast: M = 5, short batches, quick timeouts, a checkpoint (and a validation on 200
// episodes) every 2 updates.
constexpr char kConfig[] = R"(
name: "runtime-test"
seed: 5
env { num_processes: 5 sampling_cost: 0.01 messages: LAST_ACTION }
ppo { batch_steps: 2000 rollout_envs: 16 }
runtime { worker_timeout_ms: 2000 heartbeat_ms: 200 straggler_ms: 500 checkpoint_every: 2 keep_checkpoints: 3
          validation_episodes: 200 }
)";

class RuntimeTest : public ClusterTest {
 protected:
  RuntimeTest() : ClusterTest(kConfig) {}
};

TEST_F(RuntimeTest, TwoWorkersTrainTogether) {
  StartLearner(400000);
  StartWorker("alpha");
  StartWorker("beta");
  ASSERT_TRUE(learner_.WaitFor(seconds(150))) << "training did not finish in time";
  EXPECT_TRUE(ExitedCleanly(*learner_.status())) << DescribeWaitStatus(*learner_.status());
  for (auto& [name, w] : workers_) {
    ASSERT_TRUE(w.WaitFor(seconds(10))) << name << " did not stop after the learner's shutdown";
    EXPECT_TRUE(ExitedCleanly(*w.status())) << name << ": " << DescribeWaitStatus(*w.status());
  }
  const nlohmann::json ingest = Ingest();
  EXPECT_GE(ingest.value("agent_steps", 0u), 400000u);
  EXPECT_EQ(ingest.value("agent_steps", 0u), ingest.value("trained_steps", 0u));
  EXPECT_TRUE(ingest["rejected"].empty()) << ingest.dump();
  // SYNC: an update waits for every grant of its version, so no batch is left to go stale.
  // (Dropping the slower worker's batch would drop the batches with the longest episodes.)
  EXPECT_EQ(ingest.value("stale_batches", 1u), 0u) << ingest.dump();
  for (const char* name : {"alpha", "beta"}) {
    const nlohmann::json w = WorkerEntry(name, false);  // departed with a Goodbye
    ASSERT_FALSE(w.is_null()) << name << " missing from " << ingest.dump();
    EXPECT_GT(w.value("accepted_steps", 0u), 20000u) << name;
  }
  const std::vector<Row> rows = Metrics();
  ASSERT_GE(rows.size(), 30u);
  EXPECT_EQ(ingest.value("policy_version", 0u), rows.back().update);
  EXPECT_EQ(rows.back().workers, 2);
  // A validation at every checkpoint, and best.ckpt is the last one flagged best.
  const auto validations = Validations();
  ASSERT_EQ(validations.size(), rows.back().update / 2);
  uint64_t last_best = 0;
  for (size_t i = 0; i < validations.size(); ++i) {
    EXPECT_EQ(validations[i].first, 2 * (i + 1));
    if (validations[i].second) last_best = validations[i].first;
  }
  EXPECT_EQ(ReadCheckpoint((fs::path(run_dir_) / "best.ckpt").string()).updates(), last_best);
  // Learning: the last ten batches beat the first ten. A batch (~90 episodes, per-episode sd
  // of the team cost ≈ 0.8) has a standard error of ≈ 0.085, a mean of ten ≈ 0.027, the
  // difference of two such means ≈ 0.038: the 0.1 margin is over 2.5 of those, and the gap
  // measured in runs of this test was 0.3–0.4.
  double first = 0, last = 0;
  for (int i = 0; i < 10; ++i) {
    first += rows[i].bayes_risk / 10;
    last += rows[rows.size() - 1 - i].bayes_risk / 10;
  }
  EXPECT_LT(last, first - 0.1) << "first ten " << first << ", last ten " << last;
}

// SYNC with one worker's link slower than the other's: the fast worker's batch (64
// environments' complete episodes) completes each update on its own, and the update waits (up
// to straggler_ms, 500 here) for the slow worker's, 60 ms behind each way, which is trained on
// and never dropped as stale. Without the wait most runs see stale batches (the slow batch
// misses the learner's 50 ms drain); SessionTableTest pins the rule itself.
TEST_F(RuntimeTest, ASlowWorkersBatchesAreTrainedOnNotDroppedAsStale) {
  StartLearner(40000);
  const int learner_port = std::stoi(endpoint_.substr(endpoint_.rfind(':') + 1));
  FaultProxy proxy(learner_port, /*seed=*/7);
  proxy.SetMode(FaultProxy::Mode::kDelay, 60);  // each way
  StartWorker("fast", {"--envs", "64"});
  StartWorker("slow", {}, {}, proxy.endpoint());
  ASSERT_TRUE(learner_.WaitFor(seconds(150))) << "training did not finish in time";
  EXPECT_TRUE(ExitedCleanly(*learner_.status())) << DescribeWaitStatus(*learner_.status());
  const nlohmann::json ingest = Ingest();
  EXPECT_EQ(ingest.value("stale_batches", 1u), 0u) << ingest.dump();
  uint64_t slow_batches = 0;  // its Goodbye may not cross the slow link before the learner ends
  for (const auto& w : ingest.value("workers", nlohmann::json::array())) {
    if (w.value("name", "") == "slow") slow_batches += w.value("accepted_batches", uint64_t{0});
  }
  EXPECT_GT(slow_batches, 0u) << ingest.dump();
  EXPECT_EQ(ingest.value("agent_steps", 0u), ingest.value("trained_steps", 0u));
}

// Validations that take longer than the worker's --learner-timeout-ms: while the learner
// validates it reads nothing, so without its KeepAlive the worker would rebuild its socket and
// join again, and the learner would drop the old session as silent.
TEST_F(RuntimeTest, AValidationLongerThanTheWorkersTimeoutKeepsItsSession) {
  // An untrained actor that almost never stops, sampling its actions, plays its validation
  // episodes to the horizon: 150,000 episodes of 2 agents x 20 steps take seconds.
  std::ofstream(config_path_, std::ios::trunc) << R"(
name: "runtime-test-long-validation"
seed: 5
env { num_processes: 5 sampling_cost: 0.01 horizon: 20 messages: LAST_ACTION }
ppo { batch_steps: 2000 rollout_envs: 16 initial_stop_probability: 0.0001 }
runtime { checkpoint_every: 1 validation_episodes: 150000 validation_greedy: false }
)";
  StartLearner(6000);
  StartWorker("alpha", {"--learner-timeout-ms", "1000"});
  ASSERT_TRUE(learner_.WaitFor(seconds(150))) << "training did not finish in time";
  EXPECT_TRUE(ExitedCleanly(*learner_.status())) << DescribeWaitStatus(*learner_.status());
  ASSERT_GE(Validations().size(), 2u);
  // The test means something only if a validation outlasts the worker's timeout: the wall time
  // between two updates holds a validation.
  std::vector<double> wall;
  for (const auto& f : marla::testing::ReadCsvRows(fs::path(run_dir_) / "metrics.csv")) wall.push_back(std::stod(f[3]));
  double longest = 0;
  for (size_t i = 1; i < wall.size(); ++i) longest = std::max(longest, wall[i] - wall[i - 1]);
  EXPECT_GT(longest, 2.0) << "no validation was long enough to test the keep-alive";
  const nlohmann::json ingest = Ingest();
  EXPECT_EQ(ingest.value("sessions_joined", 0u), 1u) << ingest.dump();
  EXPECT_EQ(ingest.value("sessions_timed_out", 1u), 0u) << ingest.dump();
  EXPECT_EQ(ingest.value("agent_steps", 0u), ingest.value("trained_steps", 1u)) << ingest.dump();
}

TEST_F(RuntimeTest, KilledWorkerIsDroppedAndARestartedOneRejoinsWithCurrentWeights) {
  StartLearner(50'000'000);
  ChildProcess& alpha = StartWorker("alpha");
  StartWorker("beta");
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= 3; }, seconds(60)));
  alpha.Signal(SIGKILL);
  ASSERT_TRUE(alpha.WaitFor(seconds(5)));
  const uint64_t updates_at_kill = IngestValue("updates");
  // The learner notices within the worker timeout (2 s) and trains on with beta alone.
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("sessions_timed_out") >= 1; }, seconds(10)));
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= updates_at_kill + 5; }, seconds(60)));
  const uint64_t version_at_restart = IngestValue("policy_version");
  StartWorker("alpha");
  ASSERT_TRUE(WaitUntil(
      [&] {
        const auto w = WorkerEntry("alpha", true);
        return !w.is_null() && w.value("accepted_steps", 0u) > 0;
      },
      seconds(30)));
  // SYNC mode accepts only data made with the current weights, so accepted steps prove that the
  // new worker received them; it joined at the version current then.
  EXPECT_GE(WorkerEntry("alpha", true).value("joined_version", 0u), version_at_restart);
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(15)));
  EXPECT_TRUE(ExitedCleanly(*learner_.status())) << DescribeWaitStatus(*learner_.status());
  EXPECT_TRUE(fs::exists(fs::path(run_dir_) / "final.ckpt"));
  for (auto& [name, w] : workers_) {
    ASSERT_TRUE(w.WaitFor(seconds(10))) << name;
    EXPECT_TRUE(ExitedCleanly(*w.status())) << name << ": " << DescribeWaitStatus(*w.status());
  }
}

TEST_F(RuntimeTest, KilledLearnerResumesAndWorkersCarryOnWithoutCountingTwice) {
  StartLearner(50'000'000);
  const std::string endpoint = endpoint_;
  StartWorker("alpha");
  StartWorker("beta");
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= 5; }, seconds(60)));
  learner_.Signal(SIGKILL);
  ASSERT_TRUE(learner_.WaitFor(seconds(5)));
  std::string checkpoint_path;
  const Checkpoint checkpoint = ReadLatestCheckpoint(run_dir_, &checkpoint_path);
  ASSERT_GE(checkpoint.updates(), 4u);

  // Without a learner the workers wait without spinning: well under half a core each.
  std::map<std::string, double> cpu;
  for (auto& [name, w] : workers_) cpu[name] = CpuSeconds(w.pid());
  std::this_thread::sleep_for(seconds(2));
  for (auto& [name, w] : workers_) {
    ASSERT_TRUE(w.running()) << name << " gave up";
    EXPECT_LT(CpuSeconds(w.pid()) - cpu[name], 0.5) << name << " spins while the learner is down";
  }

  StartLearner(50'000'000, endpoint, /*resume=*/true);
  // Both workers rejoin the new learner by themselves, and training continues from the checkpoint.
  ASSERT_TRUE(WaitUntil(
      [&] { return IngestValue("sessions_joined") >= 2 && IngestValue("updates") >= checkpoint.updates() + 4; },
      seconds(60)))
      << Ingest().dump();
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(15)));
  EXPECT_TRUE(ExitedCleanly(*learner_.status()));
  const nlohmann::json ingest = Ingest();
  // The ledger: every agent-step counted is one the checkpoint had or one this learner trained
  // on; nothing sent to the dead learner was counted again.
  EXPECT_EQ(ingest.value("agent_steps", 0u), checkpoint.agent_steps() + ingest.value("trained_steps", 0u));
  // What the workers still held for the dead learner's sessions was refused, not counted.
  EXPECT_GE(ingest["rejected"].value("unknown_session", 0u), 1u) << ingest.dump();
  const std::vector<Row> rows = Metrics();
  for (size_t i = 1; i < rows.size(); ++i) {
    EXPECT_EQ(rows[i].update, rows[i - 1].update + 1) << "metrics row " << i;
    EXPECT_GT(rows[i].agent_steps, rows[i - 1].agent_steps) << "metrics row " << i;
  }
  EXPECT_EQ(rows.back().agent_steps, ingest.value("agent_steps", 0u));
  // validation.csv, too, continues from the checkpoint without repeating an update.
  const auto validations = Validations();
  ASSERT_FALSE(validations.empty());
  for (size_t i = 0; i < validations.size(); ++i) EXPECT_EQ(validations[i].first, 2 * (i + 1)) << "row " << i;
}

TEST_F(RuntimeTest, AKilledLearnerRankStopsTheRunWhichResumesWithAnotherNumberOfRanks) {
  // No periodic checkpoints in this run: what the resume finds is rank 0's final checkpoint.
  std::string config = config_text_;
  const std::string every = "checkpoint_every: 2 ";
  ASSERT_NE(config.find(every), std::string::npos);
  config.replace(config.find(every), every.size(), "checkpoint_every: 100000 ");
  std::ofstream(config_path_, std::ios::trunc) << config;
  const std::string store = "file:" + (dir_ / "ranks.store").string();
  ChildProcess rank1 = ChildProcess::Spawn({std::string(MARLA_BIN_DIR) + "/marla-learner", "--ranks", "2", "--rank",
                                            "1", "--rendezvous", store, "--rank-timeout-s", "10"},
                                           (dir_ / "rank1.log").string());
  StartLearner(50'000'000, "tcp://127.0.0.1:0", false,
               {"--ranks", "2", "--rank", "0", "--rendezvous", store, "--rank-timeout-s", "10"});
  const std::string endpoint = endpoint_;
  StartWorker("alpha");
  // Past update 10 the ranks have compared their parameters once (learner/learner_rank.h).
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= 12; }, seconds(90))) << Ingest().dump();
  ASSERT_TRUE(rank1.running()) << "rank 1 ended early: " << DescribeWaitStatus(*rank1.status());
  rank1.Signal(SIGKILL);
  const auto killed = Clock::now();
  ASSERT_TRUE(learner_.WaitFor(seconds(20))) << "rank 0 went on without rank 1";
  const double stopped_after = std::chrono::duration<double>(Clock::now() - killed).count();
  EXPECT_EQ(WEXITSTATUS(*learner_.status()), 1) << DescribeWaitStatus(*learner_.status());
  std::ifstream log(dir_ / "learner.log");
  const std::string text((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("learner ranks:"), std::string::npos) << text;
  EXPECT_NE(text.find("--resume"), std::string::npos) << text;
  std::printf("rank 0 stopped %.2f s after rank 1 was killed\n", stopped_after);
  // Rank 0 kept every update it made in a final checkpoint, not only the last periodic one.
  const Checkpoint checkpoint = ReadLatestCheckpoint(run_dir_);
  ASSERT_GE(checkpoint.updates(), 10u);
  ASSERT_TRUE(std::filesystem::exists(std::filesystem::path(run_dir_) / "final.ckpt"));
  const std::vector<Row> before = Metrics();
  ASSERT_FALSE(before.empty());
  EXPECT_EQ(checkpoint.updates(), before.back().update) << "updates lost with the rank";

  // One rank now: the run continues from its checkpoint, the rows consecutive.
  StartLearner(50'000'000, endpoint, /*resume=*/true);
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= checkpoint.updates() + 4; }, seconds(60)))
      << Ingest().dump();
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(15)));
  EXPECT_TRUE(ExitedCleanly(*learner_.status()));
  const std::vector<Row> rows = Metrics();
  ASSERT_GE(rows.size(), checkpoint.updates() + 4);
  for (size_t i = 1; i < rows.size(); ++i) EXPECT_EQ(rows[i].update, rows[i - 1].update + 1) << "metrics row " << i;
}

TEST_F(RuntimeTest, GarbageFromTheNetworkIsCountedAndNeverTrainedOn) {
  StartLearner(50'000'000);
  StartWorker("honest");
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= 2; }, seconds(60)));

  zmq::context_t context(1);
  zmq::socket_t client(context, zmq::socket_type::dealer);
  client.set(zmq::sockopt::linger, 0);
  client.connect(endpoint_);
  std::mt19937 rng(17);
  int sent = 0;
  auto send = [&](const std::string& bytes) {
    client.send(zmq::buffer(bytes), zmq::send_flags::none);
    ++sent;
  };
  for (int i = 0; i < 30; ++i) {  // random bytes of random lengths
    std::string bytes(1 + rng() % 2000, '\0');
    for (auto& c : bytes) c = static_cast<char>(rng());
    send(bytes);
  }
  send("");  // an empty frame
  WorkerEnvelope wrong_version;
  wrong_version.set_protocol_version(99);
  wrong_version.mutable_heartbeat();
  send(wrong_version.SerializeAsString());
  WorkerEnvelope stranger;
  stranger.set_session(12345);
  stranger.mutable_heartbeat();
  send(Serialize(stranger));
  // Two body frames in one message.
  client.send(zmq::buffer(std::string("a")), zmq::send_flags::sndmore);
  client.send(zmq::buffer(std::string("b")), zmq::send_flags::none);
  ++sent;

  // Join properly, then send poisoned batches on a valid session.
  WorkerEnvelope hello;
  hello.mutable_hello()->set_worker_name("poisoner");
  send(Serialize(hello));
  --sent;  // the Hello is accepted
  zmq::message_t reply;
  LearnerEnvelope answer;
  ASSERT_TRUE(WaitUntil(
      [&] {
        zmq::pollitem_t item{client.handle(), 0, ZMQ_POLLIN, 0};
        zmq::poll(&item, 1, milliseconds(50));
        if (!client.recv(reply, zmq::recv_flags::dontwait)) return false;
        return answer.ParseFromArray(reply.data(), static_cast<int>(reply.size())) && answer.has_assignment();
      },
      seconds(10)));
  const uint64_t session = answer.assignment().session();
  const int obs = 5 + 6;  // posterior (M) + one peer's message slots (M + stopped flag)
  auto batch = [&](uint64_t sequence) {
    WorkerEnvelope e;
    e.set_session(session);
    TrajectoryData* d = e.mutable_trajectories();
    d->set_sequence(sequence);
    d->set_policy_version(0);
    d->set_observation_width(obs);
    d->set_num_actions(6);
    d->set_num_agents(2);
    for (int i = 0; i < obs; ++i) d->add_observation(0.1f);
    for (int i = 0; i < 2 * obs; ++i) d->add_state(0.1f);
    d->set_legal(std::string(6, '\1'));
    d->add_action(5);
    d->add_agent(0);
    d->add_log_prob(-1.0f);
    d->add_reward(-1.0f);
    d->set_last(std::string(1, '\1'));
    d->set_episodes(1);
    return e;
  };
  WorkerEnvelope nan_batch = batch(1);
  nan_batch.mutable_trajectories()->set_observation(0, std::numeric_limits<float>::quiet_NaN());
  send(Serialize(nan_batch));
  WorkerEnvelope wrong_dims = batch(2);
  wrong_dims.mutable_trajectories()->set_observation_width(obs + 3);
  send(Serialize(wrong_dims));
  WorkerEnvelope huge = batch(3);  // 4 MB of observations that do not match one step
  for (int i = 0; i < 1'000'000; ++i) huge.mutable_trajectories()->add_observation(0.0f);
  send(Serialize(huge));
  WorkerEnvelope future = batch(4);
  future.mutable_trajectories()->set_policy_version(1'000'000);
  send(Serialize(future));
  WorkerEnvelope replay = batch(4);  // sequence 4 again
  send(Serialize(replay));
  std::string truncated = Serialize(batch(5));
  send(truncated.substr(0, truncated.size() / 2));
  // A frame over the learner's 64 MiB limit: ZeroMQ drops the connection before the learner
  // sees it, so it is not counted; the learner must simply carry on.
  {
    zmq::socket_t big(context, zmq::socket_type::dealer);
    big.set(zmq::sockopt::linger, 0);
    big.connect(endpoint_);
    big.send(zmq::buffer(std::string((size_t{65} << 20), 'x')), zmq::send_flags::none);
    std::this_thread::sleep_for(milliseconds(300));
  }

  auto rejected_total = [&] {
    uint64_t total = 0;
    const nlohmann::json rejected = Ingest().value("rejected", nlohmann::json::object());
    for (const auto& [reason, count] : rejected.items()) total += count.get<uint64_t>();
    return total;
  };
  ASSERT_TRUE(WaitUntil([&] { return rejected_total() >= static_cast<uint64_t>(sent); }, seconds(30)))
      << "sent " << sent << ", counters " << Ingest().dump();
  const nlohmann::json ingest = Ingest();
  EXPECT_EQ(rejected_total(), static_cast<uint64_t>(sent)) << ingest.dump();
  const auto& rejected = ingest["rejected"];
  // NaN, dims, huge, future: the first to arrive answers the poisoner's grant and is refused for
  // what it holds; the rest find no grant (or, re-granted, are refused for what they hold).
  EXPECT_EQ(rejected.value("invalid_batch", 0u) + rejected.value("no_grant", 0u) + rejected.value("oversized", 0u), 4u)
      << ingest.dump();
  EXPECT_EQ(rejected.value("duplicate", 0u), 1u) << ingest.dump();
  EXPECT_EQ(rejected.value("framing", 0u), 1u) << ingest.dump();
  EXPECT_EQ(rejected.value("unknown_session", 0u), 1u) << ingest.dump();
  EXPECT_GE(rejected.value("parse", 0u), 2u) << ingest.dump();  // at least the empty and the truncated frame
  const nlohmann::json poisoner = WorkerEntry("poisoner", std::nullopt);
  ASSERT_FALSE(poisoner.is_null());
  EXPECT_EQ(poisoner.value("accepted_steps", 1u), 0u);
  // Training is unaffected: it goes on, on the honest worker's data.
  const uint64_t updates = IngestValue("updates");
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= updates + 3; }, seconds(60)));
  ASSERT_TRUE(learner_.running());
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(15)));
  EXPECT_TRUE(ExitedCleanly(*learner_.status()));
}

// A worker repeats its Hello until an Assignment reaches it; a learner that reads the repeats
// together (busy at start-up) must answer them with one session, or the worker serves the first
// while the learner grants to the second and refuses the worker's first batch.
TEST_F(RuntimeTest, ARepeatedHelloIsAnsweredWithTheSessionItOpened) {
  StartLearner(50'000'000);
  zmq::context_t context(1);
  zmq::socket_t client(context, zmq::socket_type::dealer);
  client.set(zmq::sockopt::linger, 0);
  client.connect(endpoint_);
  auto hello = [&](uint64_t incarnation) {
    WorkerEnvelope e;
    e.mutable_hello()->set_worker_name("repeater");
    e.mutable_hello()->set_incarnation(incarnation);
    client.send(zmq::buffer(Serialize(e)), zmq::send_flags::none);
  };
  // The Assignments that come back (grants and other messages between them are skipped).
  auto assignments = [&](size_t count) {
    std::vector<Assignment> out;
    WaitUntil(
        [&] {
          zmq::message_t reply;
          zmq::pollitem_t item{client.handle(), 0, ZMQ_POLLIN, 0};
          zmq::poll(&item, 1, milliseconds(50));
          LearnerEnvelope answer;
          if (client.recv(reply, zmq::recv_flags::dontwait) &&
              answer.ParseFromArray(reply.data(), static_cast<int>(reply.size())) && answer.has_assignment()) {
            out.push_back(answer.assignment());
          }
          return out.size() >= count;
        },
        seconds(20));
    return out;
  };
  for (int i = 0; i < 3; ++i) hello(7);
  const std::vector<Assignment> repeats = assignments(3);
  ASSERT_EQ(repeats.size(), 3u);
  for (const Assignment& a : repeats) {
    EXPECT_EQ(a.session(), repeats[0].session());
    EXPECT_EQ(a.stream_seed(), repeats[0].stream_seed());
  }
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("repeated_hellos") >= 2; }, seconds(20))) << Ingest().dump();
  EXPECT_EQ(IngestValue("sessions_joined"), 1u) << Ingest().dump();

  // Another worker process on the same connection (another incarnation) is a new session.
  hello(8);
  const std::vector<Assignment> other = assignments(1);
  ASSERT_EQ(other.size(), 1u);
  EXPECT_NE(other[0].session(), repeats[0].session());
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("sessions_joined") == 2; }, seconds(20))) << Ingest().dump();
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(15)));
  EXPECT_TRUE(ExitedCleanly(*learner_.status()));
}

TEST_F(RuntimeTest, CurveAdmitsOnlyAllowListedWorkers) {
  const std::string keys = (dir_ / "keys").string(), allow = (dir_ / "allow").string();
  fs::create_directories(keys);
  fs::create_directories(allow);
  for (const char* name : {"learner", "good", "stranger"}) {
    ASSERT_TRUE(ExitedCleanly(RunMarla({"keygen", keys + "/" + name})));
  }
  EXPECT_EQ(fs::status(keys + "/good.secret").permissions() & fs::perms::group_read, fs::perms::none);
  EXPECT_FALSE(ExitedCleanly(RunMarla({"keygen", keys + "/good"})));  // never overwrites a key
  fs::copy_file(keys + "/good.public", allow + "/good.public");

  StartLearner(50'000'000, "tcp://127.0.0.1:0", false, {"--curve-secret", keys + "/learner.secret", "--allow", allow});
  StartWorker("good", {"--curve-secret", keys + "/good.secret", "--server-public", keys + "/learner.public"});
  StartWorker("stranger", {"--curve-secret", keys + "/stranger.secret", "--server-public", keys + "/learner.public"});
  StartWorker("plaintext");
  // A plain socket: its Hello never gets an answer, so it never sees weights or a config.
  zmq::context_t context(1);
  zmq::socket_t sniffer(context, zmq::socket_type::dealer);
  sniffer.set(zmq::sockopt::linger, 0);
  sniffer.connect(endpoint_);
  WorkerEnvelope hello;
  hello.mutable_hello()->set_worker_name("sniffer");
  sniffer.send(zmq::buffer(Serialize(hello)), zmq::send_flags::dontwait);

  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= 3; }, seconds(60))) << Ingest().dump();
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("zap_refused") >= 1; }, seconds(20))) << Ingest().dump();
  ASSERT_TRUE(WaitUntil([&] { return Ingest()["rejected"].value("handshake_failed", 0u) >= 1; }, seconds(20)))
      << Ingest().dump();
  const nlohmann::json ingest = Ingest();
  EXPECT_TRUE(ingest.value("curve", false));
  EXPECT_GT(WorkerEntry("good", true).value("accepted_steps", 0u), 0u) << ingest.dump();
  for (const char* name : {"stranger", "plaintext", "sniffer"}) {
    EXPECT_TRUE(WorkerEntry(name, std::nullopt).is_null()) << name << " joined: " << ingest.dump();
  }
  zmq::pollitem_t item{sniffer.handle(), 0, ZMQ_POLLIN, 0};
  zmq::poll(&item, 1, milliseconds(200));
  EXPECT_FALSE(item.revents & ZMQ_POLLIN) << "a plaintext socket received something";
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(15)));
  EXPECT_TRUE(ExitedCleanly(*learner_.status()));
}

TEST_F(RuntimeTest, KeysAndBindsThatWouldBeUnsafeAreRefusedAtStart) {
  const std::string keys = (dir_ / "keys").string();
  fs::create_directories(keys);
  ASSERT_TRUE(ExitedCleanly(RunMarla({"keygen", keys + "/learner"})));
  fs::permissions(keys + "/learner.secret",
                  fs::perms::owner_read | fs::perms::owner_write | fs::perms::group_read | fs::perms::others_read);
  auto learner_status = [&](const std::vector<std::string>& args, std::string* log_text) {
    std::vector<std::string> argv = {std::string(MARLA_BIN_DIR) + "/marla-learner",
                                     "--config",
                                     config_path_,
                                     "--run-dir",
                                     run_dir_,
                                     "--steps",
                                     "1000"};
    argv.insert(argv.end(), args.begin(), args.end());
    const std::string log = (dir_ / "refused.out").string();
    fs::remove(log);
    ChildProcess child = ChildProcess::Spawn(argv, log);
    EXPECT_TRUE(child.WaitFor(seconds(30)));
    std::ifstream in(log);
    log_text->assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    return child.status().value_or(-1);
  };
  std::string text;
  int status = learner_status(
      {"--bind", "tcp://127.0.0.1:0", "--curve-secret", keys + "/learner.secret", "--allow", keys}, &text);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 2) << DescribeWaitStatus(status);
  EXPECT_NE(text.find("readable by others"), std::string::npos) << text;
  status = learner_status({"--bind", "tcp://0.0.0.0:0"}, &text);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 2) << DescribeWaitStatus(status);
  EXPECT_NE(text.find("without CURVE keys"), std::string::npos) << text;
}

TEST_F(RuntimeTest, FrozenWorkerIsDroppedWithoutStallingAndRejoinsWhenThawed) {
  StartLearner(50'000'000);
  ChildProcess& frozen = StartWorker("frozen");
  StartWorker("busy");
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= 3; }, seconds(60)));
  frozen.Signal(SIGSTOP);
  const auto stopped_at = Clock::now();
  // Dropped within the worker timeout (2 s) plus a poll or two; training goes on meanwhile.
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("sessions_timed_out") >= 1; }, seconds(10)));
  const double detected_s = std::chrono::duration<double>(Clock::now() - stopped_at).count();
  EXPECT_LT(detected_s, 4.0);
  const uint64_t updates = IngestValue("updates");
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= updates + 5; }, seconds(30)));
  frozen.Signal(SIGCONT);
  // Thawed, its old session is refused and it joins again; nothing it made for the old session
  // was accepted after the drop (its old entry is frozen at what it had).
  const uint64_t old_accepted = WorkerEntry("frozen", false).value("accepted_steps", 0u);
  ASSERT_TRUE(WaitUntil(
      [&] {
        const auto w = WorkerEntry("frozen", true);
        return !w.is_null() && w.value("accepted_steps", 0u) > 0;
      },
      seconds(30)))
      << Ingest().dump();
  EXPECT_EQ(WorkerEntry("frozen", false).value("accepted_steps", 0u), old_accepted);
  std::cerr << "frozen worker detected after " << detected_s << " s\n";
  learner_.Signal(SIGTERM);
  const auto term_at = Clock::now();
  ASSERT_TRUE(learner_.WaitFor(seconds(15)));
  const double shutdown_s = std::chrono::duration<double>(Clock::now() - term_at).count();
  EXPECT_TRUE(ExitedCleanly(*learner_.status()));
  EXPECT_LT(shutdown_s, 5.0) << "SIGTERM to exit";
  std::cerr << "learner exit after SIGTERM: " << shutdown_s << " s\n";
}

TEST_F(RuntimeTest, WorkerChurnNeverStallsTrainingAndEveryRestartRejoins) {
  // Seeded schedule: every 2.5 s one of the two workers is SIGKILLed and restarted 0.5 s later.
  StartLearner(50'000'000);
  StartWorker("w0");
  StartWorker("w1");
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= 3; }, seconds(60)));
  const uint64_t steps_before = IngestValue("agent_steps");
  const auto churn_start = Clock::now();
  std::mt19937 rng(7);
  double worst_rejoin_s = 0;
  for (int round = 0; round < 5; ++round) {
    const std::string victim = "w" + std::to_string(rng() % 2);
    workers_[victim].Signal(SIGKILL);
    ASSERT_TRUE(workers_[victim].WaitFor(seconds(5)));
    std::this_thread::sleep_for(milliseconds(500));
    const uint64_t joined = IngestValue("sessions_joined");
    const auto restarted = Clock::now();
    StartWorker(victim);
    ASSERT_TRUE(WaitUntil([&] { return IngestValue("sessions_joined") > joined; }, seconds(5)))
        << victim << " did not rejoin within 5 s (round " << round << ")";
    worst_rejoin_s = std::max(worst_rejoin_s, std::chrono::duration<double>(Clock::now() - restarted).count());
    std::this_thread::sleep_for(milliseconds(2000));
  }
  const double churn_s = std::chrono::duration<double>(Clock::now() - churn_start).count();
  const double churn_rate = (IngestValue("agent_steps") - steps_before) / churn_s;
  // The same time without faults, for the ratio.
  const uint64_t calm_before = IngestValue("agent_steps");
  const auto calm_start = Clock::now();
  std::this_thread::sleep_for(seconds(8));
  const double calm_rate =
      (IngestValue("agent_steps") - calm_before) / std::chrono::duration<double>(Clock::now() - calm_start).count();
  // No stall: consecutive updates during the churn were never more than 2 s apart.
  std::ifstream in(fs::path(run_dir_) / "metrics.csv");
  std::string line;
  std::getline(in, line);
  double previous = -1, worst_gap = 0;
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string cell;
    for (int i = 0; i < 4 && std::getline(ss, cell, ','); ++i) {
    }
    const double wall = std::stod(cell);
    if (previous >= 0) worst_gap = std::max(worst_gap, wall - previous);
    previous = wall;
  }
  EXPECT_LT(worst_gap, 2.0) << "an update waited " << worst_gap << " s";
  EXPECT_GT(churn_rate, 0.5 * calm_rate) << "churn " << churn_rate << " vs calm " << calm_rate;
  EXPECT_EQ(Ingest()["rejected"].value("duplicate", 0u), 0u);
  std::cerr << "churn: throughput " << churn_rate << " vs " << calm_rate << " agent-steps/s without faults ("
            << 100 * churn_rate / calm_rate << "%), longest gap between updates " << worst_gap << " s, slowest rejoin "
            << worst_rejoin_s << " s\n";
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(15)));
}

TEST_F(RuntimeTest, AFloodingPeerDoesNotStarveTheWorkers) {
  StartLearner(50'000'000);
  StartWorker("honest");
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= 2; }, seconds(60)));
  std::atomic<bool> stop{false};
  std::atomic<uint64_t> flooded{0};
  std::thread flooder([&] {
    zmq::context_t context(1);
    zmq::socket_t socket(context, zmq::socket_type::dealer);
    socket.set(zmq::sockopt::linger, 0);
    socket.set(zmq::sockopt::sndhwm, 100000);
    socket.connect(endpoint_);
    const std::string junk(512, '\x07');
    while (!stop.load()) {
      if (socket.send(zmq::buffer(junk), zmq::send_flags::dontwait)) ++flooded;
    }
  });
  const uint64_t updates = IngestValue("updates");
  const bool progressed = WaitUntil([&] { return IngestValue("updates") >= updates + 5; }, seconds(60));
  stop = true;
  flooder.join();
  EXPECT_TRUE(progressed) << "training starved by a flood of " << flooded.load() << " messages";
  // The flooder spent its rejection budget (runtime.peer_rejects_per_s, 100) at once and was
  // quarantined: most of its messages were dropped unread, and all are counted against it.
  ASSERT_TRUE(WaitUntil([&] { return Ingest()["rejected"].value("rate_limited", 0u) > 1000u; }, seconds(10)))
      << Ingest().dump();
  const nlohmann::json ingest = Ingest();
  const auto& peers = ingest.value("peers", nlohmann::json::array());
  ASSERT_FALSE(peers.empty()) << ingest.dump();
  const nlohmann::json& worst = peers[0];
  EXPECT_EQ(worst.value("rejected", 0u), ingest["rejected"].value("parse", 0u)) << ingest.dump();
  EXPECT_EQ(worst.value("rate_limited", 0u), ingest["rejected"].value("rate_limited", 0u)) << ingest.dump();
  EXPECT_GT(worst.value("rate_limited", 0u), 10 * worst.value("rejected", 0u)) << "the quarantine did not hold";
  EXPECT_EQ(worst.value("address", ""), "127.0.0.1") << ingest.dump();
  for (size_t i = 1; i < peers.size(); ++i) {  // the honest worker's connection: nothing rejected
    EXPECT_EQ(peers[i].value("rejected", 1u) + peers[i].value("rate_limited", 1u), 0u) << peers[i].dump();
  }
  std::cerr << "flood: " << flooded.load() << " junk messages sent while 5 updates went through; "
            << worst.value("rejected", 0u) << " parsed and rejected, " << worst.value("rate_limited", 0u)
            << " dropped unread by the per-peer limit\n";
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(15)));
  EXPECT_TRUE(ExitedCleanly(*learner_.status()));
}

// A worker behind a TCP fault proxy, CURVE on, next to a worker connected directly. The proxy
// delays, blackholes, resets and corrupts the proxied worker's link in turn; after each fault
// the learner is alive, training has gone on, and the proxied worker trains again by itself.
// Under CURVE a corrupted byte fails authentication, so nothing corrupted reaches a decoder.
TEST_F(RuntimeTest, ALinkThatDelaysBlackholesResetsAndCorruptsNeverHurtsTraining) {
  const std::string keys = (dir_ / "keys").string(), allow = (dir_ / "allow").string();
  fs::create_directories(keys);
  fs::create_directories(allow);
  for (const char* name : {"learner", "direct", "proxied"}) {
    ASSERT_TRUE(ExitedCleanly(RunMarla({"keygen", keys + "/" + name})));
    if (std::string(name) != "learner") fs::copy_file(keys + "/" + name + ".public", allow + "/" + name + ".public");
  }
  StartLearner(50'000'000, "tcp://127.0.0.1:0", false, {"--curve-secret", keys + "/learner.secret", "--allow", allow});
  const int learner_port = std::stoi(endpoint_.substr(endpoint_.rfind(':') + 1));
  FaultProxy proxy(learner_port, /*seed=*/31);
  auto curve = [&](const std::string& name) {
    return std::vector<std::string>{"--curve-secret", keys + "/" + name + ".secret", "--server-public",
                                    keys + "/learner.public"};
  };
  StartWorker("direct", curve("direct"));
  StartWorker("proxied", curve("proxied"), {}, proxy.endpoint());
  // Steps accepted from the proxied worker over all its sessions.
  auto proxied_steps = [&] {
    uint64_t total = 0;
    for (const auto& w : Ingest().value("workers", nlohmann::json::array())) {
      if (w.value("name", "") == "proxied") total += w.value("accepted_steps", uint64_t{0});
    }
    return total;
  };
  // ingest.json is rewritten about every second; `before` must come from a write made after
  // the fault, or steps accepted before it would count as recovery.
  auto trains_again = [&](const char* fault, double* seconds_taken) {
    const auto healed = Clock::now();
    const double written = Ingest().value("wall_seconds", 0.0);
    EXPECT_TRUE(WaitUntil([&] { return Ingest().value("wall_seconds", 0.0) > written; }, seconds(10)));
    const uint64_t before = proxied_steps();
    const bool ok = WaitUntil([&] { return proxied_steps() > before; }, seconds(30));
    *seconds_taken = std::chrono::duration<double>(Clock::now() - healed).count();
    EXPECT_TRUE(ok) << "the proxied worker did not train again after the " << fault << ": " << Ingest().dump();
    return ok;
  };
  auto training_goes_on = [&](const char* fault) {
    const uint64_t updates = IngestValue("updates");
    EXPECT_TRUE(WaitUntil([&] { return IngestValue("updates") >= updates + 2; }, seconds(30)))
        << "training stalled during the " << fault;
    ASSERT_TRUE(learner_.running()) << "the learner died during the " << fault;
  };
  double seconds_taken = 0;
  ASSERT_TRUE(trains_again("start", &seconds_taken));

  proxy.SetMode(FaultProxy::Mode::kDelay, 150);  // 150 ms each way
  training_goes_on("delay");
  double delay_s = 0;
  trains_again("delay", &delay_s);

  proxy.SetMode(FaultProxy::Mode::kBlackhole);  // longer than runtime.worker_timeout_ms (2 s)
  const uint64_t timed_out = IngestValue("sessions_timed_out");
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("sessions_timed_out") > timed_out; }, seconds(10)))
      << "the blackholed worker was never dropped";
  training_goes_on("blackhole");
  proxy.SetMode(FaultProxy::Mode::kPass);
  double blackhole_s = 0;
  trains_again("blackhole", &blackhole_s);

  const uint64_t connections = proxy.connections();
  proxy.ResetAll();
  double reset_s = 0;
  trains_again("reset", &reset_s);
  EXPECT_GT(proxy.connections(), connections) << "the worker never reconnected after the reset";

  // A corrupted byte stalls or breaks the proxied connection (CURVE cannot authenticate it);
  // the worker rebuilds its socket after 10 s without word from the learner.
  proxy.SetMode(FaultProxy::Mode::kCorrupt, 0, 0.05);
  ASSERT_TRUE(WaitUntil([&] { return proxy.bytes_corrupted() >= 1; }, seconds(30)));
  training_goes_on("corruption");
  proxy.SetMode(FaultProxy::Mode::kPass);
  double corrupt_s = 0;
  trains_again("corruption", &corrupt_s);

  const nlohmann::json ingest = Ingest();
  for (const char* reason : {"parse", "framing", "invalid_batch", "duplicate", "protocol_version"}) {
    EXPECT_EQ(ingest["rejected"].value(reason, 0u), 0u)
        << reason << ": corrupted bytes reached a decoder: " << ingest.dump();
  }
  std::cerr << "fault proxy: trained again " << delay_s << " s into a 150 ms delay, " << blackhole_s
            << " s after a blackhole healed, " << reset_s << " s after a reset, " << corrupt_s
            << " s after corruption stopped (" << proxy.bytes_corrupted() << " chunks corrupted); rejected "
            << ingest["rejected"].dump() << "\n";
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(15)));
  EXPECT_TRUE(ExitedCleanly(*learner_.status()));
}

TEST_F(RuntimeTest, AFullDiskFailsCheckpointsButNotTrainingAndOldCheckpointsSurvive) {
  // The run directory on a small tmpfs of its own; a filler file takes all its free space.
  const fs::path mount_point = dir_ / "small-disk";
  fs::create_directories(mount_point);
  if (getuid() != 0 ||
      std::system(("mount -t tmpfs -o size=8m tmpfs " + mount_point.string() + " 2>/dev/null").c_str()) != 0) {
    GTEST_SKIP() << "cannot mount a tmpfs here (needs root): disk-full test skipped";
  }
  struct Unmount {
    fs::path at;
    ~Unmount() { std::system(("umount -l " + at.string() + " 2>/dev/null").c_str()); }
  } unmount{mount_point};
  run_dir_ = (mount_point / "run").string();
  StartLearner(50'000'000);
  StartWorker("w");
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= 4; }, seconds(60)));
  std::string before_path;
  const uint64_t before = ReadLatestCheckpoint(run_dir_, &before_path).updates();
  // Fill the disk: a file as large as the free space allows.
  [[maybe_unused]] const int dd = std::system(
      ("dd if=/dev/zero of=" + (mount_point / "filler").string() + " bs=4k 2>/dev/null").c_str());  // stops at ENOSPC
  ASSERT_LT(fs::space(mount_point).available, 64u * 1024) << "the disk is not full";
  // Checkpoints now fail; training goes on (the counters in ingest.json cannot be written
  // either, so progress is read from the learner's log line count of failures after the disk
  // is freed).
  std::this_thread::sleep_for(seconds(4));
  ASSERT_TRUE(learner_.running()) << "the learner died on a full disk";
  const std::string latest_path_full = [&] {
    std::string p;
    ReadLatestCheckpoint(run_dir_, &p);
    return p;
  }();
  fs::remove(mount_point / "filler");
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("checkpoint_failures") >= 1; }, seconds(10))) << Ingest().dump();
  const uint64_t updates_after = IngestValue("updates");
  EXPECT_GT(updates_after, before + 4) << "training stalled while the disk was full";
  // With space again, checkpoints resume, and the newest readable one is newer than before.
  ASSERT_TRUE(WaitUntil(
      [&] {
        return ReadLatestCheckpoint(run_dir_).updates() > updates_after - 2 &&
               ReadLatestCheckpoint(run_dir_).updates() > before;
      },
      seconds(30)));
  // metrics.csv lost the rows of the full stretch but is written again afterwards.
  ASSERT_TRUE(WaitUntil([&] { return !Metrics().empty() && Metrics().back().update > updates_after; }, seconds(30)));
  std::cerr << "disk full: " << IngestValue("checkpoint_failures")
            << " checkpoint writes failed, training went from update " << before << " to " << updates_after
            << "; newest readable while full: " << latest_path_full << "\n";
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(15)));
  EXPECT_TRUE(ExitedCleanly(*learner_.status()));
}

// SIGKILL at 50 seeded moments while checkpoints are being written: the newest readable
// checkpoint always loads and is whole (0 torn loads).
TEST(CheckpointKillTest, KillDuringWritesNeverLeavesATornCheckpoint) {
  const fs::path dir = fs::temp_directory_path() / ("marla-ckpt-kill-" + std::to_string(getpid()));
  fs::remove_all(dir);
  std::mt19937 rng(2026);
  int loaded = 0, torn = 0;
  uint64_t last_updates = 0;
  for (int trial = 0; trial < 50; ++trial) {
    ChildProcess writer = ChildProcess::Spawn({std::string(MARLA_BIN_DIR) + "/checkpoint_writer", dir.string()});
    // Wait until it has renamed at least one checkpoint into place (a temp file of the first
    // write, ckpt-N.ckpt.tmp.PID, does not count), then kill it at a seeded moment.
    auto has_checkpoint = [&] {
      std::error_code ec;
      for (const auto& entry : fs::directory_iterator(dir / "checkpoints", ec)) {
        if (entry.path().extension() == ".ckpt") return true;
      }
      return false;
    };
    ASSERT_TRUE(WaitUntil(has_checkpoint, seconds(20)));
    std::this_thread::sleep_for(milliseconds(1 + rng() % 40));
    writer.Signal(SIGKILL);
    ASSERT_TRUE(writer.WaitFor(seconds(5)));
    try {
      const Checkpoint c = ReadLatestCheckpoint(dir.string());
      const std::string& payload = c.optimizer();
      bool whole = payload.size() == (size_t{512} << 10) && c.agent_steps() == c.updates() * 1000;
      for (size_t i = 0; whole && i < payload.size(); i += 4099) {
        whole = payload[i] == static_cast<char>((c.updates() * 131 + i) & 0xff);
      }
      torn += whole ? 0 : 1;
      ++loaded;
      last_updates = c.updates();
    } catch (const CheckpointError& e) {
      ADD_FAILURE() << "trial " << trial << ": no checkpoint loads: " << e.what();
    }
    fs::remove_all(dir);
  }
  EXPECT_EQ(loaded, 50);
  EXPECT_EQ(torn, 0);
  EXPECT_GT(last_updates, 0u);
  std::cerr << "checkpoint kills: " << loaded << "/50 loaded, " << torn << " torn\n";
}

// Three hosts on one machine: the learner and two workers in network namespaces of their own,
// joined by veth pairs (10.77.1.0/24 and 10.77.2.0/24), CURVE on. One worker's link is cut and
// restored: training goes on without it and it rejoins by itself.
class MultiHostTest : public RuntimeTest {
 protected:
  static int Run(const std::string& command) { return std::system((command + " >/dev/null 2>&1").c_str()); }

  void SetUp() override {
    RuntimeTest::SetUp();
    const std::string tag = std::to_string(getpid() % 100000);
    learner_ns_ = "marla" + tag + "l";
    for (const char* w : {"a", "b"}) worker_ns_.push_back("marla" + tag + w);
    if (getuid() != 0 || Run("ip netns add " + learner_ns_) != 0) {
      GTEST_SKIP() << "cannot create network namespaces here (needs root and `ip netns`): multi-host test skipped";
    }
    created_ = true;
    Run("ip -n " + learner_ns_ + " link set lo up");
    for (size_t i = 0; i < worker_ns_.size(); ++i) {
      const std::string ns = worker_ns_[i], net = "10.77." + std::to_string(i + 1) + ".";
      const std::string left = "ml" + tag + "x" + std::to_string(i), right = "mw" + tag + "x" + std::to_string(i);
      ASSERT_EQ(Run("ip netns add " + ns), 0);
      ASSERT_EQ(Run("ip link add " + left + " type veth peer name " + right), 0);
      ASSERT_EQ(Run("ip link set " + left + " netns " + learner_ns_), 0);
      ASSERT_EQ(Run("ip link set " + right + " netns " + ns), 0);
      ASSERT_EQ(Run("ip -n " + learner_ns_ + " addr add " + net + "1/24 dev " + left), 0);
      ASSERT_EQ(Run("ip -n " + ns + " addr add " + net + "2/24 dev " + right), 0);
      ASSERT_EQ(Run("ip -n " + learner_ns_ + " link set " + left + " up"), 0);
      ASSERT_EQ(Run("ip -n " + ns + " link set " + right + " up"), 0);
      ASSERT_EQ(Run("ip -n " + ns + " link set lo up"), 0);
      learner_link_.push_back(left);
      worker_link_.push_back(right);
      learner_address_.push_back("tcp://" + net + "1:5555");
    }
  }
  void TearDown() override {
    RuntimeTest::TearDown();  // processes first, then their namespaces
    if (!created_) return;
    Run("ip netns del " + learner_ns_);
    for (const auto& ns : worker_ns_) Run("ip netns del " + ns);
  }
  std::vector<std::string> In(const std::string& ns) const { return {"/usr/sbin/ip", "netns", "exec", ns}; }

  std::string learner_ns_;
  std::vector<std::string> worker_ns_, learner_link_, worker_link_, learner_address_;
  bool created_ = false;
};

TEST_F(MultiHostTest, WorkersOnTwoHostsTrainOverCurveAndOneRejoinsAfterItsLinkIsCut) {
  const std::string keys = (dir_ / "keys").string(), allow = (dir_ / "allow").string();
  fs::create_directories(keys);
  fs::create_directories(allow);
  for (const char* name : {"learner", "a", "b"}) ASSERT_TRUE(ExitedCleanly(RunMarla({"keygen", keys + "/" + name})));
  for (const char* name : {"a", "b"}) fs::copy_file(keys + "/" + name + ".public", allow + "/" + name + ".public");
  learner_prefix_ = In(learner_ns_);
  StartLearner(50'000'000, "tcp://*:5555", false, {"--curve-secret", keys + "/learner.secret", "--allow", allow});
  for (size_t i = 0; i < 2; ++i) {
    const std::string name = i == 0 ? "a" : "b";
    StartWorker(name, {"--curve-secret", keys + "/" + name + ".secret", "--server-public", keys + "/learner.public"},
                In(worker_ns_[i]), learner_address_[i]);
  }
  ASSERT_TRUE(WaitUntil(
      [&] {
        const auto a = WorkerEntry("a", true), b = WorkerEntry("b", true);
        return !a.is_null() && !b.is_null() && a.value("accepted_steps", 0u) > 0 && b.value("accepted_steps", 0u) > 0;
      },
      seconds(60)))
      << Ingest().dump();
  ASSERT_EQ(Run("ip -n " + worker_ns_[0] + " link set " + worker_link_[0] + " down"), 0);
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("sessions_timed_out") >= 1; }, seconds(15))) << Ingest().dump();
  const uint64_t updates = IngestValue("updates");
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= updates + 3; }, seconds(30))) << "training stalled";
  ASSERT_EQ(Run("ip -n " + worker_ns_[0] + " link set " + worker_link_[0] + " up"), 0);
  const auto restored = Clock::now();
  ASSERT_TRUE(WaitUntil(
      [&] {
        const auto a = WorkerEntry("a", true);
        return !a.is_null() && a.value("accepted_steps", 0u) > 0;
      },
      seconds(60)))
      << "worker a did not rejoin: " << Ingest().dump();
  std::cerr << "worker a trained again " << std::chrono::duration<double>(Clock::now() - restored).count()
            << " s after its link came back\n";
  EXPECT_EQ(Ingest()["rejected"].value("handshake_refused_key", 0u), 0u);
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(15)));
  EXPECT_TRUE(ExitedCleanly(*learner_.status()));
}

// Two learner ranks on two hosts: rank 0 in the learner's namespace, rank 1 in host a's, meeting
// at a TCPStore on 10.77.1.1, their gradients on the veth link between them, named with
// --rank-interface as on a multi-homed cluster node; a worker on host b.
TEST_F(MultiHostTest, LearnerRanksOnTwoHostsTrainTogetherAndStopTogether) {
  const std::string rendezvous = "tcp:10.77.1.1:5556";
  std::vector<std::string> rank1_argv = In(worker_ns_[0]);
  rank1_argv.insert(rank1_argv.end(),
                    {std::string(MARLA_BIN_DIR) + "/marla-learner", "--ranks", "2", "--rank", "1", "--rendezvous",
                     rendezvous, "--rank-interface", worker_link_[0], "--rank-timeout-s", "20"});
  ChildProcess rank1 = ChildProcess::Spawn(rank1_argv, (dir_ / "rank1.log").string());
  learner_prefix_ = In(learner_ns_);
  StartLearner(50'000'000, "tcp://*:5555", false,
               {"--insecure-bind-all", "--ranks", "2", "--rank", "0", "--rendezvous", rendezvous, "--rank-interface",
                learner_link_[0], "--rank-timeout-s", "20"});
  StartWorker("b", {}, In(worker_ns_[1]), learner_address_[1]);
  // Past update 10 the ranks have compared their parameters once (learner/learner_rank.h).
  ASSERT_TRUE(WaitUntil([&] { return IngestValue("updates") >= 12 || !rank1.running(); }, seconds(120)))
      << Ingest().dump();
  ASSERT_TRUE(rank1.running()) << "rank 1 ended early: " << DescribeWaitStatus(*rank1.status());
  learner_.Signal(SIGTERM);
  ASSERT_TRUE(learner_.WaitFor(seconds(20)));
  EXPECT_TRUE(ExitedCleanly(*learner_.status())) << DescribeWaitStatus(*learner_.status());
  ASSERT_TRUE(rank1.WaitFor(seconds(20))) << "rank 1 went on after rank 0 stopped";
  EXPECT_TRUE(ExitedCleanly(*rank1.status())) << DescribeWaitStatus(*rank1.status());
  std::ifstream log(dir_ / "rank1.log");
  const std::string text((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("rank 0 ended the run"), std::string::npos) << text;
}

TEST_F(MultiHostTest, AnInterfaceThatDoesNotExistIsNamed) {
  std::vector<std::string> argv = In(learner_ns_);
  argv.insert(argv.end(), {std::string(MARLA_BIN_DIR) + "/marla-learner", "--config", config_path_, "--run-dir",
                           run_dir_, "--ranks", "2", "--rank", "0", "--rendezvous", "tcp:10.77.1.1:5557",
                           "--rank-interface", "nosuch0", "--rank-timeout-s", "5"});
  ChildProcess rank0 = ChildProcess::Spawn(argv, (dir_ / "rank0.log").string());
  ASSERT_TRUE(rank0.WaitFor(seconds(30)));
  EXPECT_EQ(WEXITSTATUS(*rank0.status()), 1) << DescribeWaitStatus(*rank0.status());
  std::ifstream log(dir_ / "rank0.log");
  const std::string text((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("network interface 'nosuch0'"), std::string::npos) << text;
}

}  // namespace
}  // namespace marla
