// libFuzzer: the config parser and validators on arbitrary text (a config file is user input).
#include <cstddef>
#include <cstdint>
#include <string>

#include "env/config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const marla::ExperimentConfig config = marla::ParseExperimentConfig(text, "fuzz");
    marla::MakeEnvSpec(config.env(), "fuzz");
    marla::ValidatedPpoConfig(config.ppo(), "fuzz");
    marla::ValidatedRuntimeConfig(config.runtime(), "fuzz");
  } catch (const marla::ConfigError&) {
  }
  return 0;
}
