// Validation: model selection on held-out episodes. PPO's own batch Bayes risk is measured on a
// few hundred sampled episodes per update, too noisy to tell two policies 1% apart; the
// validator plays runtime.validation_episodes episodes of a fixed set (common random numbers:
// the same episodes for every checkpoint, so the comparison between checkpoints is paired)
// and the trainer keeps the checkpoint that did best there as best.ckpt.
//
// The episodes come from DeriveSeed(config seed, kValidationStream), a stream neither training
// (its rollout streams) nor `marla eval --seed S` / `marla train`'s final comparison (seed
// + 1000) uses, so a checkpoint chosen here is still judged on episodes it was not chosen on.
#ifndef MARLA_LEARNER_VALIDATION_H_
#define MARLA_LEARNER_VALIDATION_H_

#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>

#include "env/env_spec.h"
#include "evaluation/eval_stats.h"
#include "learner/run_directory.h"
#include "marla/config.pb.h"
#include "marla/policy.pb.h"

namespace marla {

inline constexpr uint64_t kValidationStream = 0x7a11d;
inline constexpr std::chrono::milliseconds kValidationPumpInterval{100};

class Validator {
 public:
  // Validation is off (enabled() false) when runtime.validation_episodes is 0.
  Validator(const EnvSpec& spec, const RuntimeConfig& runtime, uint64_t config_seed);
  bool enabled() const { return episodes_ > 0; }
  uint64_t seed() const { return seed_; }
  // Plays the validation episodes with these weights (greedy or sampled as
  // runtime.validation_greedy says). Throws WeightsError if they do not fit the spec.
  EvalSummary Run(const ActorWeights& weights) const;

 private:
  EnvSpec spec_;
  int64_t episodes_;
  bool greedy_;
  uint64_t seed_;
};

// BestCheckpoint: decides, at each periodic checkpoint, whether it becomes best.ckpt: by the
// validator when validation is on (writing the row to validation.csv), else by the moving
// average of the training batches' Bayes risk. With runtime.validation_paired the checkpoint
// must beat best.ckpt on the validation episodes by a paired 95% interval. Shared by the
// in-process trainer and marla-learner so both keep the same best.ckpt.
class BestCheckpoint {
 public:
  // `best_so_far`: the checkpoint's best_bayes_risk on resume, else +infinity.
  BestCheckpoint(const EnvSpec& spec, const RuntimeConfig& runtime, uint64_t config_seed, double best_so_far);
  // Checkpoints the run at this update: plays the validation episodes (when validation is on)
  // to decide whether `checkpoint` is the best so far, writes best.ckpt if so, then the periodic
  // checkpoint, each carrying the bar that best.ckpt really holds, and appends the validation
  // row saying whether best.ckpt changed. So validation.csv, the log and every checkpoint agree
  // with best.ckpt even when a write fails: a failed best.ckpt write leaves the bar as it was.
  // Returns whether best.ckpt was replaced. Throws WeightsError if the actor does not fit the
  // spec (before anything is written) and the first CheckpointError once the rest is recorded.
  // With `while_validating`, the validation runs on a thread of its own and the calling thread
  // calls it every kValidationPumpInterval until the validation is done (marla-learner keeps
  // its workers' connections alive so); without, the calling thread validates.
  bool SaveCheckpoints(const ActorWeights& actor, double batch_risk_avg, Checkpoint checkpoint, int keep,
                       RunDirectory& run_dir, const std::function<void()>& while_validating = {});
  double best_risk() const { return best_risk_; }
  const std::optional<EvalSummary>& last_validation() const { return last_; }
  // With runtime.validation_paired: the last validated checkpoint's cost minus best.ckpt's as
  // it stood before, episode by episode (none for the first validation).
  const std::optional<MeanCi>& last_paired() const { return last_paired_; }
  bool validating() const { return validator_.enabled(); }

 private:
  // Whether the validation just run (last_), of the checkpoint after `current_updates`
  // updates, replaces best.ckpt.
  bool Beats(const RunDirectory& run_dir, uint64_t current_updates);

  Validator validator_;
  bool paired_;
  double best_risk_;
  std::optional<EvalSummary> last_;
  std::optional<MeanCi> last_paired_;
  // best.ckpt's validation episodes, for the paired comparison: kept from its own validation,
  // or played again from best.ckpt after a resume.
  std::optional<EvalSummary> best_validation_;
};

// The bar a resumed run's next checkpoint must beat to become best.ckpt: the checkpoint's
// best_bayes_risk if it was measured as this run measures (the same validation episodes, or
// the batch moving average both times), else +infinity: a validation risk and a batch moving
// average, or two validations on different episodes, are not comparable.
double ResumedBestRisk(const Checkpoint& checkpoint, const ExperimentConfig& config);

}  // namespace marla

#endif  // MARLA_LEARNER_VALIDATION_H_
