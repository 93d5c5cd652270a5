// The random draws and the score of one episode, shared by the simulator (VecEnv) and the
// deployed team's field (field/field_server.h), so a team of agent processes plays exactly the
// episodes `marla eval` plays on the same seed.
//
// Episode n of root seed S: the anomaly comes from stream (S, n, kAnomalyStream) and agent k's
// observation noise from stream (S, n, k), one normal draw per sample in the order of its
// samples. Nothing else (the slot, the batch, the other agents, the channel) enters.
#ifndef MARLA_ENV_EPISODE_DRAWS_H_
#define MARLA_ENV_EPISODE_DRAWS_H_

#include <cstdint>
#include <span>
#include <vector>

#include "env/env_spec.h"
#include "env/rng.h"

namespace marla {

// A declaration that was never made (an agent that died before stopping): always wrong.
inline constexpr int32_t kNoDeclaration = -3;

// Cumulative prior over the M processes (the last entry exactly 1).
std::vector<double> PriorCdf(const EnvSpec& spec);
// The anomaly of episode `episode`.
int DrawAnomaly(std::span<const double> prior_cdf, uint64_t seed, int64_t episode);
// Agent `agent`'s observation-noise stream of episode `episode`, at its first sample.
Rng NoiseStream(uint64_t seed, int64_t episode, int agent);
// One sample of a process: N(mu, sigma^2) if it is the anomaly, else N(0, sigma^2).
inline double DrawObservation(const EnvSpec& spec, bool anomalous, Rng& noise) {
  return (anomalous ? spec.anomaly_mean : 0.0) + spec.noise_std * noise.Normal();
}

// What an episode cost the team, from each agent's sample count and declaration.
struct EpisodeScore {
  int wrong = 0;            // agents whose declaration was wrong (or never made)
  int horizon_stopped = 0;  // agents stopped with `horizon` samples
  int total_samples = 0;
  double terminal_cost = 0.0;  // J(wrong) + horizon penalties
  double bayes_risk = 0.0;     // c * total_samples + terminal_cost
};
EpisodeScore ScoreEpisode(const EnvSpec& spec, int anomaly, std::span<const int> samples,
                          std::span<const int32_t> declarations);

}  // namespace marla

#endif  // MARLA_ENV_EPISODE_DRAWS_H_
