#include "env/pooled_code_view.h"

#include <algorithm>
#include <cmath>

namespace marla {

PooledCodeViews::PooledCodeViews(const EnvSpec& spec, int slots)
    : code_(spec), m_(spec.num_processes), k_(spec.num_agents) {
  SetEvidenceLevels(code_, spec.pooled_code_levels());
  for (double q : spec.prior) log_prior_.push_back(std::log(q));
  views_.assign(static_cast<size_t>(slots) * m_, 0.0);
  picks_.assign(static_cast<size_t>(slots) * k_, -1);
  scratch_.assign(m_, 0.0);
}

void PooledCodeViews::Start(int s) {
  std::copy(log_prior_.begin(), log_prior_.end(), views_.begin() + static_cast<size_t>(s) * m_);
  Pick(s);
}

void PooledCodeViews::Add(int s, int j, int32_t symbol) {
  const int process = pick(s, j);
  if (process < 0 || symbol < 0 || symbol >= levels()) return;
  views_[static_cast<size_t>(s) * m_ + process] += code_.evidence_bin_llr[symbol];
}

void PooledCodeViews::Pick(int s) {
  const double sum = Weights(s, scratch_.data());
  for (int j = 0; j < k_; ++j) {
    picks_[static_cast<size_t>(s) * k_ + j] = SummarizeBelief(code_, j, scratch_.data(), sum).best_accessible;
  }
}

double PooledCodeViews::Weights(int s, double* weights) const {
  const double* v = view(s);
  const double top = *std::max_element(v, v + m_);
  double sum = 0.0;
  for (int i = 0; i < m_; ++i) sum += weights[i] = std::exp(v[i] - top);
  return sum;
}

}  // namespace marla
