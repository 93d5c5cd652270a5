// Command-line parsing shared by every MARLA executable's thin main.
//
// CLI11's own exit codes (105 for a bad option value, 106 for a missing one, ...) are not what
// the tools promise: every bad invocation, like every bad config, exits 2. --help prints and
// exits 0. Header-only, so it adds no link dependency beyond CLI11 (header-only itself).
#ifndef MARLA_PROCESS_COMMAND_LINE_H_
#define MARLA_PROCESS_COMMAND_LINE_H_

#include <CLI/CLI.hpp>
#include <optional>

namespace marla {

inline constexpr int kBadInvocationExit = 2;

// Parses argv into `app`. nullopt: parsed, go on; otherwise the status main returns (0 after
// --help, kBadInvocationExit after CLI11's message for anything it refused).
inline std::optional<int> ParseCommandLine(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int status = app.exit(e);
    return status == 0 ? 0 : kBadInvocationExit;
  }
  return std::nullopt;
}

}  // namespace marla

#endif  // MARLA_PROCESS_COMMAND_LINE_H_
