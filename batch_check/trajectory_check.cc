#include "batch_check/trajectory_check.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "env/rng.h"
#include "policies/actor_policy.h"

namespace marla {

namespace {

std::optional<std::string> CheckFinite(const google::protobuf::RepeatedField<float>& values, const char* field) {
  for (int i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i])) return std::string(field) + ": value " + std::to_string(i) + " is not finite";
  }
  return std::nullopt;
}

BatchRefusal Refuse(const char* reason, std::string detail) { return {reason, std::move(detail)}; }

std::string At(int64_t t) { return " at step " + std::to_string(t); }

// One observation row (or a block of the critic's state) as VecEnv::WriteObservation writes it.
std::optional<std::string> CheckObservation(const float* o, const EnvSpec& spec) {
  const int m = spec.num_processes;
  double sum = 0;
  for (int i = 0; i < m; ++i) {
    if (!(o[i] >= 0.0f && o[i] <= 1.0f)) return "posterior entry " + std::to_string(i) + " is " + std::to_string(o[i]);
    sum += o[i];
  }
  if (std::abs(sum - 1.0) > 1e-3) return "posterior sums to " + std::to_string(sum);
  if (spec.own_last_sample) {  // the last 2M: a one-hot (or zeros), then a ratio only where it is hot
    const float* own = o + spec.observation_size() - 2 * m;
    int hot = 0;
    for (int i = 0; i < m; ++i) {
      const float ratio = own[m + i];
      if ((own[i] != 0.0f && own[i] != 1.0f) || !(ratio >= -5.0f && ratio <= 5.0f) || (own[i] == 0.0f && ratio != 0.0f))
        return "own last sample at process " + std::to_string(i) + " is " + std::to_string(own[i]) + ", " +
               std::to_string(ratio);
      hot += own[i] == 1.0f;
    }
    if (hot > 1) return "own last sample names " + std::to_string(hot) + " processes";
  }
  if (spec.messages == NONE) return std::nullopt;
  const float* peer = o + m;
  if (spec.messages == LEARNED_SYMBOLS) {  // per peer, the one-hot of the symbol received (or zeros), counts
    const int symbols = spec.learned_symbols();
    for (int j = 0; j < spec.num_agents - 1; ++j, peer += symbols) {
      int hot = 0;
      for (int i = 0; i < symbols; ++i) {
        if (peer[i] != 0.0f && peer[i] != 1.0f)
          return "peer " + std::to_string(j) + " symbol slot " + std::to_string(i) + " is " + std::to_string(peer[i]);
        hot += peer[i] == 1.0f;
      }
      if (hot > 1) return "peer " + std::to_string(j) + " message names " + std::to_string(hot) + " symbols";
      if (spec.peer_sample_counts) {
        for (int t = 0; t < symbols; ++t) {
          const float count = peer[symbols + t];
          if (!(count >= 0.0f && count <= 5.0f))
            return "peer " + std::to_string(j) + " symbol count " + std::to_string(t) + " is " + std::to_string(count);
        }
        peer += symbols;
      }
    }
    if (!spec.has_pooled_code_view()) return std::nullopt;
    for (int i = 0; i < m; ++i) {
      if (!(peer[i] >= -5.0f && peer[i] <= 5.0f))
        return "pooled-code view " + std::to_string(i) + " is " + std::to_string(peer[i]);
    }
    return std::nullopt;
  }
  for (int j = 0; j < spec.num_agents - 1; ++j) {
    int hot = 0;
    for (int i = 0; i <= m; ++i) {
      if (peer[i] != 0.0f && peer[i] != 1.0f)
        return "peer " + std::to_string(j) + " message slot " + std::to_string(i) + " is " + std::to_string(peer[i]);
      hot += i < m && peer[i] == 1.0f;
    }
    if (hot > 1) return "peer " + std::to_string(j) + " message names " + std::to_string(hot) + " processes";
    peer += m + 1;
    if (!spec.peer_sample_counts) continue;
    for (int i = 0; i < m; ++i) {
      if (!(peer[i] >= 0.0f && peer[i] <= 1.0f))
        return "peer " + std::to_string(j) + " count " + std::to_string(i) + " is " + std::to_string(peer[i]);
    }
    peer += m;
  }
  if (!spec.observes_peer_evidence()) return std::nullopt;
  for (int i = 0; i < m; ++i) {
    if (!(peer[i] >= -5.0f && peer[i] <= 5.0f))
      return "peer evidence " + std::to_string(i) + " is " + std::to_string(peer[i]);
  }
  return std::nullopt;
}

// What the shaping terms added to each step (RolloutCollector::Shape), from the observations.
double ShapingTerm(const TrajectoryData& data, const EnvSpec& spec, double shaping, int64_t t, bool last) {
  if (shaping <= 0) return 0.0;
  const int obs = spec.observation_size(), m = spec.num_processes;
  auto phi = [&](int64_t step) {
    const float* p = data.observation().data() + step * obs;
    return -shaping * (1.0 - *std::max_element(p, p + m));
  };
  return (last ? 0.0 : phi(t + 1)) - phi(t);
}

BatchRefusal Invalid(std::string detail) { return Refuse("invalid_batch", std::move(detail)); }

// The header against the spec and the learner's version, and the step count against the grant.
std::optional<BatchRefusal> CheckHeader(const TrajectoryData& data, const EnvSpec& spec, const BatchContext& context) {
  const int obs = spec.observation_size(), actions = spec.num_actions(), k_agents = spec.num_agents;
  if (data.observation_width() != obs) {
    return Invalid("observation_width: " + std::to_string(data.observation_width()) + ", the spec has " +
                   std::to_string(obs));
  }
  if (data.num_actions() != actions) {
    return Invalid("num_actions: " + std::to_string(data.num_actions()) + ", the spec has " + std::to_string(actions));
  }
  if (data.num_agents() != k_agents) {
    return Invalid("num_agents: " + std::to_string(data.num_agents()) + ", the spec has " + std::to_string(k_agents));
  }
  if (data.policy_version() > context.current_version) {
    return Invalid("policy_version: " + std::to_string(data.policy_version()) + " is newer than the learner's " +
                   std::to_string(context.current_version));
  }
  const int64_t steps = data.action_size();
  if (steps <= 0) return Invalid("action: empty batch");
  const int64_t max_steps = std::min(context.max_steps, kMaxBatchSteps);
  if (steps > max_steps) {
    return Refuse("oversized", "action: " + std::to_string(steps) + " steps, more than the " +
                                   std::to_string(max_steps) + " its grant allows");
  }
  return std::nullopt;
}

// Every per-step field holds one value (or one row) per step, and every float is finite.
std::optional<BatchRefusal> CheckSizes(const TrajectoryData& data, const EnvSpec& spec) {
  const int obs = spec.observation_size(), actions = spec.num_actions(), k_agents = spec.num_agents;
  const int64_t steps = data.action_size();
  auto size_error = [&](const char* field, int64_t got, int64_t want) -> std::optional<BatchRefusal> {
    if (got == want) return std::nullopt;
    return Invalid(std::string(field) + ": " + std::to_string(got) + " values for " + std::to_string(steps) +
                   " steps (want " + std::to_string(want) + ")");
  };
  for (auto error : {size_error("observation", data.observation().size(), steps * obs),
                     size_error("state", data.state_size(), steps * obs * k_agents),
                     size_error("legal", static_cast<int64_t>(data.legal().size()), steps * actions),
                     size_error("agent", data.agent_size(), steps), size_error("log_prob", data.log_prob_size(), steps),
                     size_error("reward", data.reward_size(), steps), size_error("anomaly", data.anomaly_size(), steps),
                     size_error("last", static_cast<int64_t>(data.last().size()), steps)}) {
    if (error) return error;
  }
  for (auto error : {CheckFinite(data.observation(), "observation"), CheckFinite(data.state(), "state"),
                     CheckFinite(data.reward(), "reward"), CheckFinite(data.log_prob(), "log_prob")}) {
    if (error) return Invalid(*error);
  }
  return std::nullopt;
}

// Each step's action, legal mask, agent, anomaly, last flag and log-probability in range.
std::optional<BatchRefusal> CheckStepValues(const TrajectoryData& data, const EnvSpec& spec) {
  const int actions = spec.num_actions(), k_agents = spec.num_agents, m = spec.num_processes;
  const int64_t steps = data.action_size();
  const std::string& legal = data.legal();
  const std::string& last = data.last();
  for (int64_t t = 0; t < steps; ++t) {
    const int32_t a = data.action(static_cast<int>(t));
    if (a < 0 || a >= actions) return Invalid("action: value " + std::to_string(a) + At(t) + " out of range");
    for (int i = 0; i < actions; ++i) {
      const char l = legal[static_cast<size_t>(t * actions + i)];
      if (l != 0 && l != 1) return Invalid("legal: byte" + At(t) + " is not 0 or 1");
    }
    if (legal[static_cast<size_t>(t * actions + a)] != 1) {
      return Invalid("action: " + std::to_string(a) + At(t) + " was not legal");
    }
    const int32_t k = data.agent(static_cast<int>(t));
    if (k < 0 || k >= k_agents) return Invalid("agent: value " + std::to_string(k) + At(t) + " out of range");
    const int32_t h = data.anomaly(static_cast<int>(t));
    if (h < 0 || h >= m) return Invalid("anomaly: value " + std::to_string(h) + At(t) + " out of range");
    if (t > 0 && h != data.anomaly(static_cast<int>(t - 1)) && last[static_cast<size_t>(t - 1)] != 1) {
      return Invalid("anomaly: changes inside an agent trajectory" + At(t));
    }
    if (last[static_cast<size_t>(t)] != 0 && last[static_cast<size_t>(t)] != 1) {
      return Invalid("last: byte" + At(t) + " is not 0 or 1");
    }
    const float lp = data.log_prob(static_cast<int>(t));
    if (lp > 1e-4f || lp < kMinLogProb) {
      return Refuse("log_prob_out_of_range",
                    "log_prob: " + std::to_string(lp) + At(t) + " is outside [" + std::to_string(kMinLogProb) + ", 0]");
    }
  }
  if (last[static_cast<size_t>(steps - 1)] != 1) return Invalid("last: the final agent trajectory does not end");
  return std::nullopt;
}

// Observations, and the critic's state that holds them.
std::optional<BatchRefusal> CheckObservations(const TrajectoryData& data, const EnvSpec& spec) {
  const int obs = spec.observation_size(), k_agents = spec.num_agents;
  const int64_t steps = data.action_size();
  const int state_width = obs * k_agents;
  for (int64_t t = 0; t < steps; ++t) {
    const float* o = data.observation().data() + t * obs;
    if (auto error = CheckObservation(o, spec))
      return Refuse("observation_out_of_range", "observation: " + *error + At(t));
    const float* state = data.state().data() + t * state_width;
    const int k = data.agent(static_cast<int>(t));
    for (int j = 0; j < k_agents; ++j) {
      const float* block = state + j * obs;
      if (j == k) {
        if (!std::equal(block, block + obs, o)) {
          return Refuse("observation_out_of_range",
                        "state: agent " + std::to_string(k) + "'s block" + At(t) + " differs from its observation");
        }
      } else if (std::any_of(block, block + obs, [](float v) { return v != 0.0f; })) {
        if (auto error = CheckObservation(block, spec)) {
          return Refuse("observation_out_of_range",
                        "state: agent " + std::to_string(j) + "'s block: " + *error + At(t));
        }
      }
    }
  }
  return std::nullopt;
}

// What a step's reward may be, before and after shaping.
struct RewardLimits {
  RewardBounds bounds;  // StepRewardBounds: the shaped reward of any step
  double last_lowest;   // the unshaped reward of a last step: at least this, at most 0
  double shaping;       // ppo.reward_shaping
};

// Scratch the episode checks reuse across the batch (no allocation per agent trajectory).
struct EpisodeScratch {
  std::vector<uint8_t> want_legal;  // num_actions entries
};

// What one agent trajectory of an episode adds up to.
struct TrajectorySums {
  double total = 0, magnitude = 0;  // the unshaped rewards, and the rounding they may carry
  int samples = 0;
  bool stopped_at_horizon = false;
  int surely_wrong = 0, maybe_wrong = 0;  // its declaration wrong for the anomaly (near-ties: maybe)
};

// Under symbols_after_sample, step t follows a sample of agent k's trajectory: its symbol, with
// base action 0 (the only legal one), paying no reward of its own (only the shaping, if any).
std::optional<BatchRefusal> CheckSymbolStep(const TrajectoryData& data, const EnvSpec& spec, const RewardLimits& limits,
                                            int k, int32_t anomaly, int64_t t) {
  const int actions = spec.num_actions();
  if (t >= data.action_size()) return Invalid("last: the final agent trajectory does not end");
  if (data.agent(static_cast<int>(t)) != k || data.anomaly(static_cast<int>(t)) != anomaly ||
      data.last()[static_cast<size_t>(t)] != 0) {
    return Invalid("agent: the symbol step" + At(t) + " (agent " + std::to_string(data.agent(static_cast<int>(t))) +
                   ", anomaly " + std::to_string(data.anomaly(static_cast<int>(t))) + ", last " +
                   std::to_string(static_cast<int>(data.last()[static_cast<size_t>(t)])) + ") does not follow agent " +
                   std::to_string(k) + "'s sample in its episode (anomaly " + std::to_string(anomaly) + ", last 0)");
  }
  const int32_t a = data.action(static_cast<int>(t));
  if (!spec.IsSymbolPhaseAction(a)) {
    return Invalid("action: " + std::to_string(a) + At(t) + " is not a symbol with base action 0");
  }
  const std::string& legal = data.legal();
  for (int i = 0; i < actions; ++i) {
    if (legal[static_cast<size_t>(t * actions + i)] != (spec.IsSymbolPhaseAction(i) ? 1 : 0)) {
      return Invalid("legal: mask" + At(t) + " is not the symbol phase's (every symbol, base action 0)");
    }
  }
  const float r = data.reward(static_cast<int>(t));
  const double shape = ShapingTerm(data, spec, limits.shaping, t, /*last=*/false);
  if (std::abs(r - shape) > 1e-5 + 1e-6 * (std::abs(r) + std::abs(shape))) {
    return Refuse("reward_out_of_range", "reward: " + std::to_string(r) + At(t) + " is not what a symbol can pay");
  }
  return std::nullopt;
}

// Agent k's trajectory of the episode whose anomaly is `anomaly`, from step *t (left after its
// last step): samples then one stop, legal masks as the env writes them, rewards a step can pay;
// under symbols_after_sample each sample followed by its symbol step.
std::optional<BatchRefusal> CheckAgentTrajectory(const TrajectoryData& data, const EnvSpec& spec,
                                                 const RewardLimits& limits, int k, int32_t anomaly, int64_t* t_io,
                                                 TrajectorySums* sums, EpisodeScratch* scratch) {
  const int obs = spec.observation_size(), actions = spec.num_actions(), k_agents = spec.num_agents;
  const int m = spec.num_processes;
  const double c = spec.sampling_cost;
  const int64_t steps = data.action_size();
  const std::string& legal = data.legal();
  const std::string& last = data.last();
  std::vector<uint8_t>& want_legal = scratch->want_legal;
  int64_t& t = *t_io;
  for (int64_t n = 0;; ++n, ++t) {
    if (t >= steps) return Invalid("last: the final agent trajectory does not end");
    if (data.agent(static_cast<int>(t)) != k) {
      return Invalid("agent: " + std::to_string(data.agent(static_cast<int>(t))) + At(t) +
                     ", the episode's trajectory " + std::to_string(k) + " is agent " + std::to_string(k));
    }
    if (n > spec.horizon) return Invalid("action: agent trajectory" + At(t) + " longer than horizon + 1 steps");
    const bool is_last = last[static_cast<size_t>(t)] == 1;
    const int32_t a = spec.BaseAction(data.action(static_cast<int>(t)));  // the symbol is the agent's own
    if (is_last != (a >= m)) {
      return Invalid("action: " + std::to_string(a) + At(t) +
                     (is_last ? " ends a trajectory without stopping" : " stops before the trajectory ends"));
    }
    for (int i = 0; i < actions; ++i) {
      const int base = spec.BaseAction(i);
      want_legal[i] = base >= m || (n < spec.horizon && spec.can_sample(k, base));
    }
    if (!std::equal(want_legal.begin(), want_legal.end(), legal.begin() + t * actions,
                    [](uint8_t w, char l) { return w == static_cast<uint8_t>(l); })) {
      return Invalid("legal: mask" + At(t) + " is not agent " + std::to_string(k) + "'s after " + std::to_string(n) +
                     " samples");
    }
    const float r = data.reward(static_cast<int>(t));
    if (r < limits.bounds.lowest || r > limits.bounds.highest) {
      return Refuse("reward_out_of_range", "reward: " + std::to_string(r) + At(t) + " is outside [" +
                                               std::to_string(limits.bounds.lowest) + ", " +
                                               std::to_string(limits.bounds.highest) + "]");
    }
    const double shape = ShapingTerm(data, spec, limits.shaping, t, is_last);
    const double base = r - shape;
    const double tol = 1e-5 + 1e-6 * (std::abs(r) + std::abs(shape));
    const bool in_range =
        is_last ? base >= limits.last_lowest - tol && base <= tol : base >= -c * k_agents - tol && base <= -c + tol;
    if (!in_range) {
      return Refuse("reward_out_of_range", "reward: " + std::to_string(r) + At(t) + " is not what a " +
                                               (is_last ? "stop" : "sample") + " can pay");
    }
    sums->total += base;
    sums->magnitude += tol;
    if (data.anomaly(static_cast<int>(t)) != anomaly) {
      return Invalid("anomaly: " + std::to_string(data.anomaly(static_cast<int>(t))) + At(t) + ", the episode's is " +
                     std::to_string(anomaly));
    }
    if (is_last && spec.declaration == LEARNED) {
      const int wrong = a - m != anomaly;
      sums->surely_wrong += wrong;
      sums->maybe_wrong += wrong;
    } else if (is_last && spec.declaration == ARGMAX_POSTERIOR) {
      // The env declares the argmax of the posterior this row holds (rounded to float).
      const float* p = data.observation().data() + t * obs;
      const float top = *std::max_element(p, p + m);
      bool others_near_top = false;
      for (int i = 0; i < m; ++i) others_near_top |= i != anomaly && p[i] >= top - 1e-6f;
      sums->surely_wrong += p[anomaly] < top - 1e-6f;
      sums->maybe_wrong += others_near_top;
    }
    if (is_last) {
      sums->samples = static_cast<int>(n);
      sums->stopped_at_horizon = n == spec.horizon;
      ++t;
      return std::nullopt;
    }
    if (spec.symbols_after_sample) {
      ++t;
      if (auto refusal = CheckSymbolStep(data, spec, limits, k, anomaly, t)) return refusal;
    }
  }
}

// What the batch's episodes add up to, for its claimed sums.
struct EpisodeTotals {
  int64_t episodes = 0;
  double risk_sum = 0, risk_tolerance = 0, samples_sum = 0, wrong_low = 0, wrong_high = 0;
};

// The episode from step *t (left after it): K agent trajectories (agents 0 .. K-1) whose
// rewards add up to one Bayes risk, whose terminal part is one of J(w), and an anomaly that
// makes the declarations as wrong as that J says.
std::optional<BatchRefusal> CheckEpisode(const TrajectoryData& data, const EnvSpec& spec, const RewardLimits& limits,
                                         int64_t* t, EpisodeTotals* totals, EpisodeScratch* scratch) {
  const int k_agents = spec.num_agents;
  const int64_t steps = data.action_size();
  const int64_t episode_start = *t;
  double episode_risk = 0, episode_tolerance = 0;
  int episode_samples = 0, horizon_stopped = 0;
  const int32_t anomaly = data.anomaly(static_cast<int>(*t));
  int surely_wrong = 0, maybe_wrong = 0;
  for (int k = 0; k < k_agents; ++k) {
    if (*t >= steps)
      return Invalid("agent: episode at step " + std::to_string(episode_start) + " has " + std::to_string(k) + " of " +
                     std::to_string(k_agents) + " agent trajectories");
    TrajectorySums sums;
    if (auto refused = CheckAgentTrajectory(data, spec, limits, k, anomaly, t, &sums, scratch)) return refused;
    surely_wrong += sums.surely_wrong;
    maybe_wrong += sums.maybe_wrong;
    episode_samples += sums.samples;
    horizon_stopped += sums.stopped_at_horizon ? 1 : 0;
    if (k == 0) {
      episode_risk = -sums.total;
      episode_tolerance = sums.magnitude;
    } else if (std::abs(-sums.total - episode_risk) > episode_tolerance + sums.magnitude) {
      return Refuse("inconsistent_episode",
                    "reward: agent " + std::to_string(k) + " of the episode at step " + std::to_string(episode_start) +
                        " sums to " + std::to_string(sums.total) + ", agent 0 to " + std::to_string(-episode_risk));
    }
  }
  const double terminal = episode_risk - spec.sampling_cost * episode_samples - spec.horizon_penalty * horizon_stopped;
  int low = -1, high = -1;
  for (int w = 0; w <= k_agents; ++w) {
    if (std::abs(terminal - spec.terminal_cost[w]) <= episode_tolerance + 1e-6 * std::abs(terminal)) {
      if (low < 0) low = w;
      high = w;
    }
  }
  if (low < 0) {
    return Refuse("inconsistent_episode", "reward: the episode at step " + std::to_string(episode_start) +
                                              " has a terminal cost of " + std::to_string(terminal) +
                                              ", which is no J(w)");
  }
  if (spec.declaration != NOT_MINE && (surely_wrong > high || maybe_wrong < low)) {
    return Refuse("inconsistent_episode", "anomaly: " + std::to_string(anomaly) + " for the episode at step " +
                                              std::to_string(episode_start) + " makes " + std::to_string(surely_wrong) +
                                              " to " + std::to_string(maybe_wrong) +
                                              " declarations wrong; its terminal cost says " + std::to_string(low) +
                                              " to " + std::to_string(high));
  }
  ++totals->episodes;
  totals->risk_sum += episode_risk;
  totals->risk_tolerance += episode_tolerance;
  totals->samples_sum += episode_samples;
  totals->wrong_low += low;
  totals->wrong_high += high;
  return std::nullopt;
}

// The batch's claimed episode sums against what its steps add up to.
std::optional<BatchRefusal> CheckEpisodeSums(const TrajectoryData& data, const EpisodeTotals& totals) {
  if (data.episodes() != totals.episodes) {
    return Refuse("forged_episode_sums", "episodes: " + std::to_string(data.episodes()) + ", the steps hold " +
                                             std::to_string(totals.episodes));
  }
  for (double v : {data.bayes_risk_sum(), data.wrong_sum(), data.samples_sum()}) {
    if (!std::isfinite(v)) return Invalid("episode sums: " + std::to_string(v) + " is not finite");
  }
  if (std::abs(data.bayes_risk_sum() - totals.risk_sum) > totals.risk_tolerance + 1e-9 * std::abs(totals.risk_sum)) {
    return Refuse("forged_episode_sums", "bayes_risk_sum: " + std::to_string(data.bayes_risk_sum()) +
                                             ", the rewards say " + std::to_string(totals.risk_sum));
  }
  if (std::abs(data.samples_sum() - totals.samples_sum) > 0.5) {
    return Refuse("forged_episode_sums", "samples_sum: " + std::to_string(data.samples_sum()) + ", the steps hold " +
                                             std::to_string(totals.samples_sum));
  }
  if (data.wrong_sum() < totals.wrong_low - 0.5 || data.wrong_sum() > totals.wrong_high + 0.5) {
    return Refuse("forged_episode_sums", "wrong_sum: " + std::to_string(data.wrong_sum()) +
                                             ", the terminal costs allow " + std::to_string(totals.wrong_low) + " to " +
                                             std::to_string(totals.wrong_high));
  }
  return std::nullopt;
}

}  // namespace

RewardBounds StepRewardBounds(const EnvSpec& spec, double reward_shaping) {
  const double max_j = *std::max_element(spec.terminal_cost.begin(), spec.terminal_cost.end());
  const int k = spec.num_agents;
  return {-(spec.sampling_cost * (k - 1) * spec.horizon + max_j + k * spec.horizon_penalty + spec.sampling_cost * k) -
              reward_shaping,
          reward_shaping};
}

std::optional<BatchRefusal> CheckTrajectoryData(const TrajectoryData& data, const EnvSpec& spec,
                                                const BatchContext& context) {
  if (auto refused = CheckHeader(data, spec, context)) return refused;
  if (auto refused = CheckSizes(data, spec)) return refused;
  if (auto refused = CheckStepValues(data, spec)) return refused;
  if (auto refused = CheckObservations(data, spec)) return refused;
  const RewardLimits limits{StepRewardBounds(spec, context.reward_shaping),
                            -(spec.sampling_cost * (spec.num_agents - 1) * spec.horizon +
                              *std::max_element(spec.terminal_cost.begin(), spec.terminal_cost.end()) +
                              spec.num_agents * spec.horizon_penalty),
                            context.reward_shaping};
  EpisodeTotals totals;
  EpisodeScratch scratch{std::vector<uint8_t>(static_cast<size_t>(spec.num_actions()))};
  for (int64_t t = 0; t < data.action_size();) {
    if (auto refused = CheckEpisode(data, spec, limits, &t, &totals, &scratch)) return refused;
  }
  if (auto refused = CheckEpisodeSums(data, totals)) return refused;
  if (context.behaviour) return CheckBehaviourLogProbs(data, *context.behaviour);
  return std::nullopt;
}

std::optional<BatchRefusal> CheckBehaviourLogProbs(const TrajectoryData& data, const ActorNetwork& behaviour,
                                                   double audit_fraction, uint64_t audit_seed) {
  const int64_t steps = data.action_size();
  const int obs = behaviour.observation_size(), a_size = behaviour.num_actions();
  const float* observation = data.observation().data();
  const uint8_t* legal = reinterpret_cast<const uint8_t*>(data.legal().data());
  const int32_t* action = data.action().data();
  const uint8_t* last = reinterpret_cast<const uint8_t*>(data.last().data());
  std::vector<int64_t> rows;  // the audited steps; empty: all of them
  std::vector<float> sub_observation;
  std::vector<uint8_t> sub_legal, sub_last;
  std::vector<int32_t> sub_action;
  if (audit_fraction < 1.0) {
    Rng rng(audit_seed);
    if (behaviour.recurrent()) {
      // A recurrent actor's step depends on the trajectory before it: audit whole trajectories.
      for (int64_t begin = 0; begin < steps;) {
        int64_t end = begin;
        while (end + 1 < steps && !last[end]) ++end;
        if (rng.Uniform() < audit_fraction) {
          for (int64_t t = begin; t <= end; ++t) rows.push_back(t);
        }
        begin = end + 1;
      }
      if (rows.empty()) {
        for (int64_t t = 0; t < steps; ++t) {
          rows.push_back(t);
          if (last[t]) break;
        }
      }
    } else {
      for (int64_t t = 0; t < steps; ++t) {
        if (rng.Uniform() < audit_fraction) rows.push_back(t);
      }
      if (rows.empty()) rows.push_back(static_cast<int64_t>(rng.Uniform() * static_cast<double>(steps)));
    }
    for (size_t j = 0; j < rows.size(); ++j) {
      const int64_t t = rows[j];
      sub_observation.insert(sub_observation.end(), observation + t * obs, observation + (t + 1) * obs);
      sub_legal.insert(sub_legal.end(), legal + t * a_size, legal + (t + 1) * a_size);
      sub_action.push_back(action[t]);
      sub_last.push_back(j + 1 == rows.size() || rows[j + 1] != t + 1 ? 1 : last[t]);
    }
    observation = sub_observation.data();
    legal = sub_legal.data();
    action = sub_action.data();
    last = sub_last.data();
  }
  const int64_t checked = rows.empty() ? steps : static_cast<int64_t>(rows.size());
  std::vector<float> recomputed;
  BehaviourLogProbs(behaviour, observation, legal, action, checked, recomputed, last);
  for (int64_t j = 0; j < checked; ++j) {
    const int64_t i = rows.empty() ? j : rows[j];
    const double claimed = data.log_prob(static_cast<int>(i));
    if (std::abs(claimed - recomputed[j]) > kLogProbTolerance * (1.0 + std::abs(recomputed[j]))) {
      return Refuse("not_behaviour_policy", "log_prob: " + std::to_string(claimed) + At(i) + ", policy v" +
                                                std::to_string(data.policy_version()) + " gives " +
                                                std::to_string(recomputed[j]));
    }
  }
  return std::nullopt;
}

}  // namespace marla
