// The deployed team against a hostile neighbour (docs/reliability.md, "The deployed team under
// attack"): each attack is refused and counted, and the team's episodes stay those of the
// simulator, bit for bit. Real marla-agent and marla-field processes where the attack is on the
// process; RunAgent on a thread where the test reads an agent's counters.
#include <gtest/gtest.h>
#include <signal.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "env/scenario_identity.h"
#include "field/agent.h"
#include "field/field_wire.h"
#include "field/peer_frame.h"
#include "field/results_file.h"
#include "tests/field/deployed_util.h"
#include "wire/curve.h"

namespace marla {
namespace {

using namespace testing;  // NOLINT(google-build-using-namespace): the deployed-test helpers

// Receives one FieldEnvelope on a DEALER within `timeout`.
std::optional<FieldEnvelope> ReceiveWithin(zmq::socket_t& dealer, std::chrono::milliseconds timeout) {
  zmq::pollitem_t item{dealer.handle(), 0, ZMQ_POLLIN, 0};
  if (zmq::poll(&item, 1, timeout) <= 0) return std::nullopt;
  zmq::message_t frame;
  if (!dealer.recv(frame, zmq::recv_flags::dontwait)) return std::nullopt;
  return ParseFieldEnvelope(frame);
}

AgentEnvelope Hello(const EnvSpec& spec, int64_t agent, const std::string& endpoint) {
  AgentEnvelope envelope;
  AgentHello& hello = *envelope.mutable_hello();
  hello.set_agent(agent);
  hello.set_peer_endpoint(endpoint);
  hello.set_scenario(spec.Describe());
  hello.set_scenario_identity(ScenarioIdentity(spec));
  return envelope;
}

struct ThreadAgents {
  std::atomic<bool> stop{false};
  std::vector<AgentOptions> options;
  std::vector<AgentReport> reports;
  std::vector<std::unique_ptr<TeamPolicy>> policies;
  std::vector<std::thread> threads;

  ThreadAgents(const EnvSpec& spec, uint64_t seed, const std::string& field, int count)
      : options(count), reports(count) {
    for (int k = 0; k < count; ++k) {
      options[k].spec = spec;
      options[k].agent = k;
      options[k].seed = seed;
      options[k].field = field;
      options[k].peer_deadline = 2000ms;
      options[k].stop = &stop;
      policies.push_back(MakePolicy("fusion:0.9", spec, seed));
    }
  }
  void Start(int k) {
    threads.emplace_back([this, k] { reports[k] = RunAgent(options[k], *policies[k]); });
  }
  ~ThreadAgents() {
    stop = true;
    for (std::thread& t : threads) t.join();
  }
  void JoinAll() {
    for (std::thread& t : threads) t.join();
    threads.clear();
  }
};

// A hello with an endpoint ZeroMQ cannot connect to would reach every other agent in the next
// FieldRound and make its connect() throw: the field refuses it, and the team plays on.
TEST(RedTeam, AHelloWithAnUnusableEndpointIsRefusedAndTheTeamPlaysOn) {
  const auto dir = TempDir("redteam-endpoint", true);
  const std::string config_text = ConfigText(2), config = (dir / "config.textproto").string();
  std::ofstream(config) << config_text;
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig(config_text, "<test>").env());
  constexpr uint64_t kSeed = 41;
  constexpr int64_t kEpisodes = 60;
  const std::vector<Played> simulated = Simulate(spec, "fusion:0.9", kSeed, kEpisodes);
  FieldThread field(Options(spec, kSeed, kEpisodes));
  std::vector<ChildProcess> agents;
  agents.push_back(SpawnAgent(config, 0, field.endpoint(), "fusion:0.9", kSeed, (dir / "agent0.log").string()));
  ASSERT_TRUE(WaitUntil([&] { return !field.peer_endpoint(0).empty(); }, 30s));
  zmq::context_t context;
  zmq::socket_t outsider(context, zmq::socket_type::dealer);
  outsider.set(zmq::sockopt::linger, 0);
  outsider.connect(field.endpoint());
  const std::string bad[] = {"tcp://127.0.0.1", "tcp://127.0.0.1:*", "ipc:///" + std::string(200, 'x'),
                             "tcp://10.0.0.1:1;127.0.0.1:2"};
  for (const std::string& endpoint : bad) {
    outsider.send(zmq::buffer(Serialize(Hello(spec, 1, endpoint))));
    const std::optional<FieldEnvelope> reply = ReceiveWithin(outsider, 10s);
    ASSERT_TRUE(reply && reply->has_dropped()) << endpoint << ": the field took the seat";
    EXPECT_TRUE(reply->dropped().final());
    EXPECT_NE(reply->dropped().reason().find("peer_endpoint"), std::string::npos) << reply->dropped().reason();
  }
  // 2^32 + 1 would be seat 1 if truncated to int32: the hello's agent is read whole.
  outsider.send(zmq::buffer(Serialize(Hello(spec, (int64_t{1} << 32) + 1, "tcp://127.0.0.1:9"))));
  const std::optional<FieldEnvelope> reply = ReceiveWithin(outsider, 10s);
  ASSERT_TRUE(reply && reply->has_dropped());
  EXPECT_NE(reply->dropped().reason().find("agent 4294967297 out of range 0..1"), std::string::npos);
  agents.push_back(SpawnAgent(config, 1, field.endpoint(), "fusion:0.9", kSeed, (dir / "agent1.log").string()));
  const FieldReport report = field.Join(120s);
  ExpectSameEpisodes(simulated, report);
  EXPECT_EQ(report.refused_hellos, 5);
  for (ChildProcess& agent : agents) {
    ASSERT_TRUE(agent.WaitFor(10s));
    EXPECT_TRUE(ExitedCleanly(*agent.status())) << DescribeWaitStatus(*agent.status());
  }
  std::filesystem::remove_all(dir);
}

// An agent does not rely on the field's check: a FieldRound naming an endpoint it cannot
// connect to leaves that peer unreachable, counted, and the agent plays its round.
TEST(RedTeam, AnAgentToldAnUnusablePeerEndpointCountsItAndActs) {
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig(ConfigText(2), "<test>").env());
  zmq::context_t context;
  zmq::socket_t fake_field(context, zmq::socket_type::router);
  fake_field.set(zmq::sockopt::linger, 0);
  fake_field.bind("tcp://127.0.0.1:*");
  ThreadAgents team(spec, 3, fake_field.get(zmq::sockopt::last_endpoint), 1);
  team.options[0].peer_deadline = 100ms;
  team.Start(0);
  const auto receive = [&](zmq::message_t& routing) -> std::optional<AgentEnvelope> {
    zmq::pollitem_t item{fake_field.handle(), 0, ZMQ_POLLIN, 0};
    if (zmq::poll(&item, 1, 10s) <= 0) return std::nullopt;
    zmq::message_t payload;
    (void)fake_field.recv(routing);
    (void)fake_field.recv(payload);
    return ParseAgentEnvelope(payload);
  };
  zmq::message_t routing;
  const std::optional<AgentEnvelope> hello = receive(routing);
  ASSERT_TRUE(hello && hello->has_hello());
  const std::string id = routing.to_string();
  const auto send = [&](const FieldEnvelope& envelope) {
    fake_field.send(zmq::buffer(id), zmq::send_flags::sndmore);
    fake_field.send(zmq::buffer(Serialize(envelope)));
  };
  FieldEnvelope round;
  round.mutable_round()->set_episode(0);
  round.mutable_round()->set_round(1);
  round.mutable_round()->set_team_token(7);
  for (const char* endpoint : {"", "tcp://127.0.0.1"}) {
    round.mutable_round()->add_alive(true);
    round.mutable_round()->add_peer_endpoint(endpoint);
  }
  send(round);
  const std::optional<AgentEnvelope> act = receive(routing);
  ASSERT_TRUE(act && act->has_act()) << "the agent did not act";
  EXPECT_EQ(act->act().round(), 1u);
  FieldEnvelope shutdown;
  shutdown.mutable_shutdown();
  send(shutdown);
  team.JoinAll();
  EXPECT_EQ(team.reports[0].exit_code, 0) << team.reports[0].reason;
  EXPECT_EQ(team.reports[0].refused["peer_endpoint"], 1);
}

// The hello's scenario identity covers the prior (Describe() did not): an agent built for a
// skewed prior is refused by a uniform-prior field, naming the field, and exits 2.
TEST(RedTeam, AnAgentOfAnotherScenarioIsRefusedNamingTheField) {
  const auto dir = TempDir("redteam-scenario", true);
  const std::string config_text = ConfigText(2), skewed = (dir / "skewed.textproto").string();
  std::string skewed_text = config_text;
  skewed_text.insert(skewed_text.rfind('}'), " prior: 0.5 prior: 0.1 prior: 0.1 prior: 0.1 prior: 0.1 prior: 0.1 ");
  std::ofstream(skewed) << skewed_text;
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig(config_text, "<test>").env());
  FieldThread field(Options(spec, 5, 10));
  ChildProcess agent = SpawnAgent(skewed, 0, field.endpoint(), "fusion:0.9", 5, (dir / "agent.log").string());
  ASSERT_TRUE(agent.WaitFor(30s)) << "the agent of another scenario was admitted";
  EXPECT_EQ(WEXITSTATUS(*agent.status()), 2);
  const std::string log = ReadTextFile(dir / "agent.log");
  EXPECT_NE(log.find("scenario differs in prior: the field's is \"0.16666666666666666,"), std::string::npos) << log;
  std::filesystem::remove_all(dir);
}

// What an operator gets wrong at the command line exits 2 with the reason, like a bad config.
TEST(RedTeam, BadInvocationsExitTwoAndSayWhy) {
  const auto dir = TempDir("redteam-invocation", true);
  const std::string config = (dir / "config.textproto").string();
  std::ofstream(config) << ConfigText(2);
  const auto exit_of = [&](const std::vector<std::string>& argv, const std::string& log) {
    ChildProcess child = ChildProcess::Spawn(argv, (dir / log).string());
    EXPECT_TRUE(child.WaitFor(20s)) << argv[0] << " did not exit";
    return child.status() ? WEXITSTATUS(*child.status()) : -1;
  };
  EXPECT_EQ(exit_of({kBin + "/marla-agent", "--config", config, "--agent", "0", "--field", "tcp://127.0.0.1:9",
                     "--advertise", "tcp://127.0.0.1"},
                    "advertise.log"),
            2);
  EXPECT_NE(ReadTextFile(dir / "advertise.log").find("--advertise \"tcp://127.0.0.1\" has no port"), std::string::npos);
  EXPECT_EQ(exit_of({kBin + "/marla-agent", "--config", config, "--agent", "0", "--field", "tcp://127.0.0.1:9",
                     "--peer-deadline-ms", "soon"},
                    "option.log"),
            2);
  EXPECT_EQ(exit_of({kBin + "/marla-field", "--config", config, "--episodes", "0"}, "field-option.log"), 2);
  EXPECT_EQ(exit_of({kBin + "/marla-field", "--config", config, "--results", "/dev/zero"}, "dev-zero.log"), 2);
  EXPECT_NE(ReadTextFile(dir / "dev-zero.log").find("/dev/zero is not a regular file"), std::string::npos);
  EXPECT_EQ(exit_of({kBin + "/marla-field", "--config", dir.string()}, "config-dir.log"), 2);
  std::filesystem::remove_all(dir);
}

// Two fields on one results file would interleave their rows (and the second one's cut of a
// torn row would remove the first one's rows): the second is refused, naming the first.
TEST(RedTeam, ASecondFieldOnOneResultsFileIsRefusedNamingTheFirst) {
  const auto dir = TempDir("redteam-lock", true);
  const std::string config = (dir / "config.textproto").string(), results = (dir / "results.csv").string();
  std::ofstream(config) << ConfigText(2);
  ChildProcess first =
      ChildProcess::Spawn({kBin + "/marla-field", "--config", config, "--results", results, "--join-timeout-s", "120"},
                          (dir / "first.log").string());
  const std::string holder = "pid " + std::to_string(first.pid()) + " on ";
  ASSERT_TRUE(WaitUntil([&] { return ReadTextFile(results + ".lock").rfind(holder, 0) == 0; }, 30s))
      << "the first field did not take the lock";
  ChildProcess second = ChildProcess::Spawn({kBin + "/marla-field", "--config", config, "--results", results},
                                            (dir / "second.log").string());
  ASSERT_TRUE(second.WaitFor(20s)) << "a second field on the same results file ran";
  EXPECT_EQ(WEXITSTATUS(*second.status()), 2);
  const std::string log = ReadTextFile(dir / "second.log");
  EXPECT_NE(log.find("the results file " + results + " is in use by another marla-field (\"" + holder),
            std::string::npos)
      << log;
  first.Signal(SIGTERM);
  ASSERT_TRUE(first.WaitFor(20s));
  EXPECT_EQ(ReadTextFile(results), FieldResultsHeader(2) + "\n") << "the refused field wrote to the file";
  std::filesystem::remove_all(dir);
}

// Frames only a teammate (or someone who read the plaintext token) could send, for rounds no
// peer can be in, would push the real peer's message out of a bounded inbox; frames before an
// agent's first round could crowd out a peer's first frame. They are refused as outside the
// window, and every held frame that is pushed out is counted: nothing valid is lost.
TEST(RedTeam, FramesOutsideThePlausibleWindowAreRefusedAndNothingValidIsLost) {
  const auto dir = TempDir("redteam-window", true);
  const std::string config_text = ConfigText(2), config = (dir / "config.textproto").string();
  std::ofstream(config) << config_text;
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig(config_text, "<test>").env());
  constexpr uint64_t kSeed = 23;
  constexpr int64_t kEpisodes = 80;
  constexpr uint32_t kToken = 0x2468ACE1;
  const std::vector<Played> simulated = Simulate(spec, "fusion:0.9", kSeed, kEpisodes);
  FieldOptions options = Options(spec, kSeed, kEpisodes);
  options.team_token = kToken;
  FieldThread field(options);
  ThreadAgents team(spec, kSeed, field.endpoint(), 1);
  team.Start(0);
  ASSERT_TRUE(WaitUntil([&] { return !field.peer_endpoint(0).empty(); }, 30s));
  zmq::context_t context;
  zmq::socket_t attacker(context, zmq::socket_type::push);
  attacker.set(zmq::sockopt::linger, 2000);
  attacker.set(zmq::sockopt::sndhwm, 100000);
  attacker.connect(field.peer_endpoint(0));
  // Before agent 0's first round: 100 well-formed round-1 frames of other teams.
  constexpr int kGarbage = 100;
  for (int i = 0; i < kGarbage; ++i) {
    attacker.send(zmq::buffer(EncodePeerFrame({1, 2, 1, 0, 1000u + static_cast<uint32_t>(i)})));
  }
  ChildProcess peer = SpawnAgent(config, 1, field.endpoint(), "fusion:0.9", kSeed, (dir / "agent1.log").string());
  ASSERT_TRUE(WaitUntil([&] { return field.episodes() >= 1; }, 60s));
  // While the team plays: rounds no peer can be in yet, and far-off episodes, with the token.
  std::atomic<bool> flooding{true};
  std::atomic<int64_t> flood_sent{0};
  std::thread flood([&] {
    uint32_t i = 0;
    while (flooding) {
      for (int burst = 0; burst < 20; ++burst, ++i) {
        const uint32_t episode = static_cast<uint32_t>(field.episodes());
        const PeerFrame far_round{1, 3, 100000 + i, episode, kToken};
        const PeerFrame far_episode{1, 3, 1, 1000000 + i, kToken};
        const PeerFrame late_round{1, 3, 2 + (i % 50), episode + 1, kToken};
        for (const PeerFrame& f : {far_round, far_episode, late_round}) {
          if (attacker.send(zmq::buffer(EncodePeerFrame(f)), zmq::send_flags::dontwait)) ++flood_sent;
        }
      }
      std::this_thread::sleep_for(2ms);  // pacing the flood, not waiting for anything
    }
  });
  const FieldReport report = field.Join(180s);
  flooding = false;
  flood.join();
  team.JoinAll();
  ExpectSameEpisodes(simulated, report);
  const AgentReport& agent = team.reports[0];
  EXPECT_EQ(agent.lost, 0) << "the real peer's messages were pushed out";
  EXPECT_EQ(agent.refused.count("team") ? agent.refused.at("team") : 0, kGarbage - agent.evicted_unverified)
      << "every frame of another team is refused or counted as pushed out";
  EXPECT_GT(agent.refused.count("window") ? agent.refused.at("window") : 0, 0);
  EXPECT_GT(flood_sent.load(), 1000);
  EXPECT_GT(agent.evicted_future, 0) << "the far-off episodes' frames were not bounded";
  ASSERT_TRUE(peer.WaitFor(10s));
  EXPECT_TRUE(ExitedCleanly(*peer.status())) << DescribeWaitStatus(*peer.status());
  std::filesystem::remove_all(dir);
}

// Under CURVE with K = 3, a team member could put another member's id in its frames, or take
// another member's seat, unless the sender and the seat are tied to the key: both are refused
// and counted.
TEST(RedTeam, UnderCurveAMemberCannotSpeakForAnotherOrTakeItsSeat) {
  const auto dir = TempDir("redteam-curve", true);
  for (const char* name : {"field", "agent-0", "agent-1", "agent-2"}) WriteKeyPair((dir / name).string());
  auto secret = [&](const std::string& name) { return ReadSecretKey((dir / (name + ".secret")).string()); };
  auto pub = [&](const std::string& name) { return ReadPublicKey((dir / (name + ".public")).string()); };
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig(ConfigText(3), "<test>").env());
  constexpr uint64_t kSeed = 19;
  constexpr int64_t kEpisodes = 120;
  constexpr uint32_t kToken = 0x13572468;
  const std::vector<Played> simulated = Simulate(spec, "fusion:0.9", kSeed, kEpisodes);
  FieldOptions field_options = Options(spec, kSeed, kEpisodes);
  field_options.curve_secret = secret("field");
  field_options.agent_public = {pub("agent-0"), pub("agent-1"), pub("agent-2")};
  field_options.allowed = {field_options.agent_public.begin(), field_options.agent_public.end()};
  field_options.team_token = kToken;
  FieldThread field(field_options);
  ThreadAgents team(spec, kSeed, field.endpoint(), 3);
  for (int k = 0; k < 3; ++k) {
    team.options[k].curve_secret = secret("agent-" + std::to_string(k));
    team.options[k].field_public = pub("field");
    team.options[k].agent_public = field_options.agent_public;
  }
  team.Start(0);
  ASSERT_TRUE(WaitUntil([&] { return !field.peer_endpoint(0).empty(); }, 30s));
  // Agent 2's key, speaking as agent 1: to agent 0's inbox, and to the field for seat 1.
  zmq::context_t context;
  zmq::socket_t forger(context, zmq::socket_type::push), seat_taker(context, zmq::socket_type::dealer);
  MakeCurveClient(forger, secret("agent-2"), pub("agent-0"));
  MakeCurveClient(seat_taker, secret("agent-2"), pub("field"));
  forger.set(zmq::sockopt::linger, 2000);
  seat_taker.set(zmq::sockopt::linger, 0);
  forger.connect(field.peer_endpoint(0));
  seat_taker.connect(field.endpoint());
  seat_taker.send(zmq::buffer(Serialize(Hello(spec, 1, "tcp://127.0.0.1:9"))));
  const std::optional<FieldEnvelope> reply = ReceiveWithin(seat_taker, 10s);
  ASSERT_TRUE(reply && reply->has_dropped()) << "agent 2's key took seat 1";
  EXPECT_NE(reply->dropped().reason().find("agent 1's seat needs agent 1's key"), std::string::npos);
  constexpr int kForged = 10;
  for (int i = 0; i < kForged; ++i) forger.send(zmq::buffer(EncodePeerFrame({1, 4, 1, 0, kToken})));
  team.Start(1);
  team.Start(2);
  ASSERT_TRUE(WaitUntil([&] { return field.episodes() >= 10; }, 60s));
  for (int i = 0; i < kForged; ++i) {
    const uint32_t episode = static_cast<uint32_t>(field.episodes());
    forger.send(zmq::buffer(EncodePeerFrame({1, 4, 2, episode, kToken})));
  }
  const FieldReport report = field.Join(120s);
  team.JoinAll();
  ExpectSameEpisodes(simulated, report);
  EXPECT_EQ(team.reports[0].refused["forged_sender"], 2 * kForged);
  for (const AgentReport& r : team.reports) EXPECT_EQ(r.lost, 0);
  EXPECT_EQ(report.refused_hellos, 1);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace marla
