#include "env/episode_draws.h"

#include <algorithm>

namespace marla {
namespace {
constexpr uint64_t kAnomalyStream = 0xA11A;
}  // namespace

std::vector<double> PriorCdf(const EnvSpec& spec) {
  std::vector<double> cdf;
  double cum = 0.0;
  for (double p : spec.prior) {
    cum += p;
    cdf.push_back(cum);
  }
  cdf.back() = 1.0;
  return cdf;
}

int DrawAnomaly(std::span<const double> prior_cdf, uint64_t seed, int64_t episode) {
  Rng rng(DeriveSeed(seed, static_cast<uint64_t>(episode), kAnomalyStream));
  const double u = rng.Uniform();
  const int m = static_cast<int>(prior_cdf.size());
  const int i = static_cast<int>(std::upper_bound(prior_cdf.begin(), prior_cdf.end(), u) - prior_cdf.begin());
  return std::min(i, m - 1);
}

Rng NoiseStream(uint64_t seed, int64_t episode, int agent) {
  return Rng(DeriveSeed(seed, static_cast<uint64_t>(episode), static_cast<uint64_t>(agent)));
}

EpisodeScore ScoreEpisode(const EnvSpec& spec, int anomaly, std::span<const int> samples,
                          std::span<const int32_t> declarations) {
  EpisodeScore score;
  for (size_t k = 0; k < samples.size(); ++k) {
    const int32_t d = declarations[k];
    const bool correct = d != kNoDeclaration && spec.DeclarationCorrect(static_cast<int>(k), d, anomaly);
    score.wrong += correct ? 0 : 1;
    score.horizon_stopped += samples[k] >= spec.horizon ? 1 : 0;
    score.total_samples += samples[k];
  }
  score.terminal_cost = spec.terminal_cost[score.wrong] + spec.horizon_penalty * score.horizon_stopped;
  score.bayes_risk = spec.sampling_cost * score.total_samples + score.terminal_cost;
  return score;
}

}  // namespace marla
