#include "learner/peer_ledger.h"

#include <algorithm>

namespace marla {

PeerLedger::PeerLedger(double rejects_per_s, size_t max_peers)
    : rate_(std::max(rejects_per_s, 1.0)), max_peers_(std::max<size_t>(max_peers, 1)) {}

bool PeerLedger::Admit(const std::string& routing_id, size_t bytes, Clock::time_point now, bool* is_new) {
  auto it = peers_.find(routing_id);
  if (is_new) *is_new = it == peers_.end();
  if (it == peers_.end()) {
    if (peers_.size() >= max_peers_) EvictOldest();
    Peer peer;
    peer.stats.routing_id = routing_id;
    peer.tokens = rate_;
    peer.refilled = now;
    it = peers_.emplace(routing_id, std::move(peer)).first;
  }
  Peer& peer = it->second;
  peer.last_seen = now;
  ++peer.stats.messages;
  peer.stats.bytes += bytes;
  peer.tokens = std::min(rate_, peer.tokens + rate_ * std::chrono::duration<double>(now - peer.refilled).count());
  peer.refilled = now;
  if (peer.tokens < 1.0) {
    ++peer.stats.rate_limited;
    ++rate_limited_;
    return false;
  }
  return true;
}

void PeerLedger::SetAddress(const std::string& routing_id, const std::string& address) {
  if (auto it = peers_.find(routing_id); it != peers_.end()) it->second.stats.address = address;
}

void PeerLedger::CountRejected(const std::string& routing_id) {
  auto it = peers_.find(routing_id);
  if (it == peers_.end()) return;
  ++it->second.stats.rejected;
  it->second.tokens = std::max(0.0, it->second.tokens - 1.0);
}

std::vector<PeerStats> PeerLedger::Worst(size_t n) const {
  std::vector<PeerStats> all;
  all.reserve(peers_.size());
  for (const auto& [id, peer] : peers_) all.push_back(peer.stats);
  auto key = [](const PeerStats& s) { return std::make_pair(s.rejected + s.rate_limited, s.messages); };
  const size_t keep = std::min(n, all.size());
  std::partial_sort(all.begin(), all.begin() + static_cast<std::ptrdiff_t>(keep), all.end(),
                    [&](const PeerStats& a, const PeerStats& b) { return key(a) > key(b); });
  all.resize(keep);
  return all;
}

void PeerLedger::EvictOldest() {
  auto oldest = peers_.begin();
  for (auto it = peers_.begin(); it != peers_.end(); ++it) {
    if (it->second.last_seen < oldest->second.last_seen) oldest = it;
  }
  if (oldest != peers_.end()) peers_.erase(oldest);
}

}  // namespace marla
