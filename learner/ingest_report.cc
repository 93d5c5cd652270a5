#include "learner/ingest_report.h"

#include <spdlog/spdlog.h>

#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "learner/peer_ledger.h"
#include "learner/session_table.h"
#include "process/checkpoint_file.h"

namespace marla {
namespace {

nlohmann::json SessionJson(const Session& s, bool alive) {
  char id_hex[20];
  std::snprintf(id_hex, sizeof id_hex, "%016llx", static_cast<unsigned long long>(s.id));
  return {{"session", id_hex},
          {"name", s.name},
          {"incarnation", s.incarnation},
          {"peer", s.peer},
          {"alive", alive},
          {"accepted_batches", s.accepted_batches},
          {"accepted_steps", s.accepted_steps},
          {"joined_version", s.joined_version}};
}

}  // namespace

std::string Hex(const std::string& bytes) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  for (unsigned char c : bytes) {
    out += digits[c >> 4];
    out += digits[c & 15];
  }
  return out;
}

std::string IngestReportJson(const IngestReport& r) {
  const IngestCounters& c = *r.counters;
  nlohmann::json j;
  j["wall_seconds"] = r.wall_seconds;
  j["decoded_steps"] = c.decoded_steps;
  j["policy_version"] = r.policy_version;
  j["agent_steps"] = r.agent_steps;
  j["updates"] = r.updates;
  j["accepted_batches"] = c.accepted_batches;
  j["accepted_steps"] = c.accepted_steps;
  j["trained_steps"] = c.trained_steps;
  j["pending_steps"] = r.pending_steps;
  j["stale_batches"] = c.stale_batches;
  j["stale_steps"] = c.stale_steps;
  j["send_failures"] = c.send_failures;
  j["checkpoint_failures"] = c.checkpoint_failures;
  j["dropped_updates"] = c.dropped_updates;
  j["dropped_update_steps"] = c.dropped_update_steps;
  j["metrics_write_failures"] = r.metrics_write_failures;
  j["sessions_joined"] = c.sessions_joined;
  j["sessions_timed_out"] = c.sessions_timed_out;
  j["repeated_hellos"] = c.repeated_hellos;
  j["curve"] = r.curve;
  j["zap_admitted"] = c.zap_admitted;
  j["zap_refused"] = c.zap_refused;
  j["rejected"] = c.rejected;
  j["peers_tracked"] = r.peers->size();
  j["peers"] = nlohmann::json::array();  // the connections with the most rejected messages
  for (const PeerStats& p : r.peers->Worst(16)) {
    j["peers"].push_back({{"routing_id", Hex(p.routing_id)},
                          {"address", p.address},
                          {"messages", p.messages},
                          {"bytes", p.bytes},
                          {"rejected", p.rejected},
                          {"rate_limited", p.rate_limited}});
  }
  j["workers"] = nlohmann::json::array();
  for (const auto& [id, s] : r.sessions->sessions()) j["workers"].push_back(SessionJson(s, true));
  for (const Session& s : r.sessions->departed()) j["workers"].push_back(SessionJson(s, false));
  return j.dump(1) + "\n";
}

void WriteIngestReport(const std::string& run_dir, const IngestReport& report) {
  try {
    WriteFileAtomically((std::filesystem::path(run_dir) / "ingest.json").string(), IngestReportJson(report));
  } catch (const CheckpointError& e) {
    spdlog::error("{}", e.what());
  }
}

}  // namespace marla
