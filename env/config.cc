#include "env/config.h"

#include <google/protobuf/io/tokenizer.h>
#include <google/protobuf/text_format.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "process/quoted.h"

namespace marla {
namespace {

class CollectingErrors : public google::protobuf::io::ErrorCollector {
 public:
  void AddError(int line, int column, const std::string& message) override {
    if (!first_.empty()) return;
    std::ostringstream out;
    // The parser's message can hold the offending bytes of the file: quoted, never echoed.
    out << "line " << (line + 1) << ", column " << (column + 1) << ": " << Printable(message);
    first_ = out.str();
  }
  void AddWarning(int, int, const std::string&) override {}
  const std::string& first() const { return first_; }

 private:
  std::string first_;
};

template <typename T>
std::string Show(T value) {
  std::ostringstream out;
  out << value;
  return out.str();
}

[[noreturn]] void Fail(const std::string& source, const std::string& field, const std::string& value,
                       const std::string& why) {
  throw ConfigError(source + ": env." + field + " = " + value + ": " + why);
}

bool Finite(double x) { return std::isfinite(x); }

}  // namespace

void ParseTextMessage(const std::string& text, const std::string& source, google::protobuf::Message* message) {
  google::protobuf::TextFormat::Parser parser;
  CollectingErrors errors;
  parser.RecordErrorsTo(&errors);
  if (!parser.ParseFromString(text, message)) {
    throw ConfigError(source +
                      ": cannot parse: " + (errors.first().empty() ? "malformed text format" : errors.first()));
  }
}

std::string ReadConfigFile(const std::string& path) {
  // A directory opens as a stream that reads nothing (an empty text: every default), and a
  // device such as /dev/zero never ends: only a regular file is a config.
  std::error_code ec;
  if (std::filesystem::exists(path, ec) && !std::filesystem::is_regular_file(path, ec)) {
    throw ConfigError(path + ": not a regular file (a directory or device?), so not a config file");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ConfigError(path + ": cannot open config file");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw ConfigError(path + ": cannot read config file");
  return text.str();
}

ExperimentConfig ParseExperimentConfig(const std::string& text, const std::string& source) {
  ExperimentConfig config;
  ParseTextMessage(text, source, &config);
  return config;
}

ExperimentConfig LoadExperimentConfig(const std::string& path) {
  return ParseExperimentConfig(ReadConfigFile(path), path);
}

EnvSpec MakeEnvSpec(const EnvConfig& env, const std::string& source) {
  EnvSpec spec;
  const int m = env.num_processes();
  if (m < 2 || m > kMaxProcesses) {
    Fail(source, "num_processes", Show(m), "need 2 to " + Show(kMaxProcesses) + " processes");
  }
  spec.num_processes = m;

  if (!Finite(env.anomaly_mean()) || env.anomaly_mean() == 0.0) {
    Fail(source, "anomaly_mean", Show(env.anomaly_mean()),
         "must be finite and non-zero (the anomaly must differ from the normal mean 0)");
  }
  spec.anomaly_mean = env.anomaly_mean();
  if (!Finite(env.noise_std()) || env.noise_std() <= 0.0) {
    Fail(source, "noise_std", Show(env.noise_std()), "must be finite and > 0");
  }
  spec.noise_std = env.noise_std();
  if (!Finite(env.sampling_cost()) || env.sampling_cost() < 0.0) {
    Fail(source, "sampling_cost", Show(env.sampling_cost()), "must be finite and >= 0");
  }
  spec.sampling_cost = env.sampling_cost();
  if (env.horizon() < 1 || env.horizon() > kMaxHorizon) {
    Fail(source, "horizon", Show(env.horizon()), "must be 1 to " + Show(kMaxHorizon));
  }
  spec.horizon = env.horizon();
  if (!Finite(env.horizon_penalty()) || env.horizon_penalty() < 0.0) {
    Fail(source, "horizon_penalty", Show(env.horizon_penalty()), "must be finite and >= 0");
  }
  spec.horizon_penalty = env.horizon_penalty();
  spec.messages = env.messages();
  if (spec.messages == MESSAGES_UNSPECIFIED) {
    Fail(source, "messages", "MESSAGES_UNSPECIFIED", "choose NONE, LAST_ACTION, QUANTIZED_EVIDENCE or LEARNED_SYMBOLS");
  }
  if (env.has_evidence_bits() && spec.messages != QUANTIZED_EVIDENCE) {
    Fail(source, "evidence_bits", Show(env.evidence_bits()),
         "is the bits of a sample a message carries: needs messages: QUANTIZED_EVIDENCE");
  }
  if (spec.messages == QUANTIZED_EVIDENCE) {
    if (env.evidence_bits() < 1 || env.evidence_bits() > kMaxEvidenceBits) {
      Fail(source, "evidence_bits", Show(env.evidence_bits()), "must be 1 to " + Show(kMaxEvidenceBits));
    }
    SetEvidenceBins(spec, env.evidence_bits());
    if (spec.symbol_bound() > 65536) {
      Fail(source, "evidence_bits", Show(env.evidence_bits()),
           "gives " + Show(spec.symbol_bound()) + " symbols at num_processes " + Show(m) +
               ", more than the 16 bits a deployed agent's frame carries");
    }
  }
  if (env.has_symbol_bits() && spec.messages != LEARNED_SYMBOLS) {
    Fail(source, "symbol_bits", Show(env.symbol_bits()),
         "is the bits of the symbol an agent chooses: needs messages: LEARNED_SYMBOLS");
  }
  if (spec.messages == LEARNED_SYMBOLS) {
    if (env.symbol_bits() < 1 || env.symbol_bits() > kMaxSymbolBits) {
      Fail(source, "symbol_bits", Show(env.symbol_bits()), "must be 1 to " + Show(kMaxSymbolBits));
    }
    spec.symbol_bits = env.symbol_bits();
  }
  if (env.peer_sample_counts() && spec.messages != LAST_ACTION && spec.messages != LEARNED_SYMBOLS) {
    Fail(source, "peer_sample_counts", "true",
         "counts what peers' messages said: needs messages: LAST_ACTION or LEARNED_SYMBOLS");
  }
  spec.peer_sample_counts = env.peer_sample_counts();
  spec.own_last_sample = env.own_last_sample();
  if (env.symbols_after_sample() && spec.messages != LEARNED_SYMBOLS) {
    Fail(source, "symbols_after_sample", "true", "is when a chosen symbol is sent: needs messages: LEARNED_SYMBOLS");
  }
  spec.symbols_after_sample = env.symbols_after_sample();
  if (env.pooled_code_view() && !spec.symbols_after_sample) {
    Fail(source, "pooled_code_view", "true",
         "is the common view of a code sent after the sample: needs messages: LEARNED_SYMBOLS and "
         "symbols_after_sample: true");
  }
  spec.pooled_code_view = env.pooled_code_view();
  spec.peer_evidence = env.peer_evidence() && spec.messages == LAST_ACTION;
  if (env.peer_evidence_echo() && !spec.peer_evidence) {
    Fail(source, "peer_evidence_echo", "true",
         "reads the peer evidence: needs peer_evidence: true and messages: LAST_ACTION");
  }
  spec.peer_evidence_echo = env.peer_evidence_echo();
  if (env.has_channel()) {
    const ChannelConfig& channel = env.channel();
    // Loss 1 would be no channel at all, which messages: NONE says without the dead inputs.
    if (!Finite(channel.loss()) || channel.loss() < 0.0 || channel.loss() >= 1.0) {
      Fail(source, "channel.loss", Show(channel.loss()), "must be in [0, 1) (for no messages at all: messages: NONE)");
    }
    if (channel.delay() < 0 || channel.delay() > kMaxChannelDelay) {
      Fail(source, "channel.delay", Show(channel.delay()), "must be 0 to " + Show(kMaxChannelDelay) + " rounds");
    }
    if ((channel.loss() > 0.0 || channel.delay() > 0) && spec.messages == NONE) {
      Fail(source, "channel", "{ loss: " + Show(channel.loss()) + " delay: " + Show(channel.delay()) + " }",
           "loses or delays messages: needs messages other than NONE");
    }
    spec.channel_loss = channel.loss();
    spec.channel_delay = channel.delay();
  }
  if (spec.pooled_code_view && spec.imperfect_channel()) {
    Fail(source, "pooled_code_view", "true",
         "is a view every agent keeps alike, which the first lost or late message parts: needs a channel "
         "without loss or delay");
  }
  spec.declaration = env.declaration();
  if (spec.declaration == DECLARATION_UNSPECIFIED) {
    Fail(source, "declaration", "DECLARATION_UNSPECIFIED", "choose ARGMAX_POSTERIOR, NOT_MINE or LEARNED");
  }

  if (env.agent_size() > 0) {
    if (env.agent_size() > kMaxAgents) {
      Fail(source, "agent", Show(env.agent_size()) + " entries", "at most " + Show(kMaxAgents) + " agents");
    }
    if (env.has_num_agents() && env.num_agents() != env.agent_size()) {
      Fail(source, "num_agents", Show(env.num_agents()),
           "disagrees with the " + Show(env.agent_size()) + " agent entries");
    }
    if (env.has_layout()) {
      Fail(source, "layout", Layout_Name(env.layout()), "give either `layout` or explicit `agent` entries, not both");
    }
    for (int k = 0; k < env.agent_size(); ++k) {
      const auto& processes = env.agent(k).processes();
      std::vector<int> set;
      if (processes.empty()) {
        for (int i = 0; i < m; ++i) set.push_back(i);
      } else {
        for (int p : processes) {
          if (p < 0 || p >= m) {
            Fail(source, "agent[" + Show(k) + "].processes", Show(p), "process id out of range 0.." + Show(m - 1));
          }
          if (std::find(set.begin(), set.end(), p) != set.end()) {
            Fail(source, "agent[" + Show(k) + "].processes", Show(p), "listed twice");
          }
          set.push_back(p);
        }
        std::sort(set.begin(), set.end());
      }
      spec.access.push_back(std::move(set));
    }
  } else {
    if (env.num_agents() < 1 || env.num_agents() > kMaxAgents) {
      Fail(source, "num_agents", Show(env.num_agents()), "need 1 to " + Show(kMaxAgents) + " agents");
    }
    if (env.layout() == LAYOUT_UNSPECIFIED) {
      Fail(source, "layout", "LAYOUT_UNSPECIFIED", "choose INDEPENDENT, OVERLAP or NO_OVERLAP");
    }
    if (env.layout() != INDEPENDENT && env.num_agents() > m) {
      Fail(source, "num_agents", Show(env.num_agents()),
           "a " + Layout_Name(env.layout()) + " layout needs at most M = " + Show(m) + " agents");
    }
    spec.access = LayoutAccessSets(env.layout(), m, env.num_agents());
  }
  spec.num_agents = static_cast<int>(spec.access.size());
  spec.access_mask.assign(static_cast<size_t>(spec.num_agents) * m, 0);
  for (int k = 0; k < spec.num_agents; ++k) {
    for (int i : spec.access[k]) spec.access_mask[static_cast<size_t>(k) * m + i] = 1;
  }

  const int k_agents = spec.num_agents;
  if (env.terminal_cost_size() == 0) {
    for (int w = 0; w <= k_agents; ++w) spec.terminal_cost.push_back(w);
  } else {
    if (env.terminal_cost_size() != k_agents + 1) {
      Fail(source, "terminal_cost", Show(env.terminal_cost_size()) + " values",
           "need K + 1 = " + Show(k_agents + 1) + " values, J(0 wrong) .. J(" + Show(k_agents) + " wrong)");
    }
    for (int w = 0; w <= k_agents; ++w) {
      const double j = env.terminal_cost(w);
      if (!Finite(j) || j < 0.0) {
        Fail(source, "terminal_cost[" + Show(w) + "]", Show(j), "must be finite and >= 0");
      }
      spec.terminal_cost.push_back(j);
    }
  }

  if (env.prior_size() == 0) {
    spec.prior.assign(m, 1.0 / m);
  } else {
    if (env.prior_size() != m) {
      Fail(source, "prior", Show(env.prior_size()) + " values", "need one value per process (" + Show(m) + ")");
    }
    double sum = 0.0;
    for (int i = 0; i < m; ++i) {
      const double p = env.prior(i);
      if (!Finite(p) || p <= 0.0) {
        Fail(source, "prior[" + Show(i) + "]", Show(p), "must be finite and > 0");
      }
      sum += p;
    }
    if (std::abs(sum - 1.0) > 1e-6) Fail(source, "prior", "sum " + Show(sum), "must sum to 1");
    for (int i = 0; i < m; ++i) spec.prior.push_back(env.prior(i) / sum);
  }
  return spec;
}

namespace {

[[noreturn]] void FailPpo(const std::string& source, const std::string& field, const std::string& value,
                          const std::string& why) {
  throw ConfigError(source + ": ppo." + field + " = " + value + ": " + why);
}

void CheckRange(const std::string& source, const std::string& field, double value, double lo, double hi,
                bool lo_open = false) {
  if (!std::isfinite(value) || value < lo || value > hi || (lo_open && value == lo)) {
    FailPpo(source, field, Show(value),
            std::string("must be in ") + (lo_open ? "(" : "[") + Show(lo) + ", " + Show(hi) + "]");
  }
}

}  // namespace

PpoConfig ValidatedPpoConfig(const PpoConfig& in, const std::string& source) {
  PpoConfig ppo = in;
  // Explicit in the validated config, so a run directory records the kind it trained even if
  // the default changes again.
  ppo.set_actor(ppo.actor() == ACTOR_KIND_UNSPECIFIED ? PERMUTATION_EQUIVARIANT : ppo.actor());
  // The equivariant actor's layers run once per process: 32 wide learned as well as 64 on M = 10
  // (README "Learning", docs/learning.md) at about half the update time.
  const int actor_width = ppo.actor() == MLP ? 64 : 32;
  for (auto* hidden : {ppo.mutable_actor_hidden(), ppo.mutable_critic_hidden()}) {
    if (hidden->empty()) {
      const int width = hidden == ppo.mutable_actor_hidden() ? actor_width : 64;
      hidden->Add(width);
      hidden->Add(width);
    }
  }
  auto check_hidden = [&](const std::string& field, const google::protobuf::RepeatedField<int32_t>& hidden) {
    if (hidden.size() > 8) FailPpo(source, field, Show(hidden.size()) + " layers", "at most 8 hidden layers");
    for (int i = 0; i < hidden.size(); ++i) {
      if (hidden[i] < 1 || hidden[i] > 4096) {
        FailPpo(source, field + "[" + Show(i) + "]", Show(hidden[i]), "a layer has 1 to 4096 units");
      }
    }
  };
  check_hidden("actor_hidden", ppo.actor_hidden());
  check_hidden("critic_hidden", ppo.critic_hidden());
  CheckRange(source, "gamma", ppo.gamma(), 0, 1);
  CheckRange(source, "gae_lambda", ppo.gae_lambda(), 0, 1);
  CheckRange(source, "clip", ppo.clip(), 0, 10, true);
  CheckRange(source, "kl_coeff", ppo.kl_coeff(), 0, 1e6);
  CheckRange(source, "kl_target", ppo.kl_target(), 0, 100, true);
  CheckRange(source, "kl_band", ppo.kl_band(), 1, 100);
  CheckRange(source, "kl_increase", ppo.kl_increase(), 1, 100);
  CheckRange(source, "kl_decrease", ppo.kl_decrease(), 0, 1, true);
  CheckRange(source, "lr", ppo.lr(), 0, 1, true);
  for (int i = 0; i < ppo.lr_schedule_size(); ++i) {
    CheckRange(source, "lr_schedule[" + Show(i) + "].lr", ppo.lr_schedule(i).lr(), 0, 1, true);
    if (i > 0 && ppo.lr_schedule(i).agent_steps() <= ppo.lr_schedule(i - 1).agent_steps()) {
      FailPpo(source, "lr_schedule[" + Show(i) + "].agent_steps", Show(ppo.lr_schedule(i).agent_steps()),
              "must increase along the schedule");
    }
  }
  CheckRange(source, "lr_decay_from", ppo.lr_decay_from(), 0, 1);
  CheckRange(source, "lr_final_fraction", ppo.lr_final_fraction(), 0, 1, true);
  CheckRange(source, "lr_drop_fraction", ppo.lr_drop_fraction(), 0, 1, true);
  CheckRange(source, "lr_drop_risk", ppo.lr_drop_risk(), 0, 1, true);
  CheckRange(source, "batch_steps", ppo.batch_steps(), 1, 10'000'000);
  CheckRange(source, "minibatch", ppo.minibatch(), 1, 10'000'000);
  CheckRange(source, "epochs", ppo.epochs(), 1, 1000);
  CheckRange(source, "max_grad_norm", ppo.max_grad_norm(), -1e9, 1e9);
  CheckRange(source, "value_clip", ppo.value_clip(), -1e9, 1e9);
  CheckRange(source, "vf_coeff", ppo.vf_coeff(), 0, 1e6);
  CheckRange(source, "entropy_coeff", ppo.entropy_coeff(), 0, 1e3);
  CheckRange(source, "num_threads", ppo.num_threads(), 1, 256);
  CheckRange(source, "rollout_envs", ppo.rollout_envs(), 1, 65536);
  CheckRange(source, "initial_stop_probability", ppo.initial_stop_probability(), -1, 0.999);
  CheckRange(source, "reward_shaping", ppo.reward_shaping(), 0, 1000);
  CheckRange(source, "warm_start_steps", static_cast<double>(ppo.warm_start_steps()), 1, 100'000'000);
  CheckRange(source, "warm_start_epochs", ppo.warm_start_epochs(), 1, 1000);
  CheckRange(source, "warm_start_lr", ppo.warm_start_lr(), 0, 1, true);
  CheckRange(source, "critic_warmup_updates", ppo.critic_warmup_updates(), 0, 100000);
  if (ppo.total_agent_steps() < 1) FailPpo(source, "total_agent_steps", "0", "must be >= 1");
  if (ppo.actor() != MLP && ppo.actor() != PERMUTATION_EQUIVARIANT && ppo.actor() != RECURRENT_EQUIVARIANT) {
    FailPpo(source, "actor", Show(static_cast<int>(ppo.actor())),
            "MLP, PERMUTATION_EQUIVARIANT or RECURRENT_EQUIVARIANT");
  }
  CheckRange(source, "recurrent_chunk", ppo.recurrent_chunk(), 1, 100000);
  if (ppo.actor() == RECURRENT_EQUIVARIANT && !ppo.warm_start().empty() && ppo.warm_start() != "none") {
    FailPpo(source, "warm_start", "\"" + ppo.warm_start() + "\"",
            "a RECURRENT_EQUIVARIANT actor starts from scratch (\"none\"): demonstrations are single steps, "
            "not the episodes its memory runs over");
  }
  return ppo;
}

RuntimeConfig ValidatedRuntimeConfig(const RuntimeConfig& runtime, const std::string& source) {
  auto check = [&](const char* field, int64_t value, int64_t lo, int64_t hi) {
    if (value < lo || value > hi) {
      throw ConfigError(source + ": runtime." + field + " = " + std::to_string(value) + ": must be in [" +
                        std::to_string(lo) + ", " + std::to_string(hi) + "]");
    }
  };
  if (runtime.mode() != RuntimeConfig::SYNC && runtime.mode() != RuntimeConfig::ASYNC) {
    throw ConfigError(source + ": runtime.mode = " + std::to_string(runtime.mode()) + ": choose SYNC or ASYNC");
  }
  check("max_policy_lag", runtime.max_policy_lag(), 0, 1000);
  check("grant_steps", runtime.grant_steps(), 0, 10'000'000);
  check("worker_timeout_ms", runtime.worker_timeout_ms(), 100, 3'600'000);
  check("straggler_ms", runtime.straggler_ms(), 1, 3'600'000);
  check("heartbeat_ms", runtime.heartbeat_ms(), 10, 60'000);
  if (runtime.heartbeat_ms() * 2 > runtime.worker_timeout_ms()) {
    throw ConfigError(source + ": runtime.heartbeat_ms = " + std::to_string(runtime.heartbeat_ms()) +
                      ": must be at most half of runtime.worker_timeout_ms (" +
                      std::to_string(runtime.worker_timeout_ms()) + ")");
  }
  check("checkpoint_every", runtime.checkpoint_every(), 1, 1'000'000);
  check("keep_checkpoints", runtime.keep_checkpoints(), 1, 1000);
  check("peer_rejects_per_s", runtime.peer_rejects_per_s(), 1, 1'000'000);
  check("validation_episodes", runtime.validation_episodes(), 0, 100'000'000);
  if (!(runtime.log_prob_audit_fraction() > 0.0 && runtime.log_prob_audit_fraction() <= 1.0)) {
    throw ConfigError(source + ": runtime.log_prob_audit_fraction = " +
                      std::to_string(runtime.log_prob_audit_fraction()) + ": must be in (0, 1]");
  }
  return runtime;
}

std::string ConfigToText(const ExperimentConfig& config) {
  std::string text;
  google::protobuf::TextFormat::PrintToString(config, &text);
  return text;
}

}  // namespace marla
