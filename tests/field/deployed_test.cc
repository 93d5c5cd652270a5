// The deployed team: real marla-agent processes (or RunAgent on threads, where the test needs
// an agent's counters) with the field on loopback, against the simulator on the same seeds.
#include <gtest/gtest.h>
#include <signal.h>

#include <atomic>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <future>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "comparison/make_policy.h"
#include "env/config.h"
#include "env/episode_draws.h"
#include "env/vec_env.h"
#include "field/agent.h"
#include "field/field_server.h"
#include "field/field_wire.h"
#include "field/peer_frame.h"
#include "field/replay.h"
#include "process/checkpoint_file.h"
#include "process/subprocess.h"
#include "tests/field/deployed_util.h"
#include "tests/random_actor.h"
#include "tests/test_util.h"
#include "wire/curve.h"

namespace marla {
namespace {

using testing::ReadTextFile;
using testing::TempDir;
using testing::WaitUntil;
using namespace std::chrono_literals;

using testing::ConfigText;
using testing::ExpectSameEpisodes;
using testing::FieldThread;
using testing::kBin;
using testing::Options;
using testing::Played;
using testing::Simulate;
using testing::SpawnAgent;
using testing::WriteRandomActorCheckpoint;

struct Team {
  int agents;
  std::string policy;      // "checkpoint" for a random-actor checkpoint
  bool echo = false;       // env.peer_evidence_echo: the agents replay what their peers read of them
  bool quantized = false;  // messages: QUANTIZED_EVIDENCE, 2 bits: a sample's message waits for its value
  bool symbols = false;    // messages: LEARNED_SYMBOLS, 2 bits (3 if recurrent): the actor chooses what it sends
  bool recurrent = false;  // the checkpoint's actor is RECURRENT_EQUIVARIANT: each agent carries its state
  // With symbols: 5 bits, chosen after the sample (env.symbols_after_sample): the agent asks its
  // policy again once the field has answered.
  bool after_sample = false;
  // With after_sample: env.pooled_code_view, the observation pooled-code's view (read from the
  // symbols as they arrive).
  bool pooled_view = false;
};

class DeployedEqualsSimulated : public ::testing::TestWithParam<Team> {};

TEST_P(DeployedEqualsSimulated, SameSamplesDeclarationsAndRiskEveryEpisode) {
  const Team team = GetParam();
  const auto dir = TempDir("deployed-" + std::to_string(team.agents) + team.policy.substr(0, 5) +
                               (team.echo ? "-echo" : "") + (team.quantized ? "-quantized" : "") +
                               (team.symbols ? "-symbols" : "") + (team.recurrent ? "-recurrent" : "") +
                               (team.after_sample ? "-after" : "") + (team.pooled_view ? "-view" : ""),
                           true);
  std::string config_text = ConfigText(team.agents, team.echo ? "peer_evidence_echo: true" : "");
  if (team.quantized || team.symbols) {
    const size_t at = config_text.find("messages: LAST_ACTION");
    config_text.replace(
        at, std::strlen("messages: LAST_ACTION"),
        team.quantized ? "messages: QUANTIZED_EVIDENCE evidence_bits: 2"
        : team.after_sample
            ? std::string("messages: LEARNED_SYMBOLS symbol_bits: 5 own_last_sample: true symbols_after_sample: true") +
                  (team.pooled_view ? " pooled_code_view: true" : "")
        : team.recurrent
            // 8 symbols over 6 processes, 6 naming one; each symbol's count and the
            // agent's own last sample observed
            ? "messages: LEARNED_SYMBOLS symbol_bits: 3 peer_sample_counts: true own_last_sample: true"
            : "messages: LEARNED_SYMBOLS symbol_bits: 2");
  }
  const std::string config = (dir / "config.textproto").string();
  std::ofstream(config) << config_text;
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig(config_text, "<test>").env());
  std::string policy = team.policy;
  if (policy == "checkpoint") {
    WriteRandomActorCheckpoint(spec, config_text, (dir / "actor.ckpt").string(), team.recurrent);
    policy = "checkpoint:" + (dir / "actor.ckpt").string();
  }
  constexpr uint64_t kSeed = 2024;
  constexpr int64_t kEpisodes = 120;
  const std::vector<Played> simulated = Simulate(spec, policy, kSeed, kEpisodes);
  FieldThread field(Options(spec, kSeed, kEpisodes));
  std::vector<ChildProcess> agents;
  for (int k = 0; k < team.agents; ++k) {
    agents.push_back(SpawnAgent(config, k, field.endpoint(), policy, kSeed,
                                (dir / ("agent" + std::to_string(k) + ".log")).string()));
  }
  const FieldReport report = field.Join(120s);
  EXPECT_EQ(report.agent_timeouts, 0);
  EXPECT_EQ(report.refused, 0);
  ExpectSameEpisodes(simulated, report);
  for (ChildProcess& agent : agents) {
    ASSERT_TRUE(agent.WaitFor(10s)) << "an agent did not exit after the field's shutdown";
    EXPECT_TRUE(ExitedCleanly(*agent.status())) << DescribeWaitStatus(*agent.status());
  }
  std::filesystem::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(
    Teams, DeployedEqualsSimulated,
    ::testing::Values(Team{2, "fusion:0.9"}, Team{3, "fusion:0.9"}, Team{2, "checkpoint"}, Team{3, "checkpoint"},
                      Team{2, "checkpoint", true}, Team{3, "checkpoint", true}, Team{2, "aif-echo:0.9"},
                      Team{2, "fusion:0.9", false, true}, Team{3, "checkpoint", false, true},
                      Team{2, "aif:0.9", false, true}, Team{2, "checkpoint", false, false, true},
                      Team{3, "checkpoint", false, false, true}, Team{2, "checkpoint", false, false, false, true},
                      Team{3, "checkpoint", true, false, false, true}, Team{2, "checkpoint", false, false, true, true},
                      Team{2, "checkpoint", false, false, true, false, true},
                      Team{2, "fusion-code:0.9", false, false, true, false, true},
                      Team{2, "checkpoint", false, false, true, true, true},
                      Team{2, "fusion-code-compact:0.9", false, false, true, false, true},
                      Team{3, "pooled-code:0.9", false, false, true, false, true},
                      Team{3, "checkpoint", false, false, true, false, true, true}),
    [](const ::testing::TestParamInfo<Team>& team) {
      std::string name = std::to_string(team.param.agents);
      const std::string& policy = team.param.policy;
      name.append(policy == "checkpoint"                        ? "AgentsCheckpoint"
                  : policy.rfind("aif-echo", 0) == 0            ? "AgentsAifEcho"
                  : policy.rfind("aif", 0) == 0                 ? "AgentsAif"
                  : policy.rfind("pooled-code", 0) == 0         ? "AgentsPooledCode"
                  : policy.rfind("fusion-code-compact", 0) == 0 ? "AgentsFusionCodeCompact"
                  : policy.rfind("fusion-code", 0) == 0         ? "AgentsFusionCode"
                                                                : "AgentsFusion");
      if (team.param.echo) name.append("OnEchoAwareEvidence");
      if (team.param.quantized) name.append("OnQuantizedEvidence");
      if (team.param.symbols) name.append("OnLearnedSymbols");
      if (team.param.recurrent) name.append("Recurrent");
      if (team.param.after_sample) name.append("AfterTheSample");
      if (team.param.pooled_view) name.append("WithThePooledView");
      return name;
    });

// A replay file recorded from the simulator's own draws (every process at every step: agent k's
// step-s noise draw is shared by all processes, as in VecEnv) plays the simulated episodes.
TEST(DeployedReplay, ARecordingOfTheSimulatorPlaysTheSimulatedEpisodes) {
  const auto dir = TempDir("deployed-replay", true);
  const std::string config_text = ConfigText(2), config = (dir / "config.textproto").string();
  std::ofstream(config) << config_text;
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig(config_text, "<test>").env());
  constexpr uint64_t kSeed = 77;
  constexpr int64_t kEpisodes = 40;
  const std::vector<Played> simulated = Simulate(spec, "fusion:0.9", kSeed, kEpisodes);
  const std::string replay_path = (dir / "replay.csv").string();
  {
    std::ofstream out(replay_path);
    out << "episode,anomaly,agent,step,process,value\n";
    const std::vector<double> cdf = PriorCdf(spec);
    for (int64_t n = 0; n < kEpisodes; ++n) {
      const int anomaly = DrawAnomaly(cdf, kSeed, n);
      for (int k = 0; k < 2; ++k) {
        Rng noise = NoiseStream(kSeed, n, k);
        for (int step = 0; step < simulated[n].samples[k]; ++step) {
          const double z = noise.Normal();
          for (int i = 0; i < spec.num_processes; ++i) {
            char value[64];
            std::snprintf(value, sizeof value, "%.17g", (i == anomaly ? spec.anomaly_mean : 0.0) + spec.noise_std * z);
            out << n << ',' << anomaly << ',' << k << ',' << step << ',' << i << ',' << value << "\n";
          }
        }
      }
    }
  }
  const ReplaySource replay = ReplaySource::Load(replay_path, spec);
  FieldOptions options = Options(spec, /*seed=*/0, kEpisodes);  // the seed is not used for samples
  options.replay = &replay;
  FieldThread field(options);
  std::vector<ChildProcess> agents;
  for (int k = 0; k < 2; ++k) {
    agents.push_back(SpawnAgent(config, k, field.endpoint(), "fusion:0.9", kSeed,
                                (dir / ("agent" + std::to_string(k) + ".log")).string()));
  }
  const FieldReport report = field.Join(120s);
  EXPECT_EQ(report.replay_missing, 0);
  ExpectSameEpisodes(simulated, report);
  std::filesystem::remove_all(dir);
}

// A field killed mid-run leaves its results file with the episodes scored so far and perhaps a
// torn row; the field started again on it plays only the rest, and the file ends as one
// uninterrupted run's.
TEST(DeployedResume, ARestartedFieldPlaysOnlyTheEpisodesItsResultsFileLacks) {
  const auto dir = TempDir("deployed-resume", true);
  const std::string config_text = ConfigText(2), config = (dir / "config.textproto").string();
  std::ofstream(config) << config_text;
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig(config_text, "<test>").env());
  constexpr uint64_t kSeed = 31;
  constexpr int64_t kEpisodes = 30, kKept = 12;
  const auto play = [&](const std::string& results, const std::string& tag) {
    FieldOptions options = Options(spec, kSeed, kEpisodes);
    options.results_path = results;
    options.metrics_path = (dir / (tag + ".prom")).string();
    FieldThread field(options);
    std::vector<ChildProcess> agents;
    for (int k = 0; k < 2; ++k) {
      agents.push_back(SpawnAgent(config, k, field.endpoint(), "fusion:0.9", kSeed,
                                  (dir / (tag + std::to_string(k) + ".log")).string()));
    }
    FieldReport report = field.Join(120s);
    for (ChildProcess& agent : agents) EXPECT_TRUE(agent.WaitFor(10s)) << "an agent outlived the field";
    return report;
  };
  const std::string whole = (dir / "whole.csv").string(), resumed = (dir / "resumed.csv").string();
  const FieldReport first = play(whole, "whole");
  ASSERT_EQ(first.records.size(), static_cast<size_t>(kEpisodes)) << first.reason;
  const std::string whole_text = ReadTextFile(whole);
  size_t cut = 0;  // after the header and kKept rows, then half of the next row
  for (int64_t line = 0; line <= kKept; ++line) cut = whole_text.find('\n', cut) + 1;
  std::ofstream(resumed) << whole_text.substr(0, cut + 9);
  const FieldReport second = play(resumed, "resumed");
  EXPECT_EQ(second.resumed, kKept);
  EXPECT_EQ(second.episodes, kEpisodes);
  ASSERT_EQ(second.records.size(), static_cast<size_t>(kEpisodes - kKept));
  EXPECT_EQ(second.records.front().episode, kKept);
  EXPECT_EQ(ReadTextFile(resumed), whole_text);
  EXPECT_DOUBLE_EQ(second.bayes_risk.mean, first.bayes_risk.mean);
  // The metrics file (field/field_metrics.h) counts the resumed episodes with the rest.
  const std::string metrics = ReadTextFile(dir / "resumed.prom");
  EXPECT_NE(metrics.find("marla_field_episodes_total{field=\"resumed\"} 30\n"), std::string::npos) << metrics;
  EXPECT_NE(metrics.find("marla_field_episodes_resumed{field=\"resumed\"} 12\n"), std::string::npos);
  EXPECT_NE(metrics.find("marla_field_finished{field=\"resumed\"} 1\n"), std::string::npos);
  std::filesystem::remove_all(dir);
}

TEST(DeployedFaults, KilledAgentIsScoredItsPeersFinishAndARestartedOneRejoins) {
  const auto dir = TempDir("deployed-kill", true);
  const std::string config_text = ConfigText(3), config = (dir / "config.textproto").string();
  std::ofstream(config) << config_text;
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig(config_text, "<test>").env());
  FieldOptions options = Options(spec, 9, 400);
  // Above the agents' --peer-deadline-ms (2000, SpawnAgent) with room to spare: the killed agent's
  // last action can reach the field while its peer frames die unsent, so its live peers wait out
  // their whole peer deadline for it in the next round and must still act in time.
  options.act_deadline = 4000ms;
  FieldThread field(options);
  std::vector<ChildProcess> agents;
  for (int k = 0; k < 3; ++k) {
    agents.push_back(SpawnAgent(config, k, field.endpoint(), "fusion:0.9", 9,
                                (dir / ("agent" + std::to_string(k) + ".log")).string()));
  }
  ASSERT_TRUE(WaitUntil([&] { return field.episodes() >= 20; }, 60s));
  agents[1].Signal(SIGKILL);
  ASSERT_TRUE(agents[1].WaitFor(5s));
  const int64_t killed_at = field.episodes();
  // Its peers go on without it: episodes keep being scored.
  ASSERT_TRUE(WaitUntil([&] { return field.episodes() >= killed_at + 5; }, 60s)) << "the team hung without agent 1";
  agents[1] = SpawnAgent(config, 1, field.endpoint(), "fusion:0.9", 9, (dir / "agent1-restarted.log").string());
  const FieldReport report = field.Join(120s);
  ASSERT_EQ(report.records.size(), 400u);
  EXPECT_GE(report.agent_timeouts, 1);
  int64_t out_episodes = 0, back_after = -1;
  for (const FieldEpisode& e : report.records) {
    if (e.out[1]) ++out_episodes;
    if (e.episode > killed_at && !e.out[1] && e.samples[1] > 0 && back_after < 0) back_after = e.episode;
    if (e.out[1] && e.samples[1] == 0) {
      EXPECT_EQ(e.declarations[1], kNoDeclaration);
    }
    EXPECT_FALSE(e.out[0] || e.out[2]) << "a live agent was put out in episode " << e.episode;
  }
  EXPECT_GE(out_episodes, 5);
  EXPECT_GT(back_after, killed_at) << "the restarted agent never played again";
  // An episode agent 1 left without declaring is scored with that declaration wrong.
  for (const FieldEpisode& e : report.records) {
    if (e.out[1] && e.declarations[1] == kNoDeclaration) {
      EXPECT_GE(e.score.wrong, 1);
    }
  }
  for (ChildProcess& agent : agents) {
    ASSERT_TRUE(agent.WaitFor(10s));
    EXPECT_TRUE(ExitedCleanly(*agent.status())) << DescribeWaitStatus(*agent.status());
  }
  std::filesystem::remove_all(dir);
}

TEST(DeployedFaults, GarbageAndStrangersAreRefusedCountedAndChangeNothing) {
  const std::string config_text = ConfigText(2);
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig(config_text, "<test>").env());
  constexpr uint64_t kSeed = 31;
  constexpr int64_t kEpisodes = 150;
  const std::vector<Played> simulated = Simulate(spec, "fusion:0.9", kSeed, kEpisodes);
  FieldThread field(Options(spec, kSeed, kEpisodes));
  std::atomic<bool> stop{false};
  std::vector<AgentReport> reports(2);
  std::vector<std::unique_ptr<TeamPolicy>> policies;
  std::vector<std::thread> threads;
  std::vector<AgentOptions> agent_options(2);
  for (int k = 0; k < 2; ++k) {
    AgentOptions& o = agent_options[k];
    o.spec = spec;
    o.agent = k;
    o.seed = kSeed;
    o.field = field.endpoint();
    o.peer_deadline = 2000ms;
    o.stop = &stop;
    policies.push_back(MakePolicy("fusion:0.9", spec, kSeed));
  }
  // Frames that must be refused go to agent 0 before the run starts: the field waits for both
  // agents, so agent 0 is up (and joined) while agent 1 is not yet.
  threads.emplace_back([&] { reports[0] = RunAgent(agent_options[0], *policies[0]); });
  ASSERT_TRUE(WaitUntil([&] { return !field.peer_endpoint(0).empty(); }, 30s));
  zmq::context_t context;
  zmq::socket_t stranger(context, zmq::socket_type::push);
  stranger.set(zmq::sockopt::linger, 1000);
  stranger.connect(field.peer_endpoint(0));
  const std::string junk = "not a frame";
  stranger.send(zmq::buffer(junk));
  PeerFrame impostor{0, 1, 1, 0, 0};  // claims to be agent 0 itself
  stranger.send(zmq::buffer(EncodePeerFrame(impostor)));
  zmq::socket_t field_junk(context, zmq::socket_type::dealer);
  field_junk.set(zmq::sockopt::linger, 1000);
  field_junk.connect(field.endpoint());
  field_junk.send(zmq::buffer(junk));
  AgentEnvelope wrong_agent;
  wrong_agent.mutable_hello()->set_agent(7);
  wrong_agent.mutable_hello()->set_peer_endpoint("tcp://127.0.0.1:1");
  wrong_agent.mutable_hello()->set_scenario(spec.Describe());
  field_junk.send(zmq::buffer(Serialize(wrong_agent)));
  threads.emplace_back([&] { reports[1] = RunAgent(agent_options[1], *policies[1]); });
  // And while it plays: a frame of another team (wrong token) from a stranger.
  ASSERT_TRUE(WaitUntil([&] { return field.episodes() >= 10; }, 60s));
  PeerFrame other_team{1, 1, 1, 11, 12345};
  stranger.send(zmq::buffer(EncodePeerFrame(other_team)));
  const FieldReport report = field.Join(120s);
  for (std::thread& t : threads) t.join();
  ExpectSameEpisodes(simulated, report);
  EXPECT_GE(report.refused, 2) << "the field's junk and the out-of-range agent";
  // The stranger's frames wait unverified until agent 0 knows the team token, then are refused.
  EXPECT_EQ(reports[0].refused["size"], 1);
  EXPECT_GE(reports[0].refused["team"], 1);
  EXPECT_EQ(reports[0].exit_code, 0);
  EXPECT_EQ(reports[1].exit_code, 0);
  EXPECT_EQ(reports[0].lost + reports[1].lost, 0);
}

// With keys, every link is CurveZMQ: the team plays the simulated episodes, and a stranger (a
// key not on the list, or no key) gets nothing into an agent: its frames never reach the agent's
// code (refused at the handshake), so nothing is even counted there.
TEST(DeployedCurve, AnEncryptedTeamPlaysTheSimulatedEpisodesAndStrangersGetNothingIn) {
  const auto dir = TempDir("deployed-curve", true);
  for (const char* name : {"field", "agent-0", "agent-1", "stranger"}) WriteKeyPair((dir / name).string());
  auto secret = [&](const std::string& name) { return ReadSecretKey((dir / (name + ".secret")).string()); };
  auto pub = [&](const std::string& name) { return ReadPublicKey((dir / (name + ".public")).string()); };
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig(ConfigText(2), "<test>").env());
  constexpr uint64_t kSeed = 12;
  constexpr int64_t kEpisodes = 100;
  const std::vector<Played> simulated = Simulate(spec, "fusion:0.9", kSeed, kEpisodes);
  FieldOptions field_options = Options(spec, kSeed, kEpisodes);
  field_options.curve_secret = secret("field");
  field_options.allowed = {pub("agent-0"), pub("agent-1")};
  FieldThread field(field_options);
  std::atomic<bool> stop{false};
  std::vector<AgentOptions> options(2);
  std::vector<AgentReport> reports(2);
  std::vector<std::unique_ptr<TeamPolicy>> policies;
  for (int k = 0; k < 2; ++k) {
    options[k].spec = spec;
    options[k].agent = k;
    options[k].seed = kSeed;
    options[k].field = field.endpoint();
    options[k].peer_deadline = 2000ms;
    options[k].stop = &stop;
    options[k].curve_secret = secret("agent-" + std::to_string(k));
    options[k].field_public = pub("field");
    options[k].agent_public = {pub("agent-0"), pub("agent-1")};
    policies.push_back(MakePolicy("fusion:0.9", spec, kSeed));
  }
  std::vector<std::thread> threads;
  threads.emplace_back([&] { reports[0] = RunAgent(options[0], *policies[0]); });
  ASSERT_TRUE(WaitUntil([&] { return !field.peer_endpoint(0).empty(); }, 30s));
  zmq::context_t context;
  zmq::socket_t keyed_stranger(context, zmq::socket_type::push), plain_stranger(context, zmq::socket_type::push);
  MakeCurveClient(keyed_stranger, secret("stranger"), pub("agent-0"));
  for (zmq::socket_t* s : {&keyed_stranger, &plain_stranger}) {
    s->set(zmq::sockopt::linger, 0);
    s->connect(field.peer_endpoint(0));
    (void)s->send(zmq::buffer(std::string("not a frame")), zmq::send_flags::dontwait);
  }
  threads.emplace_back([&] { reports[1] = RunAgent(options[1], *policies[1]); });
  const FieldReport report = field.Join(120s);
  for (std::thread& t : threads) t.join();
  ExpectSameEpisodes(simulated, report);
  EXPECT_TRUE(reports[0].refused.empty()) << "a stranger's frame reached the agent";
  EXPECT_EQ(reports[0].lost + reports[1].lost, 0);
  std::filesystem::remove_all(dir);
}

// The peer-evidence fit of a large scenario (about a minute at M = 100, K = 8) runs where the
// agent's env is first made; SIGTERM stops it at once instead of waiting for it to finish.
TEST(DeployedFaults, AnAgentAskedToStopWhileItsScenarioIsFittedExitsAtOnce) {
  const auto dir = TempDir("deployed-stop-fit", true);
  const std::string config = (dir / "config.textproto").string(), log = (dir / "agent.log").string();
  const std::string text = "env { num_processes: 100 num_agents: 8 messages: LAST_ACTION peer_evidence: true }";
  std::ofstream(config) << text;
  // An actor that observes peer evidence, from a checkpoint that holds no increments: the agent
  // fits the scenario's (--refit-observation-model), which takes tens of seconds at this size.
  // A classical rule fits nothing (it reads the messages itself).
  Checkpoint checkpoint;
  *checkpoint.mutable_config() = ParseExperimentConfig(text, "<test>");
  *checkpoint.mutable_actor() =
      testing::RandomLinearActor(MakeEnvSpec(checkpoint.config().env(), "<test>"), 3, 1.0, 0.0f);
  const std::string checkpoint_path = (dir / "no-increments.ckpt").string();
  WriteCheckpoint(checkpoint_path, checkpoint);
  ChildProcess agent = SpawnAgent(config, 0, "tcp://127.0.0.1:9", "checkpoint:" + checkpoint_path, 1, log,
                                  {"--refit-observation-model"});
  ASSERT_TRUE(WaitUntil(
      [&] { return ReadTextFile(log).find("fitting the peer-evidence increments") != std::string::npos; }, 30s))
      << ReadTextFile(log);
  agent.Signal(SIGTERM);
  ASSERT_TRUE(agent.WaitFor(10s)) << "the agent went on fitting after SIGTERM";
  EXPECT_TRUE(ExitedCleanly(*agent.status())) << DescribeWaitStatus(*agent.status());
  EXPECT_NE(ReadTextFile(log).find("stopped while fitting the aif increments"), std::string::npos) << ReadTextFile(log);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace marla
