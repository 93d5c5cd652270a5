#include "env/config.h"

#include <gtest/gtest.h>

#include <cctype>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

TEST(ConfigTest, AcceptsTheDocumentedEnvSection) {
  const std::string text = R"(
env {
  num_processes: 10
  anomaly_mean: 1.0
  noise_std: 1.5
  sampling_cost: 0.01
  terminal_cost: [0, 1, 2]
  horizon: 300
  messages: LAST_ACTION
  declaration: ARGMAX_POSTERIOR
  agent { processes: [0, 1, 2, 3, 4, 5] }
  agent { processes: [4, 5, 6, 7, 8, 9] }
})";
  const EnvSpec spec = MakeEnvSpec(ParseExperimentConfig(text, "t").env());
  EXPECT_EQ(spec.num_processes, 10);
  EXPECT_EQ(spec.num_agents, 2);
  EXPECT_EQ(spec.access[0], (std::vector<int>{0, 1, 2, 3, 4, 5}));
  EXPECT_EQ(spec.access[1], (std::vector<int>{4, 5, 6, 7, 8, 9}));
  EXPECT_TRUE(spec.can_sample(0, 5));
  EXPECT_FALSE(spec.can_sample(0, 6));
  EXPECT_EQ(spec.terminal_cost, (std::vector<double>{0, 1, 2}));
  EXPECT_TRUE(spec.restricted());
}

TEST(ConfigTest, DefaultsAreTheAuthorsSettings) {
  const EnvSpec spec = SpecFromText("");
  EXPECT_EQ(spec.num_processes, 10);
  EXPECT_EQ(spec.num_agents, 2);
  EXPECT_DOUBLE_EQ(spec.anomaly_mean, 1.0);
  EXPECT_DOUBLE_EQ(spec.noise_std, 1.5);
  EXPECT_EQ(spec.horizon, 300);
  EXPECT_EQ(spec.terminal_cost, (std::vector<double>{0, 1, 2}));
  EXPECT_EQ(spec.messages, LAST_ACTION);
  EXPECT_FALSE(spec.restricted());
  EXPECT_DOUBLE_EQ(spec.prior[3], 0.1);
}

TEST(ConfigTest, AnAgentWithoutProcessesSamplesAll) {
  const EnvSpec spec = SpecFromText("num_processes: 4 agent {} agent { processes: [1] }");
  EXPECT_EQ(spec.access[0], (std::vector<int>{0, 1, 2, 3}));
  EXPECT_EQ(spec.access[1], (std::vector<int>{1}));
}

TEST(ConfigTest, LayoutPresetsMatchThePaper) {
  EXPECT_EQ(LayoutAccessSets(OVERLAP, 10, 2), (std::vector<std::vector<int>>{{0, 1, 2, 3, 4, 5}, {4, 5, 6, 7, 8, 9}}));
  EXPECT_EQ(LayoutAccessSets(NO_OVERLAP, 10, 2), (std::vector<std::vector<int>>{{0, 1, 2, 3, 4}, {5, 6, 7, 8, 9}}));
  EXPECT_EQ(LayoutAccessSets(INDEPENDENT, 3, 2), (std::vector<std::vector<int>>{{0, 1, 2}, {0, 1, 2}}));
  EXPECT_EQ(SpecFromText("layout: NO_OVERLAP num_agents: 3 num_processes: 9").access[2], (std::vector<int>{6, 7, 8}));
}

TEST(ConfigTest, DefaultTerminalCostCountsWrongAgents) {
  EXPECT_EQ(SpecFromText("num_agents: 3").terminal_cost, (std::vector<double>{0, 1, 2, 3}));
}

struct BadConfig {
  const char* body;
  const char* field;  // must appear in the error
  const char* value;  // must appear in the error
};

void PrintTo(const BadConfig& bad, std::ostream* out) { *out << "env { " << bad.body << " }"; }

class BadConfigTest : public ::testing::TestWithParam<BadConfig> {};

TEST_P(BadConfigTest, NamesTheFieldAndTheValue) {
  const BadConfig& bad = GetParam();
  try {
    SpecFromText(bad.body);
    FAIL() << "accepted: " << bad.body;
  } catch (const ConfigError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(bad.field), std::string::npos) << what;
    EXPECT_NE(what.find(bad.value), std::string::npos) << what;
  }
}

INSTANTIATE_TEST_SUITE_P(
    Each, BadConfigTest,
    ::testing::Values(
        BadConfig{"num_processes: 1", "num_processes", "1"}, BadConfig{"num_processes: -3", "num_processes", "-3"},
        BadConfig{"noise_std: 0", "noise_std", "0"}, BadConfig{"noise_std: -1.5", "noise_std", "-1.5"},
        BadConfig{"noise_std: nan", "noise_std", "nan"}, BadConfig{"anomaly_mean: 0", "anomaly_mean", "0"},
        BadConfig{"sampling_cost: -0.01", "sampling_cost", "-0.01"},
        BadConfig{"sampling_cost: inf", "sampling_cost", "inf"},
        BadConfig{"terminal_cost: [0, 1]", "terminal_cost", "2 values"},
        BadConfig{"terminal_cost: [0, -1, 2]", "terminal_cost[1]", "-1"}, BadConfig{"horizon: 0", "horizon", "0"},
        BadConfig{"horizon_penalty: -5", "horizon_penalty", "-5"},
        BadConfig{"num_processes: 4 agent { processes: [] } agent { processes: [4] }", "agent[1].processes", "4"},
        BadConfig{"agent { processes: [-1] }", "agent[0].processes", "-1"},
        BadConfig{"agent { processes: [2, 2] }", "agent[0].processes", "2"},
        BadConfig{"num_agents: 0", "num_agents", "0"}, BadConfig{"num_agents: 3 agent {} agent {}", "num_agents", "3"},
        BadConfig{"layout: OVERLAP agent {}", "layout", "OVERLAP"},
        BadConfig{"messages: MESSAGES_UNSPECIFIED", "messages", "MESSAGES_UNSPECIFIED"},
        BadConfig{"num_processes: 3 prior: [0.5, 0.5]", "prior", "2 values"},
        BadConfig{"num_processes: 2 prior: [0.5, 0.6]", "prior", "sum 1.1"},
        BadConfig{"num_processes: 2 prior: [1, 0]", "prior[1]", "0"},
        BadConfig{"messages: NONE peer_sample_counts: true", "peer_sample_counts", "true"},
        BadConfig{"peer_evidence: false peer_evidence_echo: true", "peer_evidence_echo", "true"},
        BadConfig{"messages: NONE peer_evidence_echo: true", "peer_evidence_echo", "true"},
        BadConfig{"channel { loss: 1 }", "channel.loss", "1"},
        BadConfig{"channel { loss: -0.1 }", "channel.loss", "-0.1"},
        BadConfig{"channel { loss: nan }", "channel.loss", "nan"},
        BadConfig{"channel { delay: -1 }", "channel.delay", "-1"},
        BadConfig{"channel { delay: 17 }", "channel.delay", "17"},
        BadConfig{"messages: NONE channel { loss: 0.1 }", "channel", "loss: 0.1"}),
    [](const ::testing::TestParamInfo<BadConfig>& param_info) {
      std::string name = std::to_string(param_info.index) + "_" + param_info.param.field;
      for (char& c : name) {
        if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
      }
      return name;
    });

TEST(ConfigTest, ChannelIsReadIntoTheSpecAndDescribed) {
  const EnvSpec lossy = SpecFromText("channel { loss: 0.25 delay: 3 }");
  EXPECT_DOUBLE_EQ(lossy.channel_loss, 0.25);
  EXPECT_EQ(lossy.channel_delay, 3);
  EXPECT_TRUE(lossy.imperfect_channel());
  EXPECT_NE(lossy.Describe().find("channel=loss:0.25,delay:3"), std::string::npos) << lossy.Describe();
  EXPECT_TRUE(SpecFromText("channel { delay: 1 }").imperfect_channel());
  for (const char* perfect : {"", "channel { }", "channel { loss: 0 delay: 0 }", "messages: NONE channel { }"}) {
    const EnvSpec spec = SpecFromText(perfect);
    EXPECT_FALSE(spec.imperfect_channel()) << perfect;
    EXPECT_EQ(spec.Describe().find("channel"), std::string::npos) << spec.Describe();
  }
}

TEST(ConfigTest, SyntaxErrorsNameTheLine) {
  try {
    ParseExperimentConfig("env {\n  num_processes: 10\n  noise_sd: 1\n}\n", "my.textproto");
    FAIL();
  } catch (const ConfigError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("my.textproto"), std::string::npos) << what;
    EXPECT_NE(what.find("line 3"), std::string::npos) << what;
    EXPECT_NE(what.find("noise_sd"), std::string::npos) << what;
  }
  EXPECT_THROW(ParseExperimentConfig("env { messages: SOMETIMES }", "t"), ConfigError);
  EXPECT_THROW(ParseExperimentConfig("env { num_processes: 99999999999 }", "t"), ConfigError);
  EXPECT_THROW(ParseExperimentConfig(std::string("\0\xff\x01garbage", 10), "t"), ConfigError);
}

TEST(ConfigTest, BadPpoSectionsNameTheFieldAndTheValue) {
  const std::pair<const char*, const char*> cases[] = {
      {"gamma: 1.5", "ppo.gamma = 1.5"},
      {"clip: 0", "ppo.clip = 0"},
      {"minibatch: 0", "ppo.minibatch = 0"},
      {"actor_hidden: [64, 0]", "ppo.actor_hidden[1] = 0"},
      {"critic_hidden: [8, 8, 8, 8, 8, 8, 8, 8, 8]", "ppo.critic_hidden = 9 layers"},
      {"kl_decrease: 2", "ppo.kl_decrease = 2"},
      {"lr_schedule { agent_steps: 10 lr: 1e-4 } lr_schedule { agent_steps: 5 lr: 1e-5 }",
       "ppo.lr_schedule[1].agent_steps = 5"},
      {"lr_drop_fraction: 0", "ppo.lr_drop_fraction = 0"},
      {"lr_drop_fraction: 1.5", "ppo.lr_drop_fraction = 1.5"},
      {"lr_drop_risk: 0", "ppo.lr_drop_risk = 0"},
      {"lr_drop_risk: 1.2", "ppo.lr_drop_risk = 1.2"},
  };
  for (const auto& [body, expected] : cases) {
    try {
      ValidatedPpoConfig(ParseExperimentConfig(std::string("ppo { ") + body + " }", "t").ppo(), "t");
      ADD_FAILURE() << "accepted: " << body;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
    }
  }
  const PpoConfig defaults = ValidatedPpoConfig(PpoConfig());
  EXPECT_EQ(defaults.actor_hidden_size(), 2);
  EXPECT_EQ(defaults.critic_hidden(1), 64);
  // The default actor is the equivariant one, 32 wide per process, and the validated config
  // says so explicitly (so a run directory records it); the MLP defaults to 64-64.
  EXPECT_TRUE(defaults.has_actor());
  EXPECT_EQ(defaults.actor(), PERMUTATION_EQUIVARIANT);
  EXPECT_EQ(defaults.actor_hidden(0), 32);
  const PpoConfig mlp = ValidatedPpoConfig(ParseExperimentConfig("ppo { actor: MLP }", "t").ppo(), "t");
  EXPECT_EQ(mlp.actor(), MLP);
  EXPECT_EQ(mlp.actor_hidden(0), 64);
  EXPECT_THROW(ParseExperimentConfig("ppo { actor: TRANSFORMER }", "t"), ConfigError);
}

TEST(ConfigTest, BadRuntimeSectionsNameTheFieldAndTheValue) {
  const std::pair<const char*, const char*> cases[] = {
      {"mode: MODE_UNSPECIFIED", "runtime.mode = 0"},
      {"max_policy_lag: -1", "runtime.max_policy_lag = -1"},
      {"grant_steps: -5", "runtime.grant_steps = -5"},
      {"worker_timeout_ms: 10", "runtime.worker_timeout_ms = 10"},
      {"heartbeat_ms: 3000 worker_timeout_ms: 5000", "runtime.heartbeat_ms = 3000"},
      {"checkpoint_every: 0", "runtime.checkpoint_every = 0"},
      {"validation_episodes: -3", "runtime.validation_episodes = -3"},
  };
  for (const auto& [body, expected] : cases) {
    try {
      ValidatedRuntimeConfig(ParseExperimentConfig(std::string("runtime { ") + body + " }", "t").runtime(), "t");
      ADD_FAILURE() << "accepted: " << body;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
    }
  }
  EXPECT_EQ(ValidatedRuntimeConfig(RuntimeConfig()).mode(), RuntimeConfig::SYNC);
}

TEST(ConfigTest, MissingFileIsAConfigError) {
  EXPECT_THROW(LoadExperimentConfig("/nonexistent/marla.textproto"), ConfigError);
}

TEST(ConfigTest, ShippedConfigsAreValid) {
  // Every config in deploy/configs, so a new one is checked without being listed here.
  std::vector<std::string> paths;
  for (const auto& entry : std::filesystem::directory_iterator(std::string(MARLA_SOURCE_DIR) + "/deploy/configs")) {
    if (entry.path().extension() == ".textproto") paths.push_back(entry.path().string());
  }
  ASSERT_GE(paths.size(), 15u);
  for (const std::string& path : paths) {
    SCOPED_TRACE(path);
    EXPECT_NO_THROW(MakeEnvSpec(LoadExperimentConfig(path).env(), path));
    EXPECT_NO_THROW(ValidatedPpoConfig(LoadExperimentConfig(path).ppo(), path));
    EXPECT_NO_THROW(ValidatedRuntimeConfig(LoadExperimentConfig(path).runtime(), path));
  }
}

}  // namespace
// A directory reads as an empty text (every default) and a device may never end: both refused. No byte of a
// bad file outside printable ASCII reaches the error (protobuf's parser escapes most itself).
TEST(ConfigTest, OnlyARegularFileIsAConfigAndItsBytesAreNotEchoed) {
  const auto dir = testing::TempDir("config-not-a-file", true);
  for (const std::string& path : {dir.string(), std::string("/dev/zero")}) {
    try {
      LoadExperimentConfig(path);
      ADD_FAILURE() << path << " was read as a config";
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(path + ": not a regular file"), std::string::npos) << e.what();
    }
  }
  const std::string path = (dir / "hostile.textproto").string();
  for (const char* text : {"env { \x1B[2J }", "env { noise_std: \"\x1B[2J\" }", "env { \xC3\xA9: 1 }"}) {
    std::ofstream(path, std::ios::trunc) << text;
    try {
      LoadExperimentConfig(path);
      ADD_FAILURE() << "a config with bytes outside ASCII parsed";
    } catch (const ConfigError& e) {
      for (const char c : std::string(e.what())) {
        EXPECT_TRUE(c >= 0x20 && c < 0x7F) << "byte " << static_cast<int>(c) << " of the file reached: " << e.what();
      }
    }
  }
  std::filesystem::remove_all(dir);
}

}  // namespace marla
