// What the deployed-team tests share: the simulator's episodes to compare with, the field on a
// thread of the test, and marla-agent processes.
#ifndef MARLA_TESTS_FIELD_DEPLOYED_UTIL_H_
#define MARLA_TESTS_FIELD_DEPLOYED_UTIL_H_

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <fstream>
#include <future>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "comparison/make_policy.h"
#include "env/config.h"
#include "env/vec_env.h"
#include "field/field_server.h"
#include "policies/observation_model.h"
#include "process/checkpoint_file.h"
#include "process/subprocess.h"
#include "tests/random_actor.h"
#include "tests/test_util.h"

namespace marla::testing {

using namespace std::chrono_literals;

inline const std::string kBin = MARLA_BIN_DIR;

struct Played {
  std::vector<int> samples;
  std::vector<int32_t> declarations;
  double bayes_risk = 0.0;
};

// Episodes 0 .. n-1 of `seed` as the simulator plays them (what `marla eval` does).
inline std::vector<Played> Simulate(const EnvSpec& spec, const std::string& policy_spec, uint64_t seed, int64_t n) {
  auto policy = MakePolicy(policy_spec, spec, seed);
  VecEnv env(SpecObservedBy(spec, *policy), 8, seed, n);
  const size_t slots = static_cast<size_t>(8) * spec.num_agents;
  std::vector<int32_t> actions(slots), declarations(slots);
  std::vector<Played> out(n);
  while (env.any_live()) {
    policy->Act(env, actions, declarations);
    env.Step(actions, declarations);
    for (int f = 0; f < env.finished_count(); ++f) {
      Played& p = out[env.finished(f).episode];
      p.bayes_risk = env.finished(f).bayes_risk;
      for (int k = 0; k < spec.num_agents; ++k) {
        p.samples.push_back(env.finished_samples(f, k));
        p.declarations.push_back(env.finished_declaration(f, k));
      }
    }
  }
  return out;
}

inline std::string ConfigText(int agents, const std::string& env_extra = "") {
  std::string text =
      "seed: 5 env { num_processes: 6 anomaly_mean: 1.0 noise_std: 1.5 sampling_cost: 0.01 horizon: 300 "
      "messages: LAST_ACTION declaration: LEARNED " +
      env_extra;
  for (int k = 0; k < agents; ++k) text += " agent { }";
  return text + " }";
}

// A checkpoint holding a one-layer MLP actor with seeded random weights (sampled actions): the
// Eigen actor's path through `checkpoint:PATH`, without a learner in this binary.
// With `recurrent`, a small RECURRENT_EQUIVARIANT actor instead.
inline void WriteRandomActorCheckpoint(const EnvSpec& spec, const std::string& config_text, const std::string& path,
                                       bool recurrent = false) {
  Checkpoint checkpoint;
  *checkpoint.mutable_config() = ParseExperimentConfig(config_text, "<test>");
  *checkpoint.mutable_actor() =
      recurrent ? testing::RandomRecurrentActor(spec, /*seed=*/17, /*scale=*/3.0, /*stop_bias=*/-3.0f)
                : testing::RandomLinearActor(spec, /*seed=*/17, /*scale=*/4.0, /*stop_bias=*/-3.0f);
  *checkpoint.mutable_observation_model() = ObservationModelOf(spec);
  WriteCheckpoint(path, checkpoint);
}

// The field on a thread of this process; its endpoint is known once the constructor returns.
class FieldThread {
 public:
  explicit FieldThread(FieldOptions options) : options_(std::move(options)) {
    std::promise<std::string> bound;
    auto endpoint = bound.get_future();
    options_.stop = &stop_;
    options_.on_bound = [&bound](const std::string& e) { bound.set_value(e); };
    options_.on_join = [this](int k, const std::string& e) {
      std::lock_guard<std::mutex> lock(mutex_);
      endpoints_[k] = e;
    };
    options_.on_episode = [this](const FieldEpisode&) { ++episodes_; };
    thread_ = std::thread([this] {
      report_ = RunField(options_);
      returned_ = true;
    });
    endpoint_ = endpoint.get();
  }
  ~FieldThread() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  const std::string& endpoint() const { return endpoint_; }
  int64_t episodes() const { return episodes_; }
  std::string peer_endpoint(int k) {
    std::lock_guard<std::mutex> lock(mutex_);
    return endpoints_.count(k) ? endpoints_[k] : "";
  }
  // Waits (bounded) for the run to end and returns its report.
  FieldReport Join(std::chrono::seconds timeout) {
    const bool ended = WaitUntil([this] { return done(); }, timeout);
    EXPECT_TRUE(ended) << "the field did not finish within " << timeout.count() << " s";
    stop_ = true;
    thread_.join();
    return report_;
  }
  bool done() const { return returned_ || episodes_ >= options_.episodes; }

 private:
  FieldOptions options_;
  std::atomic<bool> stop_{false};
  std::atomic<int64_t> episodes_{0};
  std::atomic<bool> returned_{false};
  std::mutex mutex_;
  std::map<int, std::string> endpoints_;
  std::thread thread_;
  std::string endpoint_;
  FieldReport report_;
};

inline FieldOptions Options(const EnvSpec& spec, uint64_t seed, int64_t episodes) {
  FieldOptions options;
  options.spec = spec;
  options.seed = seed;
  options.episodes = episodes;
  options.join_timeout = 60s;
  return options;
}

inline ChildProcess SpawnAgent(const std::string& config, int k, const std::string& field, const std::string& policy,
                               uint64_t seed, const std::string& log, const std::vector<std::string>& extra = {}) {
  std::vector<std::string> argv = {kBin + "/marla-agent",
                                   "--config",
                                   config,
                                   "--agent",
                                   std::to_string(k),
                                   "--field",
                                   field,
                                   "--policy",
                                   policy,
                                   "--seed",
                                   std::to_string(seed),
                                   "--peer-deadline-ms",
                                   "2000"};
  argv.insert(argv.end(), extra.begin(), extra.end());
  return ChildProcess::Spawn(argv, log);
}

inline void ExpectSameEpisodes(const std::vector<Played>& simulated, const FieldReport& report) {
  ASSERT_EQ(report.records.size(), simulated.size()) << report.reason;
  for (size_t n = 0; n < simulated.size(); ++n) {
    const FieldEpisode& e = report.records[n];
    ASSERT_EQ(e.samples, simulated[n].samples) << "episode " << n;
    ASSERT_EQ(e.declarations, simulated[n].declarations) << "episode " << n;
    ASSERT_EQ(e.score.bayes_risk, simulated[n].bayes_risk) << "episode " << n;  // the same sums, bit for bit
  }
}

}  // namespace marla::testing

#endif  // MARLA_TESTS_FIELD_DEPLOYED_UTIL_H_
