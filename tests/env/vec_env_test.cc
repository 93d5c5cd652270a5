#include "env/vec_env.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>
#include <vector>

#include "evaluation/policy.h"
#include "policies/aif_policy.h"
#include "policies/classical_policies.h"
#include "policies/observation_model.h"
#include "tests/test_util.h"

namespace marla {
namespace {

// A test scenario with its observation model attached, as every env is made (the env fits
// nothing itself).
EnvSpec ScenarioSpec(const std::string& env_body) { return WithObservationModel(testing::SpecFromText(env_body)); }

using marla::testing::SpecFromText;

double NormalPdf(double x, double mean, double sd) {
  const double z = (x - mean) / sd;
  return std::exp(-0.5 * z * z) / (sd * std::sqrt(2.0 * M_PI));
}

TEST(VecEnvTest, PosteriorMatchesBayesRuleInClosedForm) {
  const EnvSpec spec = ScenarioSpec(
      "num_processes: 4 num_agents: 1 messages: NONE anomaly_mean: 0.8 noise_std: 1.3 "
      "prior: [0.1, 0.2, 0.3, 0.4]");
  VecEnv env(spec, 1, 42);
  // The closed form, independently: P_j ∝ prior_j * Π_t density of o_t if j were the anomaly.
  std::vector<double> unnorm = spec.prior;
  const int script[] = {0, 1, 1, 2, 3, 3, 3, 0, 2, 1, 0, 0, 3, 2, 1};
  for (int process : script) {
    std::vector<int32_t> action{process};
    env.Step(action);
    const double o = env.last_observation(0);
    ASSERT_EQ(env.last_sampled(0), process);
    for (int j = 0; j < 4; ++j) unnorm[j] *= NormalPdf(o, j == process ? 0.8 : 0.0, 1.3);
    const double z = std::accumulate(unnorm.begin(), unnorm.end(), 0.0);
    for (int j = 0; j < 4; ++j) EXPECT_NEAR(env.posterior(0, j), unnorm[j] / z, 1e-12) << "process " << j;
  }
}

TEST(VecEnvTest, ObservationsFollowTheModel) {
  // Mean of samples of the anomaly ~ mu, of a normal process ~ 0, both with sd sigma.
  const EnvSpec spec = ScenarioSpec("num_processes: 3 num_agents: 1 messages: NONE horizon: 1000000");
  VecEnv env(spec, 1, 7);
  const int h = env.anomaly(0);
  const int other = (h + 1) % 3;
  double sum_a = 0, sum_n = 0, sq_n = 0;
  const int n = 20000;
  for (int t = 0; t < n; ++t) {
    std::vector<int32_t> a{h};
    env.Step(a);
    sum_a += env.last_observation(0);
    a[0] = other;
    env.Step(a);
    sum_n += env.last_observation(0);
    sq_n += env.last_observation(0) * env.last_observation(0);
  }
  const double se = 1.5 / std::sqrt(n);
  EXPECT_NEAR(sum_a / n, 1.0, 4 * se);
  EXPECT_NEAR(sum_n / n, 0.0, 4 * se);
  EXPECT_NEAR(std::sqrt(sq_n / n), 1.5, 0.03);
}

TEST(VecEnvTest, PosteriorStaysFiniteAndNormalisedOverManySteps) {
  const EnvSpec spec = ScenarioSpec("num_processes: 10 num_agents: 2 horizon: 30000");
  VecEnv env(spec, 2, 3);
  // Agent 0 always samples process 0, agent 1 always the anomaly: one drives weights towards
  // underflow, the other towards overflow.
  for (int t = 0; t < 25000; ++t) {
    std::vector<int32_t> a{0, env.anomaly(0), 0, env.anomaly(1)};
    env.Step(a);
    if (t % 997 != 0 && t != 24999) continue;
    for (int s = 0; s < 4; ++s) {
      double sum = 0;
      for (int i = 0; i < 10; ++i) {
        const double p = env.posterior(s, i);
        ASSERT_TRUE(std::isfinite(p)) << "step " << t << " slot " << s;
        ASSERT_GE(p, 0.0);
        sum += p;
      }
      ASSERT_NEAR(sum, 1.0, 1e-12) << "step " << t;
    }
  }
  EXPECT_EQ(env.samples(1), 25000);
  for (int e = 0; e < 2; ++e) EXPECT_NEAR(env.posterior(e * 2 + 1, env.anomaly(e)), 1.0, 1e-12);
}

TEST(VecEnvTest, LastActionMessagesArriveOneStepLater) {
  const EnvSpec spec = ScenarioSpec("num_processes: 4 num_agents: 2 messages: LAST_ACTION peer_evidence: false");
  VecEnv env(spec, 1, 5);
  ASSERT_EQ(spec.observation_size(), 4 + 5);
  std::vector<float> obs(2 * spec.observation_size());
  env.WriteObservations(obs);
  for (int i = 4; i < 9; ++i) EXPECT_EQ(obs[i], 0.0f) << "nothing received before the first step";
  env.Step(std::vector<int32_t>{3, 1});
  env.WriteObservations(obs);
  EXPECT_EQ(std::vector<float>(obs.begin() + 4, obs.begin() + 9), (std::vector<float>{0, 1, 0, 0, 0}));
  EXPECT_EQ(std::vector<float>(obs.begin() + 13, obs.end()), (std::vector<float>{0, 0, 0, 1, 0}));
  // Agent 1 stops and declares 2; agent 0 keeps receiving that declaration.
  env.Step(std::vector<int32_t>{0, 4}, std::vector<int32_t>{kRuleDeclaration, 2});
  for (int t = 0; t < 2; ++t) {
    env.WriteObservations(obs);
    EXPECT_EQ(std::vector<float>(obs.begin() + 4, obs.begin() + 9), (std::vector<float>{0, 0, 1, 0, 1}));
    env.Step(std::vector<int32_t>{0, 0});
  }
  // The global state has zeros for the stopped agent.
  std::vector<float> global(spec.global_state_size());
  env.WriteGlobalStates(global);
  for (int i = spec.observation_size(); i < spec.global_state_size(); ++i) EXPECT_EQ(global[i], 0.0f);
  EXPECT_NEAR(std::accumulate(global.begin(), global.begin() + 4, 0.0f), 1.0f, 1e-6);
}

// Counts are what the received messages add up to: they lag the peer's samples by the same
// one step as its message, stay put after it stopped, and restart with the next episode.
TEST(VecEnvTest, PeerSampleCountsAreTheRunningTallyOfThePeersMessages) {
  const EnvSpec spec = ScenarioSpec(
      "num_processes: 3 num_agents: 3 horizon: 7 peer_sample_counts: true peer_evidence: false sampling_cost: 0.5");
  ASSERT_EQ(spec.observation_width_per_peer(), 4 + 3);
  ASSERT_EQ(spec.observation_size(), 3 + 2 * 7);
  VecEnv env(spec, 1, 8);
  const int o = spec.observation_size();
  std::vector<float> obs(3 * o);
  auto count = [&](int agent, int peer_slot, int process) { return obs[agent * o + 3 + peer_slot * 7 + 4 + process]; };
  auto feature = [](int n) { return static_cast<float>(std::log1p(n) / std::log1p(7.0)); };
  env.WriteObservations(obs);
  for (int a = 0; a < 3; ++a) {
    for (int i = 0; i < 3; ++i) EXPECT_EQ(count(a, 0, i), 0.0f);
  }
  // Agent 1 samples 2, 2, 0; agent 2 samples 1 then stops; agent 0 samples 0 throughout.
  const std::vector<std::vector<int32_t>> steps = {{0, 2, 1}, {0, 2, 3}, {0, 0, 0}};
  for (const auto& actions : steps) env.Step(actions);
  env.WriteObservations(obs);
  // Agent 0 sees peers 1, 2 in slots 0, 1; agent 2 sees peers 0, 1.
  EXPECT_FLOAT_EQ(count(0, 0, 0), feature(1));
  EXPECT_FLOAT_EQ(count(0, 0, 1), feature(0));
  EXPECT_FLOAT_EQ(count(0, 0, 2), feature(2));
  EXPECT_FLOAT_EQ(count(0, 1, 1), feature(1));
  EXPECT_FLOAT_EQ(count(0, 1, 0), feature(0));
  EXPECT_FLOAT_EQ(count(1, 0, 0), feature(3));  // agent 1's slot 0 is agent 0
  // Counts are not the whole message: the one-hot of the last action is still there.
  EXPECT_EQ(obs[3 + 0], 1.0f);  // agent 0 received "agent 1 sampled 0"
  // The next episode starts from zero counts.
  while (env.finished_count() == 0) env.Step(std::vector<int32_t>{3, 3, 3});
  env.WriteObservations(obs);
  for (int a = 0; a < 3; ++a) {
    for (int p = 0; p < 2; ++p) {
      for (int i = 0; i < 3; ++i) EXPECT_EQ(count(a, p, i), 0.0f) << a << " " << p << " " << i;
    }
  }
}

// The peer evidence in an agent's observation is what the agent itself can compute from the
// messages its observations held (and, echo-aware, its own actions): replayed from the
// observations and actions alone with ReadPeerSample, it comes out the same, step after step,
// across episode boundaries. A peer block with nothing received reads nothing, as the contract
// says; echo-aware, an event is read with its echo bin's increments, the bin of what the peer had
// read of that process from this agent's samples up to the round before the peer chose.
void ExpectPeerEvidenceReplaysFromObservations(const std::string& env_text) {
  const EnvSpec spec = ScenarioSpec(env_text);
  ASSERT_EQ(spec.observation_size(), 5 + 2 * 6 + 5);
  const AifIncrements& increments = PeerEvidenceIncrements(spec);
  ASSERT_EQ(increments.echo(), spec.peer_evidence_echo);
  const int envs = 4, k_agents = 3, m = 5, o = spec.observation_size(), slots = envs * k_agents;
  VecEnv env(spec, envs, 12);
  auto policy = MakeClassicalPolicy("fusion:0.99", spec, 1);
  std::vector<float> obs(static_cast<size_t>(slots) * o);
  std::vector<int> previous(slots * k_agents, -1), run(slots * k_agents, 0);
  std::vector<double> evidence(static_cast<size_t>(slots) * m, 0.0);
  // Echo-aware: what the peers have read from slot s (mirror), its own last process and run,
  // and its sample of the last round not yet folded in.
  std::vector<double> mirror(static_cast<size_t>(slots) * m, 0.0);
  std::vector<int> own_previous(slots, -1), own_run(slots, 0), own_pending(slots, -1);
  std::vector<int32_t> actions(slots), declarations(slots);
  int checked = 0, nonzero = 0, episodes = 0, echo_bins_used = 0;
  std::vector<int> bins_seen(kPeerEvidenceEchoBins, 0);
  for (int step = 0; step < 400; ++step) {
    env.WriteObservations(obs);
    for (int s = 0; s < slots; ++s) {
      if (!env.live(s / k_agents) || !env.active(s)) continue;
      const float* row = &obs[static_cast<size_t>(s) * o];
      for (int p = 0; p < 2; ++p) {  // the two peer blocks: one-hot of M, then "stopped"
        const float* block = row + m + p * (m + 1);
        if (block[m] != 0.0f) continue;
        const int sampled = static_cast<int>(std::max_element(block, block + m) - block);
        if (block[sampled] != 1.0f) continue;  // nothing received this round
        int judged = -1, r = 0;
        bool stay = false;
        double inc =
            ReadPeerSample(increments, sampled, previous[s * k_agents + p], run[s * k_agents + p], &judged, &stay, &r);
        if (judged < 0) continue;
        if (increments.echo()) {
          const int bin = PeerEvidenceEchoBin(mirror[static_cast<size_t>(s) * m + judged]);
          ++bins_seen[bin];
          const size_t at = static_cast<size_t>(bin) * kPeerEvidenceMaxRun + r;
          inc = stay ? increments.echo_stay[at] : increments.echo_leave[at];
        }
        evidence[static_cast<size_t>(s) * m + judged] += inc;
      }
      if (increments.echo() && own_pending[s] >= 0) {
        int judged = -1, r = 0;
        bool stay = false;
        const double inc = ReadPeerSample(increments, own_pending[s], own_previous[s], own_run[s], &judged, &stay, &r);
        if (judged >= 0) mirror[static_cast<size_t>(s) * m + judged] += inc;
        own_pending[s] = -1;
      }
      for (int i = 0; i < m; ++i) {
        const float want = static_cast<float>(std::clamp(evidence[static_cast<size_t>(s) * m + i] / 10.0, -5.0, 5.0));
        ASSERT_FLOAT_EQ(row[m + 2 * (m + 1) + i], want) << "step " << step << " slot " << s << " process " << i;
        ++checked;
        nonzero += want != 0.0f;
      }
    }
    policy->Act(env, actions, declarations);
    for (int s = 0; s < slots; ++s) {
      own_pending[s] = env.live(s / k_agents) && env.active(s) && actions[s] < m ? actions[s] : -1;
    }
    env.Step(actions, declarations);
    for (int e = 0; e < envs; ++e) {
      if (!env.done(e)) continue;
      ++episodes;
      for (int k = 0; k < k_agents; ++k) {
        const int s = e * k_agents + k;
        std::fill_n(&previous[s * k_agents], k_agents, -1);
        std::fill_n(&evidence[static_cast<size_t>(s) * m], m, 0.0);
        std::fill_n(&mirror[static_cast<size_t>(s) * m], m, 0.0);
        own_previous[s] = own_pending[s] = -1;
      }
    }
  }
  EXPECT_GT(episodes, 10);
  EXPECT_GT(nonzero, checked / 10);  // the feature is not all zeros
  for (int b = 0; b < kPeerEvidenceEchoBins; ++b) echo_bins_used += bins_seen[b] > 0;
  if (increments.echo()) {
    EXPECT_GE(echo_bins_used, 3) << "the replay exercised too few echo bins";
  }
}

TEST(VecEnvTest, PeerEvidenceIsReadFromTheMessagesReceived) {
  ExpectPeerEvidenceReplaysFromObservations("num_processes: 5 num_agents: 3 peer_evidence: true");
}

TEST(VecEnvTest, PeerEvidenceOnALossyChannelIsReadFromWhatArrived) {
  ExpectPeerEvidenceReplaysFromObservations(
      "num_processes: 5 num_agents: 3 peer_evidence: true channel { loss: 0.3 delay: 2 }");
}

TEST(VecEnvTest, EchoAwarePeerEvidenceIsReadFromTheMessagesReceivedAndOwnActions) {
  ExpectPeerEvidenceReplaysFromObservations(
      "num_processes: 5 num_agents: 3 peer_evidence: true peer_evidence_echo: true");
  ExpectPeerEvidenceReplaysFromObservations(
      "num_processes: 5 num_agents: 3 peer_evidence: true peer_evidence_echo: true channel { loss: 0.3 delay: 2 }");
}

// A deployed agent's env (VecEnv's agent mode), handed its own samples and what its peers sent,
// observes what its slot in the whole team's env observes, step by step, peer evidence included
// (plain and echo-aware: the agent replays what its peers read of it from its own actions).
void ExpectAgentEnvsObserveAsTheTeam(const std::string& env_text) {
  const EnvSpec spec = ScenarioSpec(env_text);
  const int k_agents = spec.num_agents, o = spec.observation_size();
  int compared = 0;
  for (int64_t episode = 0; episode < 12; ++episode) {
    auto policy = MakeClassicalPolicy("fusion:0.99", spec, 1);  // a fresh env starts at episode 0 again
    VecEnv team(spec, 1, 40 + episode);
    std::vector<VecEnv> agents;
    for (int k = 0; k < k_agents; ++k) {
      agents.emplace_back(spec, 1, 0);
      agents.back().BeginAgentEpisode(k, 0);
    }
    std::vector<int32_t> actions(k_agents), declarations(k_agents);
    std::vector<float> want(o), got(o);
    for (int step = 0; step < spec.horizon && !team.done(0); ++step) {
      policy->Act(team, actions, declarations);
      std::vector<uint8_t> acting(k_agents);
      std::vector<VecEnv::AgentAction> resolved(k_agents);
      for (int k = 0; k < k_agents; ++k) {
        acting[k] = team.active(k);
        if (acting[k]) resolved[k] = agents[k].ResolveAgentAction(actions[k], declarations[k]);
      }
      team.Step(actions, declarations);
      if (team.done(0)) break;
      for (int k = 0; k < k_agents; ++k) {
        if (!acting[k]) continue;
        agents[k].PlayAgentAction(resolved[k], team.last_observation(k));
        std::vector<int32_t> received(k_agents, kNoMessage);
        for (int j = 0; j < k_agents; ++j) {
          if (j != k) received[j] = team.received_symbol(k, j);
        }
        if (!team.active(k)) continue;
        agents[k].ReceiveFromPeers(received);
        team.WriteObservation(k, want.data());
        agents[k].WriteObservation(k, got.data());
        for (int i = 0; i < o; ++i) {
          ASSERT_FLOAT_EQ(got[i], want[i])
              << "episode " << episode << " step " << step << " agent " << k << " slot " << i;
        }
        ++compared;
      }
    }
  }
  EXPECT_GT(compared, 100);
}

TEST(VecEnvTest, AnAgentsEnvObservesAsItsSlotInTheTeam) {
  ExpectAgentEnvsObserveAsTheTeam("num_processes: 5 num_agents: 3 peer_evidence: true");
  ExpectAgentEnvsObserveAsTheTeam("num_processes: 5 num_agents: 3 peer_evidence: true peer_evidence_echo: true");
}

// Every agent samples a process that shows where the message came from and when: slot s
// samples (t + s) % M at step t.
void SweepStep(VecEnv& env, int t, std::vector<int32_t>& actions) {
  for (size_t s = 0; s < actions.size(); ++s) actions[s] = static_cast<int32_t>((t + s) % env.num_processes());
  env.Step(actions);
}

TEST(VecEnvTest, ChannelLosesMessagesAtItsRateReproducibly) {
  const double loss = 0.3;
  const EnvSpec lossy = ScenarioSpec("num_processes: 5 num_agents: 3 horizon: 100000 channel { loss: 0.3 }");
  const EnvSpec perfect = ScenarioSpec("num_processes: 5 num_agents: 3 horizon: 100000");
  const int envs = 4, k_agents = 3, slots = envs * k_agents;
  VecEnv a(lossy, envs, 31), b(lossy, envs, 31), other_seed(lossy, envs, 32), clean(perfect, envs, 31);
  std::vector<int32_t> actions(slots);
  int64_t sent = 0, lost = 0, differs = 0;
  std::vector<int64_t> lost_per_link(static_cast<size_t>(slots) * k_agents, 0);
  for (int t = 0; t < 2000; ++t) {
    for (VecEnv* env : {&a, &b, &other_seed, &clean}) SweepStep(*env, t, actions);
    for (int s = 0; s < slots; ++s) {
      ASSERT_EQ(a.last_observation(s), clean.last_observation(s)) << "losses must leave the samples as they were";
      for (int j = 0; j < k_agents; ++j) {
        if (j == s % k_agents) continue;
        const int32_t got = a.received_symbol(s, j), message = (t + s / k_agents * k_agents + j) % 5;
        ASSERT_EQ(clean.received_symbol(s, j), message);
        ASSERT_EQ(got, b.received_symbol(s, j)) << "same seed, same losses";
        ASSERT_TRUE(got == kNoMessage || got == message) << "a message arrives whole or not at all";
        ++sent;
        lost += got == kNoMessage;
        lost_per_link[static_cast<size_t>(s) * k_agents + j] += got == kNoMessage;
        differs += got != other_seed.received_symbol(s, j);
      }
    }
  }
  EXPECT_NEAR(static_cast<double>(lost) / sent, loss, 4 * std::sqrt(loss * (1 - loss) / sent));
  // Each link loses at the rate too (a shared draw per receiver or per round would still pass
  // the total), and another seed loses other messages: 2 p (1 - p) of them.
  for (int64_t l : lost_per_link) {
    if (l > 0) {
      EXPECT_NEAR(l / 2000.0, loss, 4 * std::sqrt(loss * (1 - loss) / 2000));
    }
  }
  EXPECT_NEAR(static_cast<double>(differs) / sent, 2 * loss * (1 - loss), 0.03);
}

TEST(VecEnvTest, ChannelDelayShiftsWhatArrivesByExactlyItsRounds) {
  // The same losses (drawn when sent), delivered 3 rounds later.
  const EnvSpec now = ScenarioSpec("num_processes: 5 num_agents: 3 horizon: 100000 channel { loss: 0.2 }");
  const EnvSpec late = ScenarioSpec("num_processes: 5 num_agents: 3 horizon: 100000 channel { loss: 0.2 delay: 3 }");
  const int envs = 2, k_agents = 3, slots = envs * k_agents, delay = 3, steps = 300;
  VecEnv prompt(now, envs, 9), delayed(late, envs, 9);
  std::vector<int32_t> actions(slots);
  std::vector<std::vector<int32_t>> history;  // what `prompt` delivered after each step
  for (int t = 0; t < steps; ++t) {
    SweepStep(prompt, t, actions);
    SweepStep(delayed, t, actions);
    std::vector<int32_t>& got = history.emplace_back();
    for (int s = 0; s < slots; ++s) {
      for (int j = 0; j < k_agents; ++j) got.push_back(j == s % k_agents ? kNoMessage : prompt.received_symbol(s, j));
    }
    for (int s = 0; s < slots; ++s) {
      for (int j = 0; j < k_agents; ++j) {
        if (j == s % k_agents) continue;
        const int32_t want = t < delay ? kNoMessage : history[t - delay][s * k_agents + j];
        ASSERT_EQ(delayed.received_symbol(s, j), want) << "step " << t << " slot " << s << " peer " << j;
      }
    }
  }
}

// What one agent sees of a peer over a channel that loses half the messages: the message when
// it arrives, nothing (not the last symbol again) when it does not, counts of what arrived;
// after the peer stops, its declaration whenever a resend gets through.
TEST(VecEnvTest, LostRoundsShowNothingReceivedAndDeclarationsArriveWhenResent) {
  const EnvSpec spec = ScenarioSpec(
      "num_processes: 4 num_agents: 2 horizon: 1000 peer_sample_counts: true peer_evidence: false channel { loss: 0.5 "
      "}");
  const int o = spec.observation_size(), m = 4;
  ASSERT_EQ(o, 4 + 5 + 4);
  VecEnv env(spec, 1, 4);
  std::vector<float> obs(2 * o);
  std::vector<int> tally(m, 0);
  auto feature = [](int n) { return static_cast<float>(std::log1p(n) / std::log1p(1000.0)); };
  int lost = 0, arrived = 0;
  for (int t = 0; t < 40; ++t) {
    env.Step(std::vector<int32_t>{0, t % m});
    env.WriteObservations(obs);
    const std::vector<float> block(obs.begin() + m, obs.begin() + m + 5);
    const int32_t got = env.received_symbol(0, 1);
    std::vector<float> want(5, 0.0f);
    if (got == kNoMessage) {
      ++lost;
    } else {
      ASSERT_EQ(got, t % m);
      want[got] = 1.0f;
      ++tally[got];
      ++arrived;
    }
    ASSERT_EQ(block, want) << "step " << t;
    for (int i = 0; i < m; ++i) ASSERT_FLOAT_EQ(obs[m + 5 + i], feature(tally[i])) << "step " << t;
  }
  EXPECT_GT(lost, 5);
  EXPECT_GT(arrived, 5);
  // Agent 1 declares 2; each round agent 0 gets the declaration or nothing.
  env.Step(std::vector<int32_t>{0, m}, std::vector<int32_t>{kRuleDeclaration, 2});
  bool missed = false, heard_after_missing = false;
  for (int t = 0; t < 40; ++t) {
    env.WriteObservations(obs);
    const std::vector<float> block(obs.begin() + m, obs.begin() + m + 5);
    if (env.received_symbol(0, 1) == kNoMessage) {
      EXPECT_EQ(block, std::vector<float>(5, 0.0f));
      missed = true;
    } else {
      EXPECT_EQ(env.received_symbol(0, 1), m + 2);
      EXPECT_EQ(block, (std::vector<float>{0, 0, 1, 0, 1}));
      heard_after_missing |= missed;
    }
    env.Step(std::vector<int32_t>{0, 0});
  }
  EXPECT_TRUE(heard_after_missing) << "a lost declaration is heard at a later round";
}

// Observations (messages, counts and peer evidence) with the channel at its defaults are those
// measured before the channel existed: a weighted sum over every value of 400 steps of four
// envs driven by fusion, to the last bit.
TEST(VecEnvTest, PerfectChannelLeavesObservationsAsTheyWere) {
  for (const char* channel : {"", "channel { loss: 0 delay: 0 }"}) {
    SCOPED_TRACE(channel);
    const EnvSpec spec = ScenarioSpec(
        std::string("num_processes: 5 num_agents: 3 peer_sample_counts: true peer_evidence: true ") + channel);
    const int envs = 4, slots = envs * 3;
    VecEnv env(spec, envs, 12);
    auto policy = MakeClassicalPolicy("fusion:0.99", spec, 1);
    std::vector<float> obs(static_cast<size_t>(slots) * spec.observation_size());
    std::vector<int32_t> actions(slots), declarations(slots);
    double checksum = 0.0;
    for (int step = 0; step < 400; ++step) {
      env.WriteObservations(obs);
      for (size_t i = 0; i < obs.size(); ++i) checksum += static_cast<double>(obs[i]) * static_cast<double>(i % 97 + 1);
      policy->Act(env, actions, declarations);
      env.Step(actions, declarations);
    }
    std::printf("observation checksum %.17g\n", checksum);
    EXPECT_EQ(checksum, 989448.43726182962);
  }
}

TEST(VecEnvTest, NoMessagesMeansPosteriorOnly) {
  const EnvSpec spec = ScenarioSpec("num_processes: 4 num_agents: 2 messages: NONE");
  EXPECT_EQ(spec.observation_size(), 4);
  EXPECT_EQ(spec.message_bits(), 0);
  EXPECT_EQ(ScenarioSpec("num_processes: 10").message_bits(), 5);  // 20 symbols
}

TEST(VecEnvTest, RewardsAddUpToMinusTheBayesRisk) {
  const EnvSpec spec = ScenarioSpec("num_processes: 3 num_agents: 2 sampling_cost: 0.05 terminal_cost: [0, 1, 3]");
  VecEnv env(spec, 1, 11, /*max_episodes=*/1);
  double total = 0;
  // Agent 0 samples 3 times, agent 1 five times, both declare process 0 by explicit choice.
  for (int t = 0; t < 6; ++t) {
    std::vector<int32_t> a{t < 3 ? 0 : 3, t < 5 ? 1 : 3};
    env.Step(a, std::vector<int32_t>{0, 0});
    total += env.reward(0);
    if (t < 5) {
      EXPECT_FALSE(env.done(0));
    }
  }
  ASSERT_TRUE(env.done(0));
  ASSERT_EQ(env.finished_count(), 1);
  const auto& f = env.finished(0);
  EXPECT_EQ(f.total_samples, 8);
  EXPECT_EQ(f.wrong, f.anomaly == 0 ? 0 : 2);
  EXPECT_DOUBLE_EQ(f.bayes_risk, 0.05 * 8 + (f.anomaly == 0 ? 0.0 : 3.0));
  EXPECT_NEAR(total, -f.bayes_risk, 1e-12);
  EXPECT_FALSE(env.any_live()) << "max_episodes = 1 leaves the slot idle";
}

TEST(VecEnvTest, HorizonStopsAgentsAndAddsThePenalty) {
  const EnvSpec spec = ScenarioSpec("num_processes: 3 num_agents: 2 horizon: 4 horizon_penalty: 10 sampling_cost: 0");
  VecEnv env(spec, 1, 1, 1);
  std::vector<uint8_t> legal(2 * spec.num_actions());
  int steps = 0;
  while (env.any_live()) {
    env.WriteLegalActions(legal);
    if (env.samples(0) == 4) {
      EXPECT_EQ(legal[0] + legal[1] + legal[2], 0) << "only stop is legal";
    }
    env.Step(std::vector<int32_t>{0, 1});
    ++steps;
    ASSERT_LE(steps, 5);
  }
  ASSERT_EQ(env.finished_count(), 1);
  EXPECT_EQ(env.finished_samples(0, 0), 4);
  EXPECT_EQ(env.finished(0).horizon_stopped, 2);
  EXPECT_DOUBLE_EQ(env.finished(0).terminal_cost, spec.terminal_cost[env.finished(0).wrong] + 20.0);
}

TEST(VecEnvTest, RejectsIllegalActionsAndDeclarations) {
  const EnvSpec spec = ScenarioSpec(
      "num_processes: 4 agent { processes: [0, 1] } agent { processes: [2, 3] } "
      "declaration: NOT_MINE");
  VecEnv env(spec, 1, 1);
  EXPECT_THROW(env.Step(std::vector<int32_t>{2, 2}), std::invalid_argument);  // agent 0 cannot sample 2
  EXPECT_THROW(env.Step(std::vector<int32_t>{0, 7}), std::invalid_argument);  // out of range
  EXPECT_EQ(env.samples(0), 0) << "a rejected step changes nothing";
  EXPECT_EQ(env.steps(0), 0);
  EXPECT_THROW(env.Step(std::vector<int32_t>{0}), std::invalid_argument);  // wrong count
  EXPECT_THROW(env.Step(std::vector<int32_t>{4, 2}, std::vector<int32_t>{3, 0}), std::invalid_argument);
  EXPECT_NO_THROW(env.Step(std::vector<int32_t>{4, 4}, std::vector<int32_t>{kNotMine, 3}));
}

TEST(VecEnvTest, NotMineIsCorrectExactlyWhenTheAnomalyIsElsewhere) {
  const EnvSpec spec = ScenarioSpec(
      "num_processes: 4 agent { processes: [0, 1] } agent { processes: [2, 3] } "
      "declaration: NOT_MINE");
  for (int h = 0; h < 4; ++h) {
    EXPECT_EQ(spec.DeclarationCorrect(0, kNotMine, h), h >= 2);
    EXPECT_EQ(spec.DeclarationCorrect(1, kNotMine, h), h < 2);
  }
}

TEST(VecEnvTest, LearnedDeclarationsMayNameAnyProcess) {
  const EnvSpec spec = ScenarioSpec(
      "num_processes: 4 agent { processes: [0, 1] } agent { processes: [2, 3] } "
      "declaration: LEARNED");
  ASSERT_EQ(spec.num_actions(), 8);
  VecEnv env(spec, 1, 9, 1);
  env.Step(std::vector<int32_t>{4 + 3, 4 + 0});  // agent 0 names 3 (not its own), agent 1 names 0
  ASSERT_EQ(env.finished_count(), 1);
  EXPECT_EQ(env.finished_declaration(0, 0), 3);
  EXPECT_EQ(env.finished_declaration(0, 1), 0);
}

TEST(VecEnvTest, EpisodesDependOnlyOnSeedAndIndex) {
  const EnvSpec spec = ScenarioSpec("num_processes: 5");
  VecEnv one(spec, 1, 77), many(spec, 3, 77);
  // Episode 0 runs in slot 0 of both; the same actions give the same observations.
  for (int t = 0; t < 50; ++t) {
    one.Step(std::vector<int32_t>{t % 5, (t + 2) % 5});
    many.Step(std::vector<int32_t>{t % 5, (t + 2) % 5, 0, 0, 1, 1});
    ASSERT_EQ(one.last_observation(0), many.last_observation(0));
    ASSERT_EQ(one.last_observation(1), many.last_observation(1));
  }
  VecEnv other_seed(spec, 1, 78);
  other_seed.Step(std::vector<int32_t>{0, 0});
  VecEnv again(spec, 1, 77);
  again.Step(std::vector<int32_t>{0, 0});
  EXPECT_NE(other_seed.last_observation(0), again.last_observation(0));
}

}  // namespace
}  // namespace marla
