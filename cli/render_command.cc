#include "cli/render_command.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <vector>

#include "cli/find_script.h"
#include "comparison/make_policy.h"
#include "env/config.h"
#include "env/vec_env.h"
#include "process/subprocess.h"

namespace marla {

CLI::App* AddRenderCommand(CLI::App& app, RenderCommandOptions& o) {
  CLI::App* cmd = app.add_subcommand(
      "render",
      "Play one episode of a policy and draw it as the paper's Fig. 3: per agent, the posterior of every "
      "process over time, the action of each step and the noisy measurements (DIR/episode.png and .svg, "
      "with the data in DIR/episode.csv and DIR/episode.json).");
  cmd->add_option("--config", o.config_path, "Experiment config (protobuf text format)")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--policy", o.policy,
                  "threshold:P | fusion:P | fusion-code:P | fusion-code-compact:P | aif:P | aif-echo:P | pooled:P | "
                  "pooled-code:P | random:P | checkpoint:PATH")
      ->capture_default_str();
  cmd->add_option("--seed", o.seed, "Root seed of the episodes (default: the config's seed)");
  cmd->add_option("--episode", o.episode, "Which episode of that seed")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--out", o.out_dir, "Output directory (created)")->required();
  cmd->add_flag("--greedy", o.greedy, "Learned policies: take the most likely action instead of sampling");
  cmd->add_flag("!--no-draw", o.draw, "Write the CSV and JSON only (no python3-matplotlib needed)");
  return cmd;
}

namespace {

// Plays the env's one episode with `policy`, writing each step's actions, samples, the symbol
// each agent broadcast (VecEnv::message_symbol, -1 for none or at the episode's last step) and
// every agent's posterior to csv; returns the episode's outcome (bayes_risk, wrong, total_samples,
// declarations, samples).
nlohmann::json RecordEpisode(VecEnv& env, TeamPolicy& policy, std::ofstream& csv) {
  const EnvSpec& spec = env.spec();
  const int k = spec.num_agents, m = spec.num_processes;
  csv.precision(9);
  csv << "step,agent,active,action,sampled,observation,message";
  for (int i = 0; i < m; ++i) csv << ",posterior_" << i;
  csv << "\n";
  auto write_posteriors = [&](int step, const std::vector<int>& action, const std::vector<int>& sampled,
                              const std::vector<double>& observation, const std::vector<int32_t>& message,
                              const std::vector<std::vector<double>>& post, const std::vector<int>& active) {
    for (int a = 0; a < k; ++a) {
      csv << step << "," << a << "," << active[a] << "," << action[a] << "," << sampled[a] << "," << observation[a]
          << "," << message[a];
      for (int i = 0; i < m; ++i) csv << "," << post[a][i];
      csv << "\n";
    }
  };
  std::vector<int32_t> actions(k, 0), declarations(k, kRuleDeclaration);
  std::vector<std::vector<double>> post(k, std::vector<double>(m));
  auto snapshot = [&] {
    for (int a = 0; a < k; ++a) {
      for (int i = 0; i < m; ++i) post[a][i] = env.posterior(a, i);
    }
  };
  snapshot();
  std::vector<int> active(k, 1);
  write_posteriors(0, std::vector<int>(k, -1), std::vector<int>(k, -1), std::vector<double>(k, 0.0),
                   std::vector<int32_t>(k, kNoMessage), post, active);
  nlohmann::json outcome;
  for (int step = 1; env.any_live() && step <= spec.horizon + 1; ++step) {
    policy.Act(env, actions, declarations);
    std::vector<int> acted(k, -1);
    for (int a = 0; a < k; ++a) acted[a] = env.active(a) ? spec.BaseAction(actions[a]) : -1;  // symbol: `message`
    env.Step(actions, declarations);
    if (env.symbol_phase()) {  // symbols_after_sample: the round's symbols, chosen after its samples
      policy.Act(env, actions, declarations);
      env.Step(actions, declarations);
    }
    std::vector<int> sampled(k, -1);
    std::vector<double> observation(k, 0.0);
    std::vector<int32_t> message(k, kNoMessage);
    if (env.finished_count() == 0) {
      for (int a = 0; a < k; ++a) {
        sampled[a] = env.last_sampled(a);
        observation[a] = env.last_observation(a);
        message[a] = env.message_symbol(a);
        active[a] = env.active(a) ? 1 : 0;
      }
      snapshot();
    } else {  // the episode ended this step: the slot is idle now, the posteriors stay as they were
      const VecEnv::Finished& f = env.finished(0);
      outcome["bayes_risk"] = f.bayes_risk;
      outcome["wrong"] = f.wrong;
      outcome["total_samples"] = f.total_samples;
      for (int a = 0; a < k; ++a) {
        outcome["declarations"].push_back(env.finished_declaration(0, a));
        outcome["samples"].push_back(env.finished_samples(0, a));
        active[a] = 0;
      }
    }
    write_posteriors(step, acted, sampled, observation, message, post, active);
  }
  return outcome;
}

// render.py on the data in out_dir: 0, or 1 with a message when it cannot run.
int DrawEpisode(const std::string& out_dir) {
  std::vector<std::string> argv = {"/usr/bin/python3", "render.py", out_dir};
  try {
    argv[1] = FindScript("render.py");
    ChildProcess draw = ChildProcess::Spawn(argv);
    draw.WaitFor(std::chrono::minutes(5));
    if (!draw.status() || !ExitedCleanly(*draw.status())) throw std::runtime_error("it failed");
  } catch (const ScriptNotFound& e) {
    std::cerr << "marla render: " << e.what() << "; the data is written\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "marla render: " << argv[0] << " " << argv[1] << ": " << e.what()
              << " (needs python3-matplotlib); the data is written\n";
    return 1;
  }
  return 0;
}

}  // namespace

int RunRenderCommand(const RenderCommandOptions& o) {
  namespace fs = std::filesystem;
  EnvSpec spec;
  uint64_t seed = 1;
  std::unique_ptr<TeamPolicy> policy;
  try {
    const ExperimentConfig config = LoadExperimentConfig(o.config_path);
    spec = MakeEnvSpec(config.env(), o.config_path);
    seed = o.seed.value_or(config.seed());
    policy = MakePolicy(o.policy, spec, seed, o.greedy);
  } catch (const ConfigError& e) {
    std::cerr << "marla render: " << e.what() << "\n";
    return 2;
  } catch (const PolicySpecError& e) {
    std::cerr << "marla render: " << e.what() << "\n";
    return 2;
  }
  std::error_code ec;
  fs::create_directories(o.out_dir, ec);
  if (ec) {
    std::cerr << "marla render: cannot create " << o.out_dir << ": " << ec.message() << "\n";
    return 2;
  }
  VecEnv env(SpecObservedBy(spec, *policy), 1, seed, 0);
  env.set_next_episode(o.episode);
  env.set_max_episodes(o.episode + 1);
  env.FillIdleSlots();
  const int anomaly = env.anomaly(0);
  std::ofstream csv((fs::path(o.out_dir) / "episode.csv").string());
  nlohmann::json meta = RecordEpisode(env, *policy, csv);
  csv.close();
  meta["scenario"] = spec.Describe();
  meta["policy"] = policy->name();
  meta["seed"] = seed;
  meta["episode"] = o.episode;
  meta["anomaly"] = anomaly;
  meta["num_processes"] = spec.num_processes;
  meta["num_agents"] = spec.num_agents;
  meta["stop_action"] = spec.stop_action();
  std::ofstream((fs::path(o.out_dir) / "episode.json").string()) << meta.dump(1) << "\n";
  std::fprintf(stderr, "marla render: episode %lld of seed %llu (anomaly: process %d), Bayes risk %.4f; data in %s\n",
               static_cast<long long>(o.episode), static_cast<unsigned long long>(seed), anomaly,
               meta.value("bayes_risk", 0.0), o.out_dir.c_str());
  if (!o.draw) return 0;
  return DrawEpisode(o.out_dir);
}

}  // namespace marla
