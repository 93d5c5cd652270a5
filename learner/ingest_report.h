// The learner's ingest figures and <run_dir>/ingest.json, the report of what the workers sent
// and what became of it: accepted, trained, stale or rejected by reason, per session (alive and
// the newest departed ones) and the connections with the most rejected messages. Rewritten
// atomically after every update and every second; metrics.prom carries the same counters.
#ifndef MARLA_LEARNER_INGEST_REPORT_H_
#define MARLA_LEARNER_INGEST_REPORT_H_

#include <cstdint>
#include <map>
#include <string>

namespace marla {

class PeerLedger;
class SessionTable;

struct IngestCounters {
  uint64_t accepted_batches = 0, accepted_steps = 0;
  uint64_t trained_steps = 0;                              // steps that went into updates
  uint64_t decoded_steps = 0;                              // ingest_only: steps decoded and dropped
  uint64_t stale_batches = 0, stale_steps = 0;             // too old for the mode, dropped
  uint64_t send_failures = 0;                              // grants/replies ZeroMQ could not queue
  uint64_t checkpoint_failures = 0;                        // periodic checkpoints that could not be written
  uint64_t dropped_updates = 0, dropped_update_steps = 0;  // updates that failed (UpdateError)
  uint64_t sessions_joined = 0, sessions_timed_out = 0;
  uint64_t repeated_hellos = 0;                // a joining worker's Hello again, answered with its session
  uint64_t zap_admitted = 0, zap_refused = 0;  // CURVE handshakes by the allow-list
  std::map<std::string, uint64_t> rejected;    // reason -> messages
};

// What ingest.json reports besides the counters.
struct IngestReport {
  double wall_seconds = 0;
  uint64_t policy_version = 0, agent_steps = 0, updates = 0;
  int64_t pending_steps = 0;  // accepted agent-steps waiting for the next update
  uint64_t metrics_write_failures = 0;
  bool curve = false;
  const IngestCounters* counters = nullptr;
  const PeerLedger* peers = nullptr;
  const SessionTable* sessions = nullptr;
};

std::string Hex(const std::string& bytes);

// ingest.json's text (one JSON object; the fields docs/ and the tests read).
std::string IngestReportJson(const IngestReport& report);
// Replaces <run_dir>/ingest.json atomically. Never throws: a failed write is logged, and the
// next one (a second later) tries again.
void WriteIngestReport(const std::string& run_dir, const IngestReport& report);

}  // namespace marla

#endif  // MARLA_LEARNER_INGEST_REPORT_H_
