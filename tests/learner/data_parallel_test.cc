

#include "learner/data_parallel.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <future>
#include <memory>
#include <thread>
#include <vector>

#include "env/config.h"
#include "learner/ppo_learner.h"
#include "policies/actor.h"
#include "policies/observation_model.h"
#include "rollout_worker/collector.h"

namespace marla {
namespace {

namespace fs = std::filesystem;
using std::chrono::seconds;

// Ranks of one process as threads, each with its own learner, joined over a FileStore.
class DataParallelTest : public ::testing::Test {
 protected:
  void SetUp() override {
    store_ = (fs::temp_directory_path() / ("marla-dp-" + std::to_string(getpid()) + "-" +
                                           ::testing::UnitTest::GetInstance()->current_test_info()->name()))
                 .string();
    fs::remove(store_);
    spec_ = WithObservationModel(
        MakeEnvSpec(ParseExperimentConfig("env { num_processes: 5 peer_evidence: false }", "test").env()));
    ppo_.set_minibatch(256);
    ppo_.set_epochs(2);
    ppo_ = ValidatedPpoConfig(ppo_);
    PpoLearner teacher(spec_, ppo_, 3);
    RolloutCollector collector(spec_, 32, 5);
    const auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(teacher.ExportActor()));
    for (int i = 0; i < 5; ++i) batches_.push_back(collector.Collect(actor, 1500));
  }
  void TearDown() override { fs::remove(store_); }

  // Learners are made on the test's thread, one after the other: LibTorch draws initial weights
  // from one process-wide generator. Each rank's starts from another seed: joining gives them
  // rank 0's state.
  std::unique_ptr<PpoLearner> Make(int rank) { return std::make_unique<PpoLearner>(spec_, ppo_, 1 + rank); }

  // The actor's logits and the learner's hash after `updates` updates as rank `rank` of `ranks`.
  struct Result {
    std::vector<float> logits;
    uint64_t hash = 0;
  };
  Result Train(PpoLearner& learner, int rank, int ranks, int updates) {
    std::unique_ptr<DataParallelGroup> group;
    if (ranks > 1) {
      group = DataParallelGroup::Join("file:" + store_, rank, ranks, std::chrono::milliseconds(30000));
      learner.SetDataParallel(group.get());
    }
    for (int u = 0; u < updates; ++u) learner.Update(batches_[u], 0);
    return {learner.ActorLogits(batches_[0].observation, 64), learner.ParameterHash()};
  }
  // Two ranks in two threads.
  std::pair<Result, Result> TrainTwoRanks(int updates) {
    auto rank0 = Make(0), rank1 = Make(1);
    auto other = std::async(std::launch::async, [&] { return Train(*rank1, 1, 2, updates); });
    Result first = Train(*rank0, 0, 2, updates);
    return {first, other.get()};
  }
  static double Worst(const Result& a, const Result& b) {
    double worst = 0.0;
    for (size_t i = 0; i < a.logits.size(); ++i) {
      if (std::isinf(a.logits[i]) || std::isinf(b.logits[i])) {
        if (a.logits[i] != b.logits[i]) return INFINITY;  // masked in one only
        continue;
      }
      worst = std::max(worst, static_cast<double>(std::abs(a.logits[i] - b.logits[i])));
    }
    return worst;
  }

  std::string store_;
  EnvSpec spec_;
  PpoConfig ppo_;
  std::vector<TrajectoryBatch> batches_;
};

TEST_F(DataParallelTest, TwoRanksGiveTheParametersOfOneAfterFiveUpdates) {
  const Result alone = Train(*Make(0), 0, 1, 5);
  const auto [rank0, rank1] = TrainTwoRanks(5);
  EXPECT_EQ(rank0.hash, rank1.hash) << "the two ranks' parameters differ";
  ASSERT_EQ(rank0.logits.size(), alone.logits.size());
  EXPECT_LT(Worst(rank0, alone), 1e-5) << "two ranks drifted from one";
  // The comparison can fail: one update fewer leaves the logits far outside the tolerance.
  EXPECT_GT(Worst(Train(*Make(0), 0, 1, 4), alone), 1e-3);
}

TEST_F(DataParallelTest, ARankThatLeavesStopsTheOtherWithAnErrorNotAHang) {
  auto learner_ptr = Make(0), leaver = Make(1);
  PpoLearner& learner = *learner_ptr;
  std::promise<void> left;
  auto rank1 = std::async(std::launch::async, [&] {
    auto group = DataParallelGroup::Join("file:" + store_, 1, 2, std::chrono::milliseconds(30000));
    leaver->SetDataParallel(group.get());
    group.reset();  // the rank is gone before the first update
    left.set_value();
  });
  auto group = DataParallelGroup::Join("file:" + store_, 0, 2, std::chrono::milliseconds(5000));
  learner.SetDataParallel(group.get());
  left.get_future().wait();
  rank1.get();
  const uint64_t before = learner.ParameterHash();
  const auto start = std::chrono::steady_clock::now();
  try {
    learner.Update(batches_[0], 0);
    ADD_FAILURE() << "the update went through without its other rank";
  } catch (const DataParallelError& e) {
    EXPECT_NE(std::string(e.what()).find("the minibatch gradients"), std::string::npos) << e.what();
  }
  EXPECT_LT(std::chrono::steady_clock::now() - start, seconds(20));
  EXPECT_EQ(learner.ParameterHash(), before) << "a failed update must leave the learner as it was";
  EXPECT_EQ(learner.policy_version(), 0u);
}

TEST(DataParallelShardTest, ShardsCoverAMinibatchOnceAndDifferByAtMostOneRow) {
  for (int ranks = 1; ranks <= 5; ++ranks) {
    for (int64_t rows : {5, 7, 512, 513}) {
      int64_t next = 0;
      for (int r = 0; r < ranks; ++r) {
        const Shard s = ShardOf(rows, r, ranks);
        EXPECT_EQ(s.begin, next);
        EXPECT_LE(s.end - s.begin, rows / ranks + 1);
        EXPECT_GE(s.end - s.begin, rows / ranks);
        next = s.end;
      }
      EXPECT_EQ(next, rows);
    }
  }
}

TEST(DataParallelJoinTest, AMalformedRendezvousOrRankIsRefusedNamingIt) {
  EXPECT_THROW(DataParallelGroup::Join("file:/tmp/x", 2, 2, seconds(1)), std::invalid_argument);
  try {
    DataParallelGroup::Join("udp:host:1", 0, 1, seconds(1));
    ADD_FAILURE();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("udp:host:1"), std::string::npos) << e.what();
  }
  EXPECT_THROW(DataParallelGroup::Join("tcp:hostonly", 0, 1, seconds(1)), std::invalid_argument);
  try {
    DataParallelGroup::Join("tcp:host:http", 0, 1, seconds(1));
    ADD_FAILURE();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'http'"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace marla
