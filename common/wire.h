// The wire between marla-learner and marla-worker (messages in proto/marla/wire.proto):
// conversions between TrajectoryBatch and its message, the checks every received message must
// pass before it is used, and the ZeroMQ socket settings both ends share.
//
// Nothing received is trusted: CheckTrajectoryData refuses anything the learner could not train
// on, or that a worker running the granted policy on the spec's simulator could not have
// produced, with a reason (counted by the learner) and a detail that names the field and value,
// so a bad message is counted and dropped, never trained on and never a crash. What it checks:
//  - shapes against the spec, finite values, actions in range and legal;
//  - structure: agent trajectories come K at a time (agents 0 .. K-1, one episode), every step
//    but the last samples a process and the last stops, at most horizon + 1 steps, and each
//    step's legal mask is exactly the one the env writes for that agent at that step;
//  - observations and states: posteriors in [0, 1] summing to 1, message one-hots and flags in
//    {0, 1} with at most one process set, count features in [0, 1]; an agent's block of the
//    critic's state equals its observation, the other blocks are valid observations or zeros;
//  - rewards: after removing the shaping terms (recomputed from the observations), a sampling
//    step pays -c n for n = 1 .. K agents sampling, a last step lies in StepRewardBounds, and
//    every agent of an episode sums to the same Bayes risk, whose terminal part is one of J(w);
//  - log-probabilities: in [kMinLogProb, 0]; with a behaviour actor, equal to what that actor
//    gives the action (within kLogProbTolerance);
//  - episode sums: episodes, samples and Bayes risk recomputed from the steps and compared,
//    wrong declarations within what the terminal costs allow;
//  - the anomaly each step carries for the critic: one process per episode, and (except under
//    NOT_MINE) one that makes the declarations as wrong as the terminal cost says;
//  - size: at most `max_steps` steps (the grant plus the episodes in flight).
// What it cannot check: that the observation values came from real samples (a worker may
// invent a consistent episode); that is what the log-probability check bounds: such data must
// still have been acted on by the granted policy.
#ifndef MARLA_COMMON_WIRE_H_
#define MARLA_COMMON_WIRE_H_

#include <cstdint>
#include <optional>
#include <string>
#include <zmq.hpp>

#include "common/env_spec.h"
#include "common/trajectory.h"
#include "marla/wire.pb.h"

namespace marla {

class ActorNetwork;

inline constexpr uint32_t kProtocolVersion = 2;  // 2: TrajectoryData.anomaly
// Largest frame either side accepts (ZMQ_MAXMSGSIZE); a batch of 100k agent-steps at M = 10 is
// ~30 MB. Bigger frames are dropped by ZeroMQ before they are read.
inline constexpr int64_t kMaxFrameBytes = int64_t{64} << 20;
// Steps in one batch the learner accepts (independent of the frame limit, which is per byte).
inline constexpr int64_t kMaxBatchSteps = 1'000'000;

TrajectoryData ToWire(const TrajectoryBatch& batch, uint64_t sequence);
TrajectoryBatch FromWire(const TrajectoryData& data);  // call CheckTrajectoryData first

// nullopt when `data` is a batch the learner can train on for `spec`; otherwise why not, as
// "field: problem". `current_version` is the learner's policy version (a batch claiming a
// newer one is refused).
// The lowest behaviour log-probability accepted: the chance that a sampled action had
// probability below e^-40 is at most (actions) e^-40 ~ 1e-16 per step, so an honest worker never
// sends one in any run, while the PPO ratio exp(new - old) stays finite in float.
inline constexpr float kMinLogProb = -40.0f;
// Recomputed and reported log-probabilities may differ by this much (float logits; Eigen's
// products round differently for different batch sizes).
inline constexpr double kLogProbTolerance = 1e-3;

// What the learner knows about a batch beyond the spec.
struct BatchContext {
  uint64_t current_version = 0;  // a batch claiming a newer policy version is refused
  double reward_shaping = 0.0;   // ppo.reward_shaping: the workers add these terms
  int64_t max_steps = kMaxBatchSteps;
  // The actor of data.policy_version(): the behaviour log-probabilities are recomputed with it
  // (one forward pass). nullptr: only their range is checked.
  const ActorNetwork* behaviour = nullptr;
};

struct BatchRefusal {
  std::string reason;  // a counter name: invalid_batch, oversized, observation_out_of_range, ...
  std::string detail;  // "field: problem", naming the step and value
};

// nullopt when `data` is a batch the learner can train on; otherwise why not.
std::optional<BatchRefusal> CheckTrajectoryData(const TrajectoryData& data, const EnvSpec& spec,
                                                const BatchContext& context);

// The behaviour log-probabilities of a batch that passed CheckTrajectoryData, recomputed with
// the actor of its policy version (one forward pass): refused as not_behaviour_policy when one
// differs by more than kLogProbTolerance. With `audit_fraction` < 1 only that fraction of the
// steps is recomputed (at least one), drawn from `audit_seed`, which the sender must not know.
// CheckTrajectoryData calls it, on every step, when given the actor.
std::optional<BatchRefusal> CheckBehaviourLogProbs(const TrajectoryData& data, const ActorNetwork& behaviour,
                                                   double audit_fraction = 1.0, uint64_t audit_seed = 0);

// The range of one step's reward before shaping: a sampling step pays between -c K and -c; the
// last step of an agent (it stopped) carries its peers' later sampling costs and the terminal
// cost, so at least -(c (K - 1) horizon + max J + K horizon_penalty) and at most 0. Shaping
// adds at most reward_shaping in either direction.
struct RewardBounds {
  double lowest, highest;
};
RewardBounds StepRewardBounds(const EnvSpec& spec, double reward_shaping);

// The largest frame a TrajectoryData of `steps` steps can take on the wire (used to refuse an
// oversized frame before it is parsed).
int64_t MaxTrajectoryFrameBytes(const EnvSpec& spec, int64_t steps);
// The session id of a serialised WorkerEnvelope, read from its first fields without parsing
// the body; nullopt when the frame does not start as Serialize() writes it.
std::optional<uint64_t> PeekSession(const void* frame, size_t size);

// Socket settings for both ends: bounded linger (termination never hangs on a dead peer),
// bounded frames, bounded queues, ZMTP heartbeats so a frozen peer is noticed.
void ConfigureSocket(zmq::socket_t& socket, int send_hwm, int recv_hwm);

// Serialises an envelope with the protocol version set.
std::string Serialize(LearnerEnvelope envelope);
std::string Serialize(WorkerEnvelope envelope);

}  // namespace marla

#endif  // MARLA_COMMON_WIRE_H_
