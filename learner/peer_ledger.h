// PeerLedger: per-connection accounting on the learner's ROUTER socket, and the per-peer limit
// that keeps one hostile peer from costing the learner more than a fixed rate of rejections.
//
// A peer is one ZeroMQ connection (its routing id). Every message is counted against its peer;
// each rejected message spends one token of the peer's budget (refilled at rejects_per_s, at
// most rejects_per_s banked). A peer with no token left is quarantined: its messages are
// dropped unread and counted as rate_limited until a token has refilled. Honest workers are
// never rejected, so the limit costs them nothing. At most max_peers are remembered; the one
// seen least recently is forgotten first, so memory is bounded under a flood of connections.
#ifndef MARLA_LEARNER_PEER_LEDGER_H_
#define MARLA_LEARNER_PEER_LEDGER_H_

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

namespace marla {

struct PeerStats {
  std::string routing_id, address;  // address: "Peer-Address" of the connection, "" if unknown
  uint64_t messages = 0, bytes = 0, rejected = 0, rate_limited = 0;
};

class PeerLedger {
 public:
  using Clock = std::chrono::steady_clock;

  explicit PeerLedger(double rejects_per_s, size_t max_peers = 4096);

  // Counts a message of `bytes` from the peer; false when the peer is quarantined (the message
  // must be dropped unread; it is counted as rate_limited). *is_new: first message of the peer.
  bool Admit(const std::string& routing_id, size_t bytes, Clock::time_point now, bool* is_new = nullptr);
  void SetAddress(const std::string& routing_id, const std::string& address);
  // Spends one token of the peer's budget (a message of it was rejected).
  void CountRejected(const std::string& routing_id);

  uint64_t rate_limited() const { return rate_limited_; }
  size_t size() const { return peers_.size(); }
  // The n peers with the most rejected + rate-limited messages (then most messages), in order.
  std::vector<PeerStats> Worst(size_t n) const;

 private:
  struct Peer {
    PeerStats stats;
    double tokens = 0;
    Clock::time_point refilled, last_seen;
  };
  void EvictOldest();

  double rate_;
  size_t max_peers_;
  uint64_t rate_limited_ = 0;
  std::unordered_map<std::string, Peer> peers_;
};

}  // namespace marla

#endif  // MARLA_LEARNER_PEER_LEDGER_H_
