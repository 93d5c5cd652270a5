#include "learner/validation.h"

#include <algorithm>
#include <exception>
#include <future>
#include <limits>
#include <memory>

#include "env/rng.h"
#include "policies/actor.h"
#include "policies/actor_policy.h"
#include "policies/observation_model.h"
#include "process/checkpoint_file.h"

namespace marla {

Validator::Validator(const EnvSpec& spec, const RuntimeConfig& runtime, uint64_t config_seed)
    : spec_(spec),
      episodes_(runtime.validation_episodes()),
      greedy_(runtime.validation_greedy()),
      seed_(DeriveSeed(config_seed, kValidationStream)) {}

EvalSummary Validator::Run(const ActorWeights& weights) const {
  auto network = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(weights));
  ActorPolicy policy(network, WithObservationModel(spec_), greedy_, seed_, "validation");
  EvalOptions options;
  options.episodes = episodes_;
  options.seed = seed_;
  return Evaluate(spec_, policy, options);
}

BestCheckpoint::BestCheckpoint(const EnvSpec& spec, const RuntimeConfig& runtime, uint64_t config_seed,
                               double best_so_far)
    : validator_(spec, runtime, config_seed), paired_(runtime.validation_paired()), best_risk_(best_so_far) {}

bool BestCheckpoint::Beats(const RunDirectory& run_dir, uint64_t current_updates) {
  last_paired_.reset();
  if (!validator_.enabled() || !paired_ || best_risk_ == std::numeric_limits<double>::infinity()) {
    return last_->bayes_risk.mean < best_risk_;
  }
  if (!best_validation_) {
    // Resumed: best.ckpt's episodes are played again (the same ones: CRN), if best.ckpt is the
    // checkpoint that set the bar. A best.ckpt written after the checkpoint the run resumed
    // from (its updates were trained again) is not, and neither is one that cannot be read:
    // then this checkpoint is compared on the mean, as without validation_paired.
    try {
      const Checkpoint best = ReadCheckpoint(run_dir.best_path());
      if (best.updates() >= current_updates || best.best_bayes_risk() != best_risk_) {
        return last_->bayes_risk.mean < best_risk_;
      }
      best_validation_ = validator_.Run(best.actor());
    } catch (const std::exception&) {
      return last_->bayes_risk.mean < best_risk_;
    }
  }
  last_paired_ = PairedDifference(*last_, *best_validation_);
  return last_paired_->mean + last_paired_->ci95 < 0.0;
}

bool BestCheckpoint::SaveCheckpoints(const ActorWeights& actor, double batch_risk_avg, Checkpoint checkpoint, int keep,
                                     RunDirectory& run_dir, const std::function<void()>& while_validating) {
  double risk = batch_risk_avg;
  if (validator_.enabled()) {
    if (while_validating) {
      std::future<EvalSummary> result = std::async(std::launch::async, [&] { return validator_.Run(actor); });
      while (result.wait_for(kValidationPumpInterval) != std::future_status::ready) while_validating();
      last_ = result.get();  // rethrows the validator's WeightsError
    } else {
      last_ = validator_.Run(actor);
    }
    risk = last_->bayes_risk.mean;
  }
  bool best = validator_.enabled() ? Beats(run_dir, checkpoint.updates()) : risk < best_risk_;
  std::exception_ptr failure;
  if (best) {
    checkpoint.set_best_bayes_risk(risk);
    try {
      run_dir.SaveBest(checkpoint);
      best_risk_ = risk;
      if (paired_ && validator_.enabled()) best_validation_ = last_;
    } catch (const CheckpointError&) {
      failure = std::current_exception();
      best = false;
    }
  }
  checkpoint.set_best_bayes_risk(best_risk_);
  try {
    run_dir.SavePeriodic(checkpoint, keep);
  } catch (const CheckpointError&) {
    if (!failure) failure = std::current_exception();
  }
  if (validator_.enabled()) {
    ValidationRow row;
    row.update = checkpoint.updates();
    row.agent_steps = checkpoint.agent_steps();
    row.wall_seconds = checkpoint.wall_seconds();
    row.bayes_risk = last_->bayes_risk.mean;
    row.bayes_risk_ci95 = last_->bayes_risk.ci95;
    // Per agent, averaged over the agents, as metrics.csv has them.
    double errors = 0, samples = 0;
    for (const AgentSummary& a : last_->agents) {
      errors += a.error_rate.mean;
      samples += a.avg_samples.mean;
    }
    const double agents = std::max<double>(1.0, static_cast<double>(last_->agents.size()));
    row.error_rate = errors / agents;
    row.avg_samples = samples / agents;
    row.best = best;
    run_dir.AppendValidation(row);
  }
  if (failure) std::rethrow_exception(failure);
  return best;
}

double ResumedBestRisk(const Checkpoint& checkpoint, const ExperimentConfig& config) {
  const RuntimeConfig& then = checkpoint.config().runtime();
  const RuntimeConfig& now = config.runtime();
  const bool same_measure = then.validation_episodes() == now.validation_episodes() &&
                            (now.validation_episodes() == 0 || (then.validation_greedy() == now.validation_greedy() &&
                                                                checkpoint.config().seed() == config.seed()));
  if (!checkpoint.has_best_bayes_risk() || !same_measure) return std::numeric_limits<double>::infinity();
  return checkpoint.best_bayes_risk();
}

}  // namespace marla
