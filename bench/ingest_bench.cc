// ingest_bench: how many agent-steps per second one learner can accept, check and decode
// (marla-learner in --ingest-only mode: everything but training), fed over loopback TCP by
// synthetic senders that replay a real M = 10 batch. This says how many worker hosts one
// learner can serve; with CURVE off and on (every byte encrypted and authenticated), so the cost
// of CURVE is a ratio measured in one run, and with the behaviour log-probability check on and
// off (the learner recomputes every batch's log-probabilities with the granted actor), so the
// cost of that check is one too. Senders answer grants, as workers do.
// Usage: ingest_bench [seconds per run, default 5]
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <future>
#include <nlohmann/json.hpp>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "env/config.h"
#include "learner/learner_server.h"
#include "learner/ppo_learner.h"
#include "policies/actor.h"
#include "policies/observation_model.h"
#include "rollout_worker/collector.h"
#include "wire/curve.h"
#include "wire/wire.h"

namespace {

using namespace marla;
using Clock = std::chrono::steady_clock;

std::string Varint(uint64_t v) {
  std::string out;
  while (v >= 0x80) {
    out += static_cast<char>((v & 0x7f) | 0x80);
    v >>= 7;
  }
  out += static_cast<char>(v);
  return out;
}

// A real batch, played by the learner's own untrained actor (the default actor; the same seed
// gives the learner the same weights, so the batch passes the log-probability check), serialised
// without its sequence number: senders append "sequence = n" (protobuf: the last value of a
// field wins), so each message is a memcpy and the senders cost little of the shared CPU.
std::string BatchWithoutSequence(const ExperimentConfig& config, const EnvSpec& spec, int64_t steps,
                                 int64_t* steps_out) {
  PpoLearner learner(spec, ValidatedPpoConfig(config.ppo()), config.seed());
  auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor()));
  RolloutCollector collector(WithObservationModel(spec), 64, 1);
  TrajectoryData data = ToWire(collector.Collect(actor, steps), 0);
  data.clear_sequence();
  *steps_out = data.action_size();
  return data.SerializeAsString();
}

double ProcessCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

uint64_t Accepted(const std::filesystem::path& run_dir) {
  std::ifstream in(run_dir / "ingest.json");
  try {
    return nlohmann::json::parse(in).value("decoded_steps", uint64_t{0});
  } catch (const std::exception&) {
    return 0;
  }
}

struct Keys {
  std::string server_public, server_secret, client_public, client_secret;
};

Keys MakeKeys() {
  char pub[41], sec[41];
  Keys k;
  zmq_curve_keypair(pub, sec);
  k.server_public = pub;
  k.server_secret = sec;
  zmq_curve_keypair(pub, sec);
  k.client_public = pub;
  k.client_secret = sec;
  return k;
}

void Sender(const std::string& endpoint, const std::string& body, std::atomic<bool>& stop, const Keys* keys) {
  zmq::context_t context(1);
  zmq::socket_t socket(context, zmq::socket_type::dealer);
  ConfigureSocket(socket, 16, 16);
  if (keys) MakeCurveClient(socket, keys->client_secret, keys->server_public);
  socket.connect(endpoint);
  WorkerEnvelope hello;
  hello.mutable_hello()->set_worker_name("synthetic");
  socket.send(zmq::buffer(Serialize(hello)), zmq::send_flags::none);
  zmq::message_t reply;
  LearnerEnvelope answer;
  if (!socket.recv(reply) || !answer.ParseFromArray(reply.data(), static_cast<int>(reply.size())) ||
      !answer.has_assignment()) {
    std::fprintf(stderr, "ingest_bench: no assignment\n");
    return;
  }
  WorkerEnvelope header;
  header.set_protocol_version(kProtocolVersion);
  header.set_session(answer.assignment().session());
  const std::string prefix = header.SerializeAsString();
  for (uint64_t sequence = 1; !stop.load(); ++sequence) {
    // One batch per grant, as a worker: wait (bounded, so `stop` is seen) for the next one.
    bool granted = false;
    while (!granted && !stop.load()) {
      zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
      zmq::poll(&item, 1, std::chrono::milliseconds(100));
      zmq::message_t message;
      LearnerEnvelope envelope;
      while (socket.recv(message, zmq::recv_flags::dontwait)) {
        granted |= envelope.ParseFromArray(message.data(), static_cast<int>(message.size())) && envelope.has_grant();
      }
    }
    if (!granted) break;
    const std::string suffix = std::string(1, '\x08') + Varint(sequence);  // field 1, varint
    const std::string length = Varint(body.size() + suffix.size());
    zmq::message_t message(prefix.size() + 1 + length.size() + body.size() + suffix.size());
    char* p = static_cast<char*>(message.data());
    auto put = [&](const std::string& s) { p = std::copy(s.begin(), s.end(), p); };
    put(prefix);
    *p++ = static_cast<char>((11 << 3) | 2);  // WorkerEnvelope.trajectories, length-delimited
    put(length);
    put(body);
    put(suffix);
    socket.send(message, zmq::send_flags::none);
  }
}

}  // namespace

int main(int argc, char** argv) {
  const double seconds = argc > 1 ? std::atof(argv[1]) : 5.0;
  ExperimentConfig config = ParseExperimentConfig("name: \"ingest-bench\" env { }", "<bench>");
  const EnvSpec spec = MakeEnvSpec(config.env());
  int64_t steps = 0;
  const std::string body = BatchWithoutSequence(config, spec, 4000, &steps);
  std::printf(
      "ingest_bench: M = %d, K = %d, %s actor, %lld agent-steps per batch, %.1f bytes per agent-step, %u cores\n",
      spec.num_processes, spec.num_agents, ActorKind_Name(ValidatedPpoConfig(config.ppo()).actor()).c_str(),
      static_cast<long long>(steps), static_cast<double>(body.size()) / steps, std::thread::hardware_concurrency());
  const Keys keys = MakeKeys();
  double plain_rate[3] = {0, 0, 0}, unchecked_rate[3] = {0, 0, 0};
  struct Setting {
    bool curve, verify;
    double audit;  // runtime.log_prob_audit_fraction
  };
  for (const Setting setting :
       {Setting{false, false, 1.0}, Setting{false, true, 1.0}, Setting{false, true, 0.1}, Setting{true, true, 1.0}}) {
    const bool curve = setting.curve;
    config.mutable_runtime()->set_log_prob_audit_fraction(setting.audit);
    for (int senders : {1, 2}) {
      const auto run_dir = std::filesystem::temp_directory_path() / ("marla-ingest-bench-" + std::to_string(getpid()));
      std::filesystem::remove_all(run_dir);
      std::atomic<bool> stop_learner{false}, stop_senders{false};
      std::promise<std::string> bound;
      LearnerOptions options;
      options.bind = "tcp://127.0.0.1:0";
      options.run_dir = run_dir.string();
      options.ingest_only = true;
      options.verify_behaviour = setting.verify;
      options.stop = &stop_learner;
      if (curve) {
        options.curve_secret = keys.server_secret;
        options.allowed_keys = {keys.client_public};
      }
      options.on_bound = [&](const std::string& endpoint) { bound.set_value(endpoint); };
      std::thread learner([&] { RunLearner(config, options); });
      const std::string endpoint = bound.get_future().get();
      std::vector<std::thread> threads;
      for (int i = 0; i < senders; ++i) {
        threads.emplace_back(Sender, endpoint, std::cref(body), std::ref(stop_senders), curve ? &keys : nullptr);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // warm up; counters are written every second
      const uint64_t a = Accepted(run_dir);
      const auto t0 = Clock::now();
      const double cpu0 = ProcessCpuSeconds();
      std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
      const uint64_t b = Accepted(run_dir);
      const double cpu = ProcessCpuSeconds() - cpu0;
      const double dt = std::chrono::duration<double>(Clock::now() - t0).count();
      stop_senders = true;
      for (auto& t : threads) t.join();
      stop_learner = true;
      learner.join();
      const double rate = (b - a) / dt;
      if (!curve && !setting.verify) unchecked_rate[senders] = rate;
      if (!curve && setting.verify && setting.audit == 1.0) plain_rate[senders] = rate;
      // CPU of the whole process (senders, learner and both ends' ZeroMQ I/O threads) per
      // batch: what a message costs to send, encrypt, decrypt, check and decode.
      const double messages = static_cast<double>(b - a) / static_cast<double>(steps);
      std::printf(
          "CURVE %s, log-prob check %s (audit %.1f), senders %d: %.2f M agent-steps/s accepted and decoded (%.0f "
          "MB/s), "
          "%.0f us CPU per message (both ends; %.2f cores busy)%s%s\n",
          curve ? "on " : "off", setting.verify ? "on " : "off", setting.audit, senders, rate / 1e6,
          rate * static_cast<double>(body.size()) / steps / 1e6, messages > 0 ? 1e6 * cpu / messages : 0.0, cpu / dt,
          curve && plain_rate[senders] > 0
              ? (", " + std::to_string(rate / plain_rate[senders]).substr(0, 4) + " of plaintext").c_str()
              : "",
          !curve && setting.verify && unchecked_rate[senders] > 0
              ? (", " + std::to_string(rate / unchecked_rate[senders]).substr(0, 4) + " of unchecked").c_str()
              : "");
      std::filesystem::remove_all(run_dir);
    }
  }
  return 0;
}
