// What VecEnv shows a policy (vec_env.h): each agent's observation, the global state the
// critic reads, and each agent's legal actions. The callers write them once a step for every
// slot, apart from the simulation itself.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <span>

#include "env/vec_env.h"

namespace marla {

void VecEnv::WriteObservation(int s, float* out) const {
  const int k = s % k_;
  const double* w = weights(s);
  const double inv = 1.0 / weight_sum_[s];
  for (int i = 0; i < m_; ++i) out[i] = static_cast<float>(w[i] * inv);
  if (spec_.own_last_sample) {
    float* own = out + spec_.observation_size() - 2 * m_;
    std::fill(own, own + 2 * m_, 0.0f);
    if (const int last = last_sampled_[s]; last >= 0) {
      own[last] = 1.0f;  // the ratio Sample added to the log-likelihood
      own[m_ + last] = static_cast<float>(std::clamp(llr_scale_ * last_obs_[s] - llr_offset_, -5.0, 5.0));
    }
  }
  if (spec_.messages == NONE) return;
  float* msg = out + m_;
  if (spec_.messages == LEARNED_SYMBOLS) {
    const int symbols = spec_.learned_symbols();
    for (int j = 0; j < k_; ++j) {
      if (j == k) continue;
      std::fill(msg, msg + symbols, 0.0f);
      const int32_t symbol = received_[static_cast<size_t>(s) * k_ + j];
      if (symbol >= 0 && symbol < symbols) msg[symbol] = 1.0f;
      msg += symbols;
      if (!spec_.peer_sample_counts) continue;
      const int* counts = &received_count_[(static_cast<size_t>(s) * k_ + j) * symbols];
      for (int t = 0; t < symbols; ++t) msg[t] = count_feature_[counts[t]];
      msg += symbols;
    }
    if (pooled_view_.empty()) return;
    // pooled_code_view, in the peer-evidence slot: what turns the agent's own log posterior (as
    // this observation holds it) into its view, the agent's own pick one nat above the rest.
    const double* view = pooled_view_.view(s);
    const double top = *std::max_element(view, view + m_);
    const int pick = pooled_view_.pick(s, k);
    for (int i = 0; i < m_; ++i) {
      const double log_posterior = std::log(std::max(out[i], 1e-12f));
      const double belief = view[i] - top - (i == pick ? 0.0 : 1.0);
      msg[i] = static_cast<float>(std::clamp((belief - log_posterior) / 10.0, -5.0, 5.0));
    }
    return;
  }
  const int width = m_ + 1;
  for (int j = 0; j < k_; ++j) {
    if (j == k) continue;
    std::fill(msg, msg + width, 0.0f);
    const int32_t symbol = received_[static_cast<size_t>(s) * k_ + j];
    if (const int process = spec_.SymbolProcess(symbol); process >= 0) {
      msg[process] = 1.0f;
    } else if (const int declared = spec_.SymbolDeclarationIndex(symbol); declared >= 0) {
      if (declared < m_) msg[declared] = 1.0f;  // m_: "not mine"
      msg[m_] = 1.0f;
    }
    msg += width;
    if (!spec_.peer_sample_counts) continue;
    const int* counts = &received_count_[(static_cast<size_t>(s) * k_ + j) * m_];
    for (int i = 0; i < m_; ++i) msg[i] = count_feature_[counts[i]];
    msg += m_;
  }
  if (evidence_.empty()) return;
  const double* evidence = &evidence_[static_cast<size_t>(s) * m_];
  for (int i = 0; i < m_; ++i) msg[i] = static_cast<float>(std::clamp(evidence[i] / 10.0, -5.0, 5.0));
}

void VecEnv::WriteObservations(std::span<float> out) const {
  const size_t obs = spec_.observation_size();
  if (out.size() != obs * num_envs_ * k_) throw std::invalid_argument("WriteObservations: wrong buffer size");
  for (int s = 0; s < num_envs_ * k_; ++s) WriteObservation(s, out.data() + s * obs);
}

void VecEnv::WriteGlobalStates(std::span<float> out) const {
  const size_t obs = spec_.observation_size();
  if (out.size() != obs * num_envs_ * k_) throw std::invalid_argument("WriteGlobalStates: wrong buffer size");
  for (int s = 0; s < num_envs_ * k_; ++s) {
    float* dst = out.data() + s * obs;  // env e's state is the K observations of its agents
    if (active_[s]) {
      WriteObservation(s, dst);
    } else {
      std::fill(dst, dst + obs, 0.0f);
    }
  }
}

void VecEnv::WriteLegalActions(std::span<uint8_t> out) const {
  const size_t a = spec_.num_actions();
  if (out.size() != a * num_envs_ * k_) throw std::invalid_argument("WriteLegalActions: wrong buffer size");
  for (int s = 0; s < num_envs_ * k_; ++s) WriteLegalActions(s, out.data() + s * a);
}

void VecEnv::WriteLegalActions(int s, uint8_t* out) const {
  const int k = s % k_, a = spec_.base_actions();
  if (symbol_phase_) {  // for the agents that sampled
    for (int i = 0; i < spec_.num_actions(); ++i) out[i] = chooses_symbol_[s] && spec_.IsSymbolPhaseAction(i) ? 1 : 0;
    return;
  }
  const bool more = samples_[s] < spec_.horizon;
  for (int i = 0; i < m_; ++i) out[i] = more && spec_.can_sample(k, i) ? 1 : 0;
  for (int i = m_; i < a; ++i) out[i] = 1;
  // Every symbol may go with every base action.
  for (int symbol = 1; symbol < spec_.learned_symbols(); ++symbol) std::copy(out, out + a, out + symbol * a);
}

}  // namespace marla
