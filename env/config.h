// Loading and validating experiment configs (protobuf text format, see proto/marla/config.proto).
//
// Every problem with a config is reported as a ConfigError whose message names the source, the
// field and the offending value, e.g.
//   "exp.textproto: env.noise_std = -1: must be > 0".
// Parsing and validation happen once; the resulting EnvSpec is immutable.
#ifndef MARLA_ENV_CONFIG_H_
#define MARLA_ENV_CONFIG_H_

#include <stdexcept>
#include <string>

#include "env/env_spec.h"
#include "marla/config.pb.h"

namespace google::protobuf {
class Message;
}

namespace marla {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Upper limits that keep a config from asking for absurd memory or time.
inline constexpr int kMaxProcesses = 4096;
inline constexpr int kMaxAgents = 64;
inline constexpr int kMaxHorizon = 10'000'000;
inline constexpr int kMaxChannelDelay = 16;  // env.channel.delay, in rounds
inline constexpr int kMaxEvidenceBits = 4;   // env.evidence_bits under QUANTIZED_EVIDENCE
inline constexpr int kMaxSymbolBits = 8;     // env.symbol_bits under LEARNED_SYMBOLS

// Parses protobuf text format into *message; throws ConfigError naming `source` and the first
// error's line and column.
void ParseTextMessage(const std::string& text, const std::string& source, google::protobuf::Message* message);
// Reads a whole config file; throws ConfigError if it cannot be opened or read.
std::string ReadConfigFile(const std::string& path);
// Parses text format. `source` names the input in error messages (a path or "<string>").
ExperimentConfig ParseExperimentConfig(const std::string& text, const std::string& source);
// Reads and parses a file; throws ConfigError if it cannot be read or parsed.
ExperimentConfig LoadExperimentConfig(const std::string& path);
// Validates an env section and fills in defaults (layout, J, prior). Throws ConfigError.
EnvSpec MakeEnvSpec(const EnvConfig& env, const std::string& source = "config");
// Validates a ppo section and fills in defaults (hidden sizes). Throws ConfigError naming
// "ppo.<field>" and the value.
PpoConfig ValidatedPpoConfig(const PpoConfig& ppo, const std::string& source = "config");
// Validates a runtime section (the distributed learner's settings). Throws ConfigError naming
// "runtime.<field>" and the value.
RuntimeConfig ValidatedRuntimeConfig(const RuntimeConfig& runtime, const std::string& source = "config");
// Text format of a config, for writing the effective config into a run directory.
std::string ConfigToText(const ExperimentConfig& config);

}  // namespace marla

#endif  // MARLA_ENV_CONFIG_H_
