// The team's CURVE keys on the command lines of marla-field and marla-agent: the two options,
// the refusal of a non-loopback bind without them, and reading the keys (marla keygen's layout:
// DIR/field.public, DIR/agent-K.public). Header-only, for the two mains.
#ifndef MARLA_FIELD_TEAM_KEYS_H_
#define MARLA_FIELD_TEAM_KEYS_H_

#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "wire/curve.h"

namespace marla {

struct TeamKeyOptions {
  std::string secret_path;  // this process's secret key; empty: plaintext
  std::string team_keys;    // the directory of the team's public keys
  bool insecure_bind_all = false;
};

// --curve-secret, --team-keys (each needs the other) and --insecure-bind-all.
inline void AddTeamKeyOptions(CLI::App& app, TeamKeyOptions& o, const std::string& secret_help,
                              const std::string& keys_help) {
  auto* secret = app.add_option("--curve-secret", o.secret_path, secret_help)->check(CLI::ExistingFile);
  auto* keys = app.add_option("--team-keys", o.team_keys, keys_help)->check(CLI::ExistingDirectory);
  secret->needs(keys);
  keys->needs(secret);
  app.add_flag("--insecure-bind-all", o.insecure_bind_all,
               "Allow a non-loopback --bind without CURVE (anyone who reaches the port can read and send the "
               "team's messages)");
}

// Why `program` must not listen on `bind` with these options, or "" when it may.
inline std::string InsecureBindRefusal(const std::string& program, const std::string& bind, const TeamKeyOptions& o) {
  if (!o.secret_path.empty() || o.insecure_bind_all || IsLocalEndpoint(bind)) return "";
  return program + ": refusing to listen on " + bind +
         " without CURVE keys: give --curve-secret and --team-keys (see marla keygen), bind "
         "tcp://127.0.0.1:PORT, or pass --insecure-bind-all on a trusted network";
}

// The public keys of agents 0..num_agents-1 in the team's directory. Throws KeyError.
inline std::vector<std::string> ReadAgentPublicKeys(const TeamKeyOptions& o, int num_agents) {
  std::vector<std::string> keys;
  for (int k = 0; k < num_agents; ++k)
    keys.push_back(ReadPublicKey(o.team_keys + "/agent-" + std::to_string(k) + ".public"));
  return keys;
}

}  // namespace marla

#endif  // MARLA_FIELD_TEAM_KEYS_H_
