#include "cli/eval_command.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>

#include "comparison/eval_report.h"
#include "comparison/make_policy.h"
#include "env/config.h"

namespace marla {

CLI::App* AddEvalCommand(CLI::App& app, EvalCommandOptions& o) {
  CLI::App* cmd = app.add_subcommand(
      "eval",
      "Evaluate a policy on a scenario: per-agent error rate and average sample size (ASS), team Bayes "
      "risk (c * total samples + J(wrong declarations)), each with a 95% confidence interval, and the "
      "message bits used. Episodes use common random numbers: the same seed gives the same episodes to "
      "every policy.");
  cmd->add_option("--config", o.config_path,
                  "Experiment config (protobuf text format), e.g. deploy/configs/independent.textproto")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--policy", o.policy,
                  "threshold:P | random:P | fusion:P | fusion-code:P | fusion-code-compact:P | aif:P | aif-echo:P | "
                  "pooled:P | pooled-code:P, P in (0,1) | "
                  "checkpoint:PATH (a "
                  "checkpoint "
                  "file, or a run directory: its final checkpoint)")
      ->capture_default_str();
  cmd->add_option("--sweep", o.sweep,
                  "Comma-separated policies to compare, e.g. threshold:0.9,0.95,0.99 (a bare number keeps "
                  "the previous kind); marks the lowest Bayes risk. Overrides --policy.");
  cmd->add_option("--episodes", o.episodes, "Episodes per policy")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{1}, kMaxEvalEpisodes));
  cmd->add_option("--seed", o.seed, "Root seed of the episodes (default: the config's seed)");
  cmd->add_option("--sampling-cost", o.sampling_cost, "Override env.sampling_cost (c)")->check(CLI::NonNegativeNumber);
  cmd->add_option("--channel-loss", o.channel_loss,
                  "Override env.channel.loss: each message lost on each link with this probability, in [0, 1) "
                  "(a checkpoint trained on another channel plays on this one)");
  cmd->add_option("--messages", o.messages,
                  "Override env.messages: NONE, LAST_ACTION, QUANTIZED_EVIDENCE (with --evidence-bits) or "
                  "LEARNED_SYMBOLS (with --symbol-bits), to compare schemes on the same episodes");
  cmd->add_option("--evidence-bits", o.evidence_bits,
                  "Override env.evidence_bits: the bits of each sample a QUANTIZED_EVIDENCE message carries, 1 to 4");
  cmd->add_option("--symbol-bits", o.symbol_bits,
                  "Override env.symbol_bits: the bits of the symbol a LEARNED_SYMBOLS agent chooses, 1 to 8");
  cmd->add_flag("--symbols-after-sample", o.symbols_after_sample,
                "Set env.symbols_after_sample: LEARNED_SYMBOLS agents choose their symbol after the round's sample");
  cmd->add_option("--envs", o.envs, "Episodes stepped together (speed only; results do not depend on it)")
      ->capture_default_str()
      ->check(CLI::Range(1, 65536));
  cmd->add_option("--json", o.json_path, "Also write the results as JSON to this file");
  cmd->add_option("--episode-risks", o.episode_risks_path,
                  "Also write each episode's Bayes risk to this CSV file (a column per policy, a row per episode, "
                  "in episode order), to pair policies across configs run on the same --seed, e.g. two message "
                  "schemes");
  cmd->add_flag("--greedy", o.greedy, "Learned policies: take the most likely action instead of sampling");
  cmd->add_flag("--refit-observation-model", o.checkpoint_play.refit_observation_model,
                "Play a checkpoint that holds no peer-evidence increments (written before checkpoints carried "
                "them) on this build's fit for the scenario; without it such a checkpoint is refused");
  cmd->add_flag("--other-scenario", o.checkpoint_play.other_scenario,
                "Play checkpoints on this config's scenario even where it is not the one they were trained on "
                "(e.g. another --sampling-cost or --channel-loss); the fields that differ are printed. Without it "
                "such a checkpoint is refused, naming them");
  cmd->add_flag("--wide", o.wide,
                "Show every column: each agent's error rate and average sample size with CIs, the horizon rate, "
                "bits per message (the default table fits 100 columns; --json always has everything)");
  cmd->add_option("--paired-with", o.paired_with,
                  "With --sweep: the last column is each policy's Bayes risk minus this one's (one of the swept "
                  "policies, e.g. fusion:0.9), paired episode by episode, instead of minus the best's");
  return cmd;
}

namespace {

std::string JoinPolicies(const std::vector<std::string>& policies) {
  std::string out;
  for (const auto& p : policies) out += (out.empty() ? "" : ", ") + p;
  return out;
}

// Writes `contents` to `path` through a temporary file, so a reader never sees half of it.
bool WriteAtomically(const std::string& path, const std::string& contents) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp);
    out << contents;
    if (!out) return false;
  }
  return std::rename(tmp.c_str(), path.c_str()) == 0;
}

// RFC 4180: a field with a comma, quote or line break is quoted, its quotes doubled.
std::string QuotedCsvField(const std::string& field) {
  if (field.find_first_of(",\"\r\n") == std::string::npos) return field;
  std::string out = "\"";
  for (char c : field) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

std::string EpisodeRisksCsv(const std::vector<EvalSummary>& rows) {
  std::ostringstream out;
  out << "episode";
  for (const EvalSummary& r : rows) out << "," << QuotedCsvField(r.policy);
  out << "\n";
  char number[32];
  for (size_t n = 0; n < rows.front().episode_bayes_risk.size(); ++n) {
    out << n;
    for (const EvalSummary& r : rows) {
      std::snprintf(number, sizeof(number), ",%.10g", r.episode_bayes_risk[n]);
      out << number;
    }
    out << "\n";
  }
  return out.str();
}

}  // namespace

int RunEvalCommand(const EvalCommandOptions& o) {
  EnvSpec spec;
  uint64_t seed = 1;
  int reference = -1;  // --paired-with: index into policies
  std::vector<std::string> policies = o.sweep.empty() ? std::vector<std::string>{o.policy} : ExpandSweep(o.sweep);
  try {
    ExperimentConfig config = LoadExperimentConfig(o.config_path);
    if (o.sampling_cost) config.mutable_env()->set_sampling_cost(*o.sampling_cost);
    if (o.channel_loss) config.mutable_env()->mutable_channel()->set_loss(*o.channel_loss);
    if (!o.messages.empty()) {
      MessageScheme scheme;
      if (!MessageScheme_Parse(o.messages, &scheme) || scheme == MESSAGES_UNSPECIFIED) {
        throw ConfigError("--messages '" + o.messages +
                          "': choose NONE, LAST_ACTION, QUANTIZED_EVIDENCE or LEARNED_SYMBOLS");
      }
      config.mutable_env()->set_messages(scheme);
      // The config's bits of another scheme mean nothing here.
      if (scheme != QUANTIZED_EVIDENCE) config.mutable_env()->clear_evidence_bits();
      if (scheme != LEARNED_SYMBOLS) {
        config.mutable_env()->clear_symbol_bits();
        config.mutable_env()->clear_symbols_after_sample();
      }
    }
    if (o.evidence_bits) config.mutable_env()->set_evidence_bits(*o.evidence_bits);
    if (o.symbol_bits) config.mutable_env()->set_symbol_bits(*o.symbol_bits);
    if (o.symbols_after_sample) config.mutable_env()->set_symbols_after_sample(true);
    spec = MakeEnvSpec(config.env(), o.config_path);
    seed = o.seed.value_or(config.seed());
    if (policies.empty()) throw PolicySpecError("--sweep '" + o.sweep + "' lists no policy");
    for (const auto& p : policies)
      MakePolicy(p, spec, seed, o.greedy, o.checkpoint_play);  // reject bad specs before running
    if (!o.paired_with.empty()) {
      const auto it = std::find(policies.begin(), policies.end(), o.paired_with);
      if (it == policies.end()) {
        throw PolicySpecError("--paired-with '" + o.paired_with + "' is not one of the evaluated policies (" +
                              JoinPolicies(policies) + ")");
      }
      reference = static_cast<int>(it - policies.begin());
    }
  } catch (const ConfigError& e) {
    std::cerr << "marla eval: " << e.what() << "\n";
    return 2;
  } catch (const PolicySpecError& e) {
    std::cerr << "marla eval: " << e.what() << "\n";
    return 2;
  }

  const bool tty = isatty(STDERR_FILENO);
  std::vector<EvalSummary> rows;
  for (const auto& name : policies) {
    auto policy = MakePolicy(name, spec, seed, o.greedy, o.checkpoint_play);
    EvalOptions options;
    options.episodes = o.episodes;
    options.seed = seed;
    options.num_envs = o.envs;
    const auto start = std::chrono::steady_clock::now();
    if (tty) {
      options.on_progress = [&](int64_t done) {
        std::fprintf(stderr, "\r%s: %lld / %lld episodes", name.c_str(), static_cast<long long>(done),
                     static_cast<long long>(o.episodes));
      };
    }
    rows.push_back(Evaluate(spec, *policy, options));
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (tty) std::fprintf(stderr, "\r\033[K");
    std::fprintf(stderr, "%s: %lld episodes, %.3g agent-steps in %.2f s\n", name.c_str(),
                 static_cast<long long>(o.episodes), rows.back().agent_steps, secs);
  }
  const int best = rows.size() > 1 ? BestByBayesRisk(rows) : -1;
  std::cout << FormatEvalTable(spec, rows, best, reference, o.wide ? TableColumns::kWide : TableColumns::kCompact);

  if (!o.json_path.empty() &&
      !WriteAtomically(o.json_path, EvalResultsToJson(spec, rows, o.episodes, seed, reference).dump(2) + "\n")) {
    std::cerr << "marla eval: cannot write --json " << o.json_path << "\n";
    return 1;
  }
  if (!o.episode_risks_path.empty() && !WriteAtomically(o.episode_risks_path, EpisodeRisksCsv(rows))) {
    std::cerr << "marla eval: cannot write --episode-risks " << o.episode_risks_path << "\n";
    return 1;
  }
  return 0;
}

}  // namespace marla
