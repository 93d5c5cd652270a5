// VecEnv's deployed-agent mode (vec_env.h, "Deployed agent"): one agent of a team, driven by the
// field's samples and its peers' messages instead of the simulator's draws and channel.
#include <stdexcept>
#include <string>

#include "env/vec_env.h"

namespace marla {

void VecEnv::BeginAgentEpisode(int agent, int64_t episode) {
  if (num_envs_ != 1) throw std::invalid_argument("VecEnv: an agent's env holds one environment");
  if (agent < 0 || agent >= k_) {
    throw std::invalid_argument("VecEnv: agent " + std::to_string(agent) + " out of range 0.." +
                                std::to_string(k_ - 1));
  }
  if (episode < 0) throw std::invalid_argument("VecEnv: episode must be >= 0, got " + std::to_string(episode));
  agent_ = agent;
  max_episodes_ = -1;
  next_episode_ = episode;
  StartEpisode(0);
  anomaly_[0] = -1;
  for (int k = 0; k < k_; ++k) active_[k] = k == agent ? 1 : 0;
  active_count_[0] = 1;
}

VecEnv::AgentAction VecEnv::ResolveAgentAction(int32_t joint_action, int32_t declaration) const {
  if (agent_ < 0 || !active_[agent_] || symbol_phase_) throw std::logic_error("VecEnv: no active agent to act");
  ValidateSlot(agent_, joint_action, &declaration);
  const int32_t action = spec_.BaseAction(joint_action);
  const bool learned_symbols = spec_.messages == LEARNED_SYMBOLS;
  AgentAction resolved{};
  if (action < m_ && samples_[agent_] < spec_.horizon) {
    resolved.sample = true;
    resolved.process_or_declaration = action;
    resolved.symbol = spec_.symbols_after_sample             ? kNoMessage  // chosen after the sample
                      : learned_symbols                      ? spec_.ActionSymbol(joint_action)
                      : spec_.messages == QUANTIZED_EVIDENCE ? kNoMessage
                                                             : spec_.SampleSymbol(action, 0);
    return resolved;
  }
  int32_t d = kRuleDeclaration;
  if (action >= m_) d = spec_.declaration == LEARNED ? action - m_ : declaration;
  if (d == kRuleDeclaration) d = RuleDeclaration(agent_);
  resolved.sample = false;
  resolved.process_or_declaration = d;
  resolved.symbol = learned_symbols ? spec_.ActionSymbol(joint_action) : spec_.DeclarationSymbol(d);
  return resolved;
}

void VecEnv::PlayAgentAction(const AgentAction& action, double observation) {
  if (agent_ < 0 || !active_[agent_]) throw std::logic_error("VecEnv: no active agent to act");
  ++steps_[0];
  if (action.sample) {
    Sample(agent_, action.process_or_declaration, observation);
    if (!mirror_.empty()) {
      MirrorOwnSample(agent_);  // a round whose messages were never handed over
      own_pending_[agent_] = action.process_or_declaration;
    }
  } else {
    Stop(agent_, action.process_or_declaration);
  }
  if (spec_.messages == LEARNED_SYMBOLS) message_[agent_] = action.symbol;
  if (spec_.symbols_after_sample && action.sample) {
    chooses_symbol_[agent_] = 1;
    symbol_phase_ = true;
  }
}

int32_t VecEnv::ChooseAgentSymbol(int32_t joint_action) {
  if (agent_ < 0 || !symbol_phase_) throw std::logic_error("VecEnv: no symbol to choose");
  ValidateSymbolAction(agent_, joint_action);
  message_[agent_] = spec_.ActionSymbol(joint_action);
  chooses_symbol_[agent_] = 0;
  if (!pooled_view_.empty()) view_own_pending_[agent_] = 1;
  symbol_phase_ = false;
  return message_[agent_];
}

void VecEnv::ReceiveFromPeers(std::span<const int32_t> symbols) {
  if (agent_ < 0) throw std::logic_error("VecEnv: ReceiveFromPeers needs an agent's env");
  if (symbols.size() != static_cast<size_t>(k_)) {
    throw std::invalid_argument("VecEnv::ReceiveFromPeers: expected " + std::to_string(k_) + " symbols, got " +
                                std::to_string(symbols.size()));
  }
  const int32_t alphabet = spec_.symbol_bound();
  for (int j = 0; j < k_; ++j) {
    if (j == agent_) continue;
    const int32_t symbol = symbols[j];
    if (symbol != kNoMessage && (symbol < 0 || symbol >= alphabet)) {
      throw std::invalid_argument("VecEnv::ReceiveFromPeers: symbol " + std::to_string(symbol) + " from peer " +
                                  std::to_string(j) + " out of range");
    }
    Arrive(static_cast<size_t>(agent_) * k_ + j, symbol);
  }
  if (evidence_increments_) ReadPeerSamples(0);
  if (spec_.has_quantized_evidence()) ReadPeerBins(0);
  if (!pooled_view_.empty()) ReadPooledView(0);
  if (!mirror_.empty()) MirrorOwnSample(agent_);
}

}  // namespace marla
