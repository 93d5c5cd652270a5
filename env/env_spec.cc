#include "env/env_spec.h"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace marla {

int EnvSpec::base_actions() const { return declaration == LEARNED ? 2 * num_processes : num_processes + 1; }

int EnvSpec::message_width_per_peer() const {
  if (messages == LEARNED_SYMBOLS) return learned_symbols();
  return messages != NONE ? num_processes + 1 : 0;
}

int EnvSpec::count_width_per_peer() const {
  if (!peer_sample_counts) return 0;
  return messages == LEARNED_SYMBOLS ? learned_symbols() : num_processes;
}

int EnvSpec::observation_width_per_peer() const { return message_width_per_peer() + count_width_per_peer(); }

int EnvSpec::observation_size() const {
  return num_processes + (num_agents - 1) * observation_width_per_peer() +
         (observes_peer_evidence() ? num_processes : 0) + (own_last_sample ? 2 * num_processes : 0);
}

int EnvSpec::message_symbols() const {
  if (messages == NONE) return 0;
  if (messages == LEARNED_SYMBOLS) return learned_symbols();
  // "sampled i" in each bin for every process, "declared d" for every process, and "not mine".
  return (message_levels() + 1) * num_processes + (declaration == NOT_MINE ? 1 : 0);
}

int EnvSpec::message_bits() const {
  const int symbols = message_symbols();
  if (symbols <= 1) return 0;
  return static_cast<int>(std::ceil(std::log2(static_cast<double>(symbols))));
}

bool EnvSpec::restricted() const {
  for (const auto& set : access) {
    if (static_cast<int>(set.size()) != num_processes) return true;
  }
  return false;
}

bool EnvSpec::DeclarationCorrect(int agent, int32_t d, int anomaly) const {
  if (d == kNotMine) return !can_sample(agent, anomaly);
  return d == anomaly;
}

std::string EnvSpec::Describe() const {
  std::ostringstream out;
  out << "M=" << num_processes << " K=" << num_agents << " mu=" << anomaly_mean << " sigma=" << noise_std
      << " c=" << sampling_cost << " J=[";
  for (size_t i = 0; i < terminal_cost.size(); ++i) out << (i ? "," : "") << terminal_cost[i];
  out << "] horizon=" << horizon << " messages=" << MessageScheme_Name(messages)
      << (peer_sample_counts ? "+counts" : "") << (own_last_sample ? "+own-sample" : "")
      << (symbols_after_sample ? "+after-sample" : "") << (has_pooled_code_view() ? "+pooled-view" : "")
      << (has_peer_evidence() ? (peer_evidence_echo ? "+echo-evidence" : "+evidence") : "")
      << (messages == QUANTIZED_EVIDENCE ? ":" + std::to_string(evidence_bits) + "bits" : "")
      << (messages == LEARNED_SYMBOLS ? ":" + std::to_string(symbol_bits) + "bits" : "");
  if (imperfect_channel()) out << " channel=loss:" << channel_loss << ",delay:" << channel_delay;
  out << " declaration=" << DeclarationRule_Name(declaration) << " access=";
  for (size_t k = 0; k < access.size(); ++k) {
    out << (k ? "|" : "");
    if (static_cast<int>(access[k].size()) == num_processes) {
      out << "all";
    } else {
      out << access[k].front() << "-" << access[k].back();
      if (access[k].back() - access[k].front() + 1 != static_cast<int>(access[k].size())) {
        out << "(" << access[k].size() << ")";
      }
    }
  }
  return out.str();
}

BeliefSummary SummarizeBelief(const EnvSpec& spec, int k, const double* w, double sum) {
  const int m = spec.num_processes;
  const uint8_t* access = &spec.access_mask[static_cast<size_t>(k) * m];
  double top = -1.0, top_access = -1.0, outside = 0.0;
  int arg_top = 0, arg_access = -1;
  for (int i = 0; i < m; ++i) {
    const double wi = w[i];
    if (wi > top) top = wi, arg_top = i;
    if (access[i]) {
      if (wi > top_access) top_access = wi, arg_access = i;
    } else {
      outside += wi;
    }
  }
  BeliefSummary out;
  out.best_accessible = arg_access;
  if (spec.declaration == NOT_MINE) {
    if (outside > top_access) {
      out.declaration = kNotMine;
      out.top_probability = outside / sum;
    } else {
      out.declaration = arg_access;
      out.top_probability = top_access / sum;
    }
  } else {
    out.declaration = arg_top;
    out.top_probability = top / sum;
  }
  return out;
}

namespace {

double NormalCdf(double z) { return 0.5 * std::erfc(-z / std::sqrt(2.0)); }

// z with NormalCdf(z) = q, q in (0, 1), by bisection (to the last bit of a double).
double NormalQuantile(double q) {
  double lo = -40.0, hi = 40.0;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    (NormalCdf(mid) < q ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

}  // namespace

void SetEvidenceBins(EnvSpec& spec, int bits) {
  SetEvidenceLevels(spec, 1 << bits);
  spec.evidence_bits = bits;
}

void SetEvidenceLevels(EnvSpec& spec, int bins) {
  const double mu = spec.anomaly_mean, sigma = spec.noise_std;
  spec.evidence_edges.clear();
  spec.evidence_bin_llr.clear();
  for (int b = 1; b < bins; ++b) {
    spec.evidence_edges.push_back(mu / 2.0 + sigma * NormalQuantile(static_cast<double>(b) / bins));
  }
  for (int b = 0; b < bins; ++b) {
    const double lo = b == 0 ? -INFINITY : spec.evidence_edges[b - 1];
    const double hi = b == bins - 1 ? INFINITY : spec.evidence_edges[b];
    // Each tail computed from its own side, so no bin's mass is a difference of two numbers near 1.
    auto mass = [&](double mean) {
      const double a = (lo - mean) / sigma, c = (hi - mean) / sigma;
      return c <= 0.0 ? NormalCdf(c) - NormalCdf(a) : NormalCdf(-a) - NormalCdf(-c);
    };
    spec.evidence_bin_llr.push_back(std::log(mass(mu) / mass(0.0)));
  }
}

std::vector<std::vector<int>> LayoutAccessSets(Layout layout, int m, int k) {
  std::vector<std::vector<int>> sets(k);
  for (int a = 0; a < k; ++a) {
    int begin = 0, end = m;
    if (layout == OVERLAP || layout == NO_OVERLAP) {
      begin = static_cast<int>(static_cast<int64_t>(a) * m / k);
      end = static_cast<int>(static_cast<int64_t>(a + 1) * m / k);
      if (layout == OVERLAP) {
        begin = std::max(0, begin - 1);
        end = std::min(m, end + 1);
      }
    }
    for (int i = begin; i < end; ++i) sets[a].push_back(i);
  }
  return sets;
}

}  // namespace marla
