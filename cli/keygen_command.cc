#include "cli/keygen_command.h"

#include <iostream>

#include "wire/curve.h"

namespace marla {

CLI::App* AddKeygenCommand(CLI::App& app, std::string& path) {
  CLI::App* cmd = app.add_subcommand(
      "keygen",
      "Make a CURVE key pair: PATH.secret (mode 0600, keep it on its host) and PATH.public (give it to the "
      "peer: the learner's to every worker, each worker's into the learner's --allow directory).");
  cmd->add_option("PATH", path, "Path prefix of the two key files")->required();
  return cmd;
}

int RunKeygenCommand(const std::string& path) {
  try {
    WriteKeyPair(path);
  } catch (const KeyError& e) {
    std::cerr << "marla keygen: " << e.what() << "\n";
    return 2;
  }
  std::cout << "wrote " << path << ".secret (0600) and " << path << ".public\n";
  return 0;
}

}  // namespace marla
