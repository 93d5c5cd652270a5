// `marla keygen PATH`: a CURVE key pair for the runtime, PATH.public and PATH.secret (0600).
#ifndef MARLA_CLI_KEYGEN_COMMAND_H_
#define MARLA_CLI_KEYGEN_COMMAND_H_

#include <CLI/CLI.hpp>
#include <string>

namespace marla {

CLI::App* AddKeygenCommand(CLI::App& app, std::string& path);
int RunKeygenCommand(const std::string& path);

}  // namespace marla

#endif  // MARLA_CLI_KEYGEN_COMMAND_H_
