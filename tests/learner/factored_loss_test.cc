// The factored PPO loss (learner/ppo_loss.h, learner/action_logits.h): under LEARNED_SYMBOLS the
// equivariant actor's symbol and base action are trained apart, and that must be the joint loss.
#include <gtest/gtest.h>

#include <memory>
#include <stdexcept>

#include "learner/ppo_batch.h"
#include "learner/ppo_learner.h"
#include "learner/ppo_loss.h"
#include "policies/actor.h"
#include "policies/observation_model.h"
#include "rollout_worker/collector.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

TEST(FactoredPpoLossTest, EqualsTheJointLossInValueAndGradient) {
  torch::manual_seed(5);
  const int64_t n = 600, a = 12, s = 32;
  const auto base = (torch::randn({n, a}) * 2).requires_grad_();
  const auto symbols = (torch::randn({n, s}) * 2).requires_grad_();
  const auto legal = torch::rand({n, a}) > 0.3;
  legal.select(1, a - 1).fill_(true);  // a stop is always legal
  const auto base_action = torch::multinomial(legal.to(torch::kFloat32), 1).squeeze(1);
  const auto symbol = torch::randint(s, {n}, torch::kInt64);
  const auto actions = symbol * a + base_action;
  const ActionLogits now{base, symbols};
  const ActionLogits before{base.detach() + torch::randn({n, a}) * 0.3, symbols.detach() + torch::randn({n, s}) * 0.3};
  const auto joint_legal = legal.repeat({1, s});
  const OldPolicy old_joint = OldPolicy::FromMaskedLogits(MaskLogits(before.Joint(), joint_legal));
  const OldPolicy old_factored = OldPolicy::FromLogits(before, legal);
  ASSERT_TRUE(old_factored.factored());
  // Behaviour log-probabilities near the old policy's, so ratios land on both sides of the clip.
  const auto behaviour = old_joint.log_prob.gather(1, actions.unsqueeze(1)).squeeze(1) + torch::randn({n}) * 0.2;
  const auto adv = torch::randn({n});
  const PpoLossTerms joint = ComputePpoLoss(now.Joint(), joint_legal, old_joint, actions, behaviour, adv, 0.2);
  const PpoLossTerms factored = ComputePpoLoss(now, legal, old_factored, actions, behaviour, adv, 0.2);
  EXPECT_NEAR(factored.surrogate.item<double>(), joint.surrogate.item<double>(), 1e-5);
  EXPECT_NEAR(factored.kl.item<double>(), joint.kl.item<double>(), 1e-5);
  EXPECT_NEAR(factored.entropy.item<double>(), joint.entropy.item<double>(), 1e-5);
  EXPECT_DOUBLE_EQ(factored.clip_fraction.item<double>(), joint.clip_fraction.item<double>());
  EXPECT_GT(joint.clip_fraction.item<double>(), 0.05);
  EXPECT_GT(joint.kl.item<double>(), 1e-3);
  const auto loss = [](const PpoLossTerms& t) { return t.surrogate + 0.7 * t.kl - 0.3 * t.entropy; };
  const auto want = torch::autograd::grad({loss(joint)}, {base, symbols});
  const auto got = torch::autograd::grad({loss(factored)}, {base, symbols});
  EXPECT_LE((got[0] - want[0]).abs().max().item<double>(), 1e-5);
  EXPECT_LE((got[1] - want[1]).abs().max().item<double>(), 1e-5);
  EXPECT_GT(want[1].abs().max().item<double>(), 1e-3) << "the symbols' logits got no gradient";
  EXPECT_EQ(got[0].masked_select(legal.logical_not()).abs().max().item<float>(), 0.0f);
}

// A batch whose mask lets a symbol go with other base actions than symbol 0 does is not what a
// VecEnv writes, and the factored loss would read only symbol 0's: it is refused, naming the
// step and the symbol. The batch as collected trains.
TEST(FactoredPpoLossTest, ABatchWhoseSymbolsHaveOtherLegalActionsIsRefused) {
  const EnvSpec spec = SpecFromText("num_processes: 4 declaration: LEARNED messages: LEARNED_SYMBOLS symbol_bits: 3");
  PpoConfig ppo;
  ppo.set_batch_steps(500);
  ppo.set_epochs(2);
  ppo.set_minibatch(128);
  PpoLearner learner(spec, ValidatedPpoConfig(ppo), 4);
  auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor()));
  RolloutCollector collector(WithObservationModel(spec), 8, 9);
  TrajectoryBatch batch = collector.Collect(actor, 500);
  EXPECT_NO_THROW(CheckBatchFitsScenario(spec, true, batch));
  const int a = spec.base_actions();
  TrajectoryBatch forged = batch;
  const int64_t step = 3;
  forged.legal[step * spec.num_actions() + 5 * a + 1] ^= 1;  // symbol 5, base action 1
  try {
    CheckBatchFitsScenario(spec, true, forged);
    FAIL() << "a mask that differs by symbol was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("step 3's legal actions with symbol 5"), std::string::npos) << e.what();
  }
  EXPECT_THROW(learner.Update(forged, 0), std::invalid_argument);
  const UpdateStats stats = learner.Update(batch, 0);
  EXPECT_TRUE(std::isfinite(stats.kl));
  EXPECT_GT(stats.kl, 1e-6);  // the second epoch's minibatches see the first's steps
}

}  // namespace
}  // namespace marla
