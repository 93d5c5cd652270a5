#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <numeric>
#include <random>

#include "comparison/make_policy.h"
#include "env/config.h"
#include "learner/demonstrations.h"
#include "learner/ppo_learner.h"
#include "learner/ppo_loss.h"
#include "learner/ppo_math.h"
#include "learner/warm_start.h"
#include "policies/actor.h"
#include "policies/actor_policy.h"
#include "policies/classical_policies.h"
#include "policies/observation_model.h"
#include "process/checkpoint_file.h"
#include "rollout_worker/collector.h"
#include "tests/test_util.h"

namespace marla {
namespace {

using marla::testing::SpecFromText;

TEST(GaeTest, MatchesAHandComputedExample) {
  // Two trajectories, gamma 0.9, lambda 0.8 (gamma * lambda = 0.72):
  //   t2: delta = 3 - 0.3 = 2.7;                 A = 2.7
  //   t1: delta = 2 + 0.9*0.3 - 0.4 = 1.87;      A = 1.87 + 0.72*2.7 = 3.814
  //   t0: delta = 1 + 0.9*0.4 - 0.5 = 0.86;      A = 0.86 + 0.72*3.814 = 3.60608
  //   t4: delta = 5 - 0.1 = 4.9;                 A = 4.9
  //   t3: delta = 4 + 0.9*0.1 - 0.2 = 3.89;      A = 3.89 + 0.72*4.9 = 7.418
  const std::vector<float> reward{1, 2, 3, 4, 5}, value{0.5f, 0.4f, 0.3f, 0.2f, 0.1f};
  const std::vector<uint8_t> last{0, 0, 1, 0, 1};
  std::vector<float> adv, ret;
  ComputeGae(reward, value, last, 0.9, 0.8, adv, ret);
  const std::vector<float> expected_adv{3.60608f, 3.814f, 2.7f, 7.418f, 4.9f};
  for (int i = 0; i < 5; ++i) {
    EXPECT_NEAR(adv[i], expected_adv[i], 1e-5) << i;
    EXPECT_NEAR(ret[i], expected_adv[i] + value[i], 1e-5) << i;
  }
  EXPECT_THROW(ComputeGae(reward, value, std::vector<uint8_t>{0, 0, 1, 0, 0}, 0.9, 0.8, adv, ret),
               std::invalid_argument);
}

TEST(PpoLossTest, MatchesHandComputedNumbers) {
  // Step 1: new p = [0.5, 0.5], behaviour p(a=0) = 0.25 -> ratio 2, A = +1 -> clipped 1.2.
  //         old p = [0.25, 0.75]: KL = 0.25 ln(0.5) + 0.75 ln(1.5) = 0.130812.
  // Step 2: new = old p = [0.75, 0.25], a = 0, ratio 1, A = -2 -> -2; KL 0.
  // Surrogate = -mean(1.2, -2) = 0.4; KL = 0.065406; entropy = mean(ln 2, 0.562335) = 0.627741.
  const auto logits = torch::tensor({{0.0f, 0.0f}, {std::log(3.0f), 0.0f}});
  const auto old_logits = torch::tensor({{std::log(0.25f), std::log(0.75f)}, {std::log(3.0f), 0.0f}});
  const auto actions = torch::tensor({0, 0}, torch::kInt64);
  const auto behaviour = torch::tensor({std::log(0.25f), std::log(0.75f)});
  const auto adv = torch::tensor({1.0f, -2.0f});
  const auto legal = torch::ones({2, 2}, torch::kBool);
  const OldPolicy old = OldPolicy::FromMaskedLogits(old_logits);
  const PpoLossTerms t = ComputePpoLoss(logits, legal, old, actions, behaviour, adv, 0.2);
  EXPECT_NEAR(t.surrogate.item<float>(), 0.4f, 1e-5);
  EXPECT_NEAR(t.kl.item<float>(), 0.065406f, 1e-5);
  EXPECT_NEAR(t.entropy.item<float>(), 0.627741f, 1e-5);
  // Negative advantage with a large ratio is not clipped (the pessimistic bound).
  EXPECT_NEAR(t.clip_fraction.item<float>(), 0.5f, 1e-6);  // step 1's ratio 2
  const auto first = torch::tensor({0}, torch::kInt64);
  const PpoLossTerms neg =
      ComputePpoLoss(logits.slice(0, 0, 1), legal.slice(0, 0, 1), old.Rows(first), actions.slice(0, 0, 1),
                     behaviour.slice(0, 0, 1), torch::tensor({-1.0f}), 0.2);
  EXPECT_NEAR(neg.surrogate.item<float>(), 2.0f, 1e-5);
}

// The loss as separate LibTorch expressions, what ComputePpoLoss fuses.
std::vector<torch::Tensor> PlainPpoLoss(const torch::Tensor& logits, const torch::Tensor& legal,
                                        const torch::Tensor& old_logits, const torch::Tensor& actions,
                                        const torch::Tensor& behaviour, const torch::Tensor& adv, double clip) {
  const auto log_p = torch::log_softmax(MaskLogits(logits, legal), -1);
  const auto old_log_p = torch::log_softmax(MaskLogits(old_logits, legal), -1);
  const auto ratio = torch::exp(log_p.gather(1, actions.unsqueeze(1)).squeeze(1) - behaviour);
  const auto surrogate = -torch::min(ratio * adv, torch::clamp(ratio, 1.0 - clip, 1.0 + clip) * adv).mean();
  const auto kl = (torch::exp(old_log_p) * (old_log_p - log_p)).sum(-1).mean();
  const auto entropy = -(torch::exp(log_p) * log_p).sum(-1).mean();
  return {surrogate, kl, entropy};
}

TEST(PpoLossTest, FusedLossMatchesThePlainExpressionsInValueAndGradient) {
  torch::manual_seed(31);
  const int64_t n = 700, a = 20;
  const auto logits = (torch::randn({n, a}) * 2).requires_grad_();
  const auto legal = torch::rand({n, a}) > 0.2;
  const auto actions = torch::multinomial(legal.to(torch::kFloat32) + 1e-9, 1).squeeze(1);  // a legal action
  const auto old_logits = (logits.detach() + torch::randn({n, a}) * 0.3);
  // Behaviour log-probabilities near the old policy's, so ratios land on both sides of the clip.
  const auto behaviour =
      torch::log_softmax(MaskLogits(old_logits, legal), -1).gather(1, actions.unsqueeze(1)).squeeze(1) +
      torch::randn({n}) * 0.2;
  const auto adv = torch::randn({n});
  const double clip = 0.2;
  const std::vector<double> weights = {1.0, 0.7, -0.3};  // surrogate + 0.7 kl - 0.3 entropy
  const auto plain = PlainPpoLoss(logits, legal, old_logits, actions, behaviour, adv, clip);
  const auto want =
      torch::autograd::grad({plain[0] * weights[0] + plain[1] * weights[1] + plain[2] * weights[2]}, {logits})[0];
  const PpoLossTerms t = ComputePpoLoss(logits, legal, OldPolicy::FromMaskedLogits(MaskLogits(old_logits, legal)),
                                        actions, behaviour, adv, clip);
  EXPECT_NEAR(t.surrogate.item<double>(), plain[0].item<double>(), 1e-6);
  EXPECT_NEAR(t.kl.item<double>(), plain[1].item<double>(), 1e-6);
  EXPECT_NEAR(t.entropy.item<double>(), plain[2].item<double>(), 1e-5);
  const double clipped = t.clip_fraction.item<double>();
  EXPECT_GT(clipped, 0.05);
  EXPECT_LT(clipped, 0.95);
  const auto got =
      torch::autograd::grad({t.surrogate * weights[0] + t.kl * weights[1] + t.entropy * weights[2]}, {logits})[0];
  EXPECT_LE((got - want).abs().max().item<double>(), 1e-6);
  EXPECT_EQ(got.masked_select(legal.logical_not()).abs().max().item<float>(), 0.0f) << "illegal logits got a gradient";
}

TEST(PpoLossTest, MaskingGivesIllegalActionsNoProbability) {
  const auto logits = torch::tensor({{5.0f, 1.0f, 9.0f}});
  const auto legal = torch::tensor({{1, 1, 0}}, torch::kUInt8).to(torch::kBool);
  const auto p = torch::softmax(MaskLogits(logits, legal), -1);
  EXPECT_EQ(p[0][2].item<float>(), 0.0f);
  EXPECT_NEAR(p[0][0].item<float>() + p[0][1].item<float>(), 1.0f, 1e-6);
}

TEST(KlCoeffTest, AdaptsInTheRightDirection) {
  PpoConfig ppo = ValidatedPpoConfig(PpoConfig());  // PPO paper rule: band 1.5, x2, x0.5
  EXPECT_DOUBLE_EQ(AdaptKlCoeff(0.2, 0.05, ppo), 0.4);
  EXPECT_DOUBLE_EQ(AdaptKlCoeff(0.2, 0.001, ppo), 0.1);
  EXPECT_DOUBLE_EQ(AdaptKlCoeff(0.2, 0.01, ppo), 0.2);
  ppo.set_kl_band(2.0);  // RLlib's rule
  ppo.set_kl_increase(1.5);
  EXPECT_DOUBLE_EQ(AdaptKlCoeff(0.2, 0.019, ppo), 0.2);
  EXPECT_NEAR(AdaptKlCoeff(0.2, 0.021, ppo), 0.3, 1e-12);
}

TEST(LrScheduleTest, IsPiecewiseConstant) {
  PpoConfig ppo;
  auto* a = ppo.add_lr_schedule();
  a->set_agent_steps(100);
  a->set_lr(1e-4);
  auto* b = ppo.add_lr_schedule();
  b->set_agent_steps(200);
  b->set_lr(1e-5);
  EXPECT_DOUBLE_EQ(ScheduledLr(ppo, 0), 1e-3);
  EXPECT_DOUBLE_EQ(ScheduledLr(ppo, 150), 1e-4);
  EXPECT_DOUBLE_EQ(ScheduledLr(ppo, 5000), 1e-5);
  b->set_agent_steps(50);
  EXPECT_THROW(ValidatedPpoConfig(ppo), ConfigError);
}

// Without a schedule: lr until lr_decay_from of the budget, then linearly to lr_final_fraction
// of it at the budget, which --steps sets (WithStepBudget).
TEST(LrScheduleTest, DecaysLinearlyOverTheLastPartOfTheBudget) {
  PpoConfig ppo = WithStepBudget(PpoConfig(), 1000);
  EXPECT_EQ(ppo.total_agent_steps(), 1000u);
  EXPECT_EQ(WithStepBudget(PpoConfig(), std::nullopt).total_agent_steps(), PpoConfig().total_agent_steps());
  EXPECT_DOUBLE_EQ(ScheduledLr(ppo, 0), 1e-3);
  EXPECT_DOUBLE_EQ(ScheduledLr(ppo, 200), 1e-3);  // the decay starts at a fifth of the budget
  EXPECT_NEAR(ScheduledLr(ppo, 600), 0.55e-3, 1e-12);
  EXPECT_NEAR(ScheduledLr(ppo, 1000), 1e-4, 1e-12);
  EXPECT_NEAR(ScheduledLr(ppo, 5000), 1e-4, 1e-12);
  ppo.set_lr_decay_from(1.0);
  EXPECT_DOUBLE_EQ(ScheduledLr(ppo, 1000), 1e-3);
  ppo.set_lr_decay_from(0.0);
  ppo.set_lr_final_fraction(0.5);
  EXPECT_NEAR(ScheduledLr(ppo, 500), 0.75e-3, 1e-12);
  ppo.add_lr_schedule()->set_lr(2e-4);  // a schedule overrides the decay
  EXPECT_DOUBLE_EQ(ScheduledLr(ppo, 1000), 2e-4);
  ppo.clear_lr_schedule();
  ppo.set_lr_final_fraction(0.0);
  EXPECT_THROW(ValidatedPpoConfig(ppo), ConfigError);
  ppo.set_lr_final_fraction(0.1);
  ppo.set_lr_decay_from(1.5);
  EXPECT_THROW(ValidatedPpoConfig(ppo), ConfigError);
}

TEST(ActorTest, EigenAndLibTorchGiveTheSameLogits) {
  for (const ActorKind kind : {MLP, PERMUTATION_EQUIVARIANT})
    for (const char* env :
         {"num_processes: 10", "num_processes: 7 num_agents: 3 declaration: LEARNED", "num_processes: 5 messages: NONE",
          "num_processes: 7 num_agents: 3 peer_sample_counts: true",
          "num_processes: 6 declaration: LEARNED peer_sample_counts: true",
          "num_processes: 6 num_agents: 3 peer_evidence: true",
          "num_processes: 5 declaration: LEARNED peer_evidence: true peer_sample_counts: true",
          "num_processes: 6 num_agents: 3 declaration: LEARNED messages: QUANTIZED_EVIDENCE evidence_bits: 2",
          "num_processes: 6 num_agents: 3 messages: LEARNED_SYMBOLS symbol_bits: 2",
          "num_processes: 5 declaration: LEARNED messages: LEARNED_SYMBOLS symbol_bits: 3",
          "num_processes: 4 num_agents: 3 messages: LEARNED_SYMBOLS symbol_bits: 4",
          "num_processes: 4 num_agents: 3 messages: LEARNED_SYMBOLS symbol_bits: 4 peer_sample_counts: true",
          "num_processes: 4 num_agents: 3 messages: LEARNED_SYMBOLS symbol_bits: 4 own_last_sample: true",
          "num_processes: 5 num_agents: 3 peer_evidence: true own_last_sample: true",
          "num_processes: 5 num_agents: 3 messages: LEARNED_SYMBOLS symbol_bits: 3 symbols_after_sample: true "
          "pooled_code_view: true",
          "num_processes: 6 declaration: LEARNED messages: LEARNED_SYMBOLS symbol_bits: 4 peer_sample_counts: true "
          "own_last_sample: true symbols_after_sample: true pooled_code_view: true"}) {
      SCOPED_TRACE(std::string(env) + " " + ActorKind_Name(kind));
      const EnvSpec spec = SpecFromText(env);
      PpoConfig config;
      config.set_actor(kind);
      config.add_actor_hidden(64);
      config.add_actor_hidden(32);
      config.set_orthogonal_init(false);  // LibTorch's default init: larger weights, a harder test
      PpoLearner learner(spec, ValidatedPpoConfig(config), 5);
      const ActorNetwork eigen = ActorNetwork::FromProto(learner.ExportActor());
      std::mt19937 rng(3);
      std::normal_distribution<float> normal(0.0f, 2.0f);
      const int batch = 257;
      std::vector<float> obs(static_cast<size_t>(batch) * spec.observation_size());
      for (float& x : obs) x = normal(rng);
      const std::vector<float> torch_logits = learner.ActorLogits(obs, batch);
      ActorNetwork::RowMatrix logits;
      eigen.Logits(obs.data(), batch, logits);
      ASSERT_EQ(static_cast<size_t>(logits.size()), torch_logits.size());
      for (size_t i = 0; i < torch_logits.size(); ++i) ASSERT_NEAR(logits.data()[i], torch_logits[i], 1e-5) << i;
    }
}

TEST(ActorTest, UntrainedActorStopsWithTheConfiguredProbability) {
  for (const ActorKind kind : {MLP, PERMUTATION_EQUIVARIANT})
    for (const char* env : {"num_processes: 10", "num_processes: 6 declaration: LEARNED"}) {
      const EnvSpec spec = SpecFromText(env);
      PpoConfig ppo;
      ppo.set_actor(kind);
      ppo.set_initial_stop_probability(0.02);
      PpoLearner learner(spec, ValidatedPpoConfig(ppo), 5);
      const int batch = 64;
      std::vector<float> obs(static_cast<size_t>(batch) * spec.observation_size(), 1.0f / spec.num_processes);
      const std::vector<float> logits = learner.ActorLogits(obs, batch);
      const int a = spec.num_actions(), m = spec.num_processes;
      double sum = 0, stop = 0;
      for (int i = 0; i < a; ++i) {
        sum += std::exp(logits[i]);
        if (i >= m) stop += std::exp(logits[i]);
      }
      EXPECT_NEAR(stop / sum, 0.02, 0.005) << env;
    }
}

// The default (0) stops as the authors' uniform start over M samples + one stop, whatever the
// declaration rule; a negative value is uniform over all actions (half of them stops under
// LEARNED).
TEST(ActorTest, UntrainedActorStopsLikeOneActionByDefault) {
  for (const ActorKind kind : {MLP, PERMUTATION_EQUIVARIANT})
    for (const char* env : {"num_processes: 10", "num_processes: 6 declaration: LEARNED"})
      for (const double setting : {0.0, -1.0}) {
        SCOPED_TRACE(std::string(env) + " initial_stop_probability " + std::to_string(setting));
        const EnvSpec spec = SpecFromText(env);
        PpoConfig ppo;
        ppo.set_actor(kind);
        ppo.set_initial_stop_probability(setting);
        PpoLearner learner(spec, ValidatedPpoConfig(ppo), 5);
        std::vector<float> obs(static_cast<size_t>(spec.observation_size()), 1.0f / spec.num_processes);
        const std::vector<float> logits = learner.ActorLogits(obs, 1);
        const int a = spec.num_actions(), m = spec.num_processes;
        double sum = 0, stop = 0;
        for (int i = 0; i < a; ++i) {
          sum += std::exp(logits[i]);
          if (i >= m) stop += std::exp(logits[i]);
        }
        const double expected = setting == 0 ? 1.0 / (m + 1) : static_cast<double>(a - m) / a;
        EXPECT_NEAR(stop / sum, expected, 0.01);  // the untrained output layer's logits are ~0.01
      }
}

// Relabelling the processes (posterior, message and count slots alike) relabels the sampling
// and declaration logits the same way and leaves the stop logit alone.
TEST(ActorTest, TheEquivariantActorCommutesWithRelabellingTheProcesses) {
  for (const char* env : {"num_processes: 6", "num_processes: 6 num_agents: 3 declaration: LEARNED",
                          "num_processes: 6 num_agents: 3 peer_sample_counts: true"}) {
    SCOPED_TRACE(env);
    const EnvSpec spec = SpecFromText(env);
    PpoConfig config;
    config.set_actor(PERMUTATION_EQUIVARIANT);
    config.set_orthogonal_init(false);
    PpoLearner learner(spec, ValidatedPpoConfig(config), 9);
    const ActorNetwork net = ActorNetwork::FromProto(learner.ExportActor());
    ASSERT_TRUE(net.equivariant());
    const int m = spec.num_processes, o = spec.observation_size(), a = spec.num_actions();
    const int w = spec.observation_width_per_peer(), peers = (o - m) / w;
    const bool counts = spec.peer_sample_counts;
    std::mt19937 rng(4);
    std::uniform_real_distribution<float> unit(0.0f, 1.0f);
    std::vector<int> perm(m);
    std::iota(perm.begin(), perm.end(), 0);
    for (int trial = 0; trial < 20; ++trial) {
      std::vector<float> obs(o, 0.0f), moved(o, 0.0f);
      float sum = 0;
      for (int i = 0; i < m; ++i) sum += obs[i] = unit(rng) * unit(rng);
      for (int i = 0; i < m; ++i) obs[i] /= sum;
      for (int j = 0; j < peers; ++j) {
        obs[m + j * w + static_cast<int>(unit(rng) * m) % m] = 1.0f;
        obs[m + j * w + m] = unit(rng) < 0.3f ? 1.0f : 0.0f;
        if (counts) {
          for (int i = 0; i < m; ++i) obs[m + j * w + m + 1 + i] = unit(rng);
        }
      }
      std::shuffle(perm.begin(), perm.end(), rng);  // process i moves to slot perm[i]
      for (int i = 0; i < m; ++i) {
        moved[perm[i]] = obs[i];
        for (int j = 0; j < peers; ++j) {
          moved[m + j * w + perm[i]] = obs[m + j * w + i];
          if (counts) moved[m + j * w + m + 1 + perm[i]] = obs[m + j * w + m + 1 + i];
        }
      }
      for (int j = 0; j < peers; ++j) moved[m + j * w + m] = obs[m + j * w + m];
      ActorNetwork::RowMatrix before, after;
      net.Logits(obs.data(), 1, before);
      net.Logits(moved.data(), 1, after);
      for (int i = 0; i < m; ++i) {
        EXPECT_NEAR(after(0, perm[i]), before(0, i), 1e-5);
        if (a == 2 * m) {
          EXPECT_NEAR(after(0, m + perm[i]), before(0, m + i), 1e-5);
        }
      }
      if (a == m + 1) {
        EXPECT_NEAR(after(0, m), before(0, m), 1e-5);
      }
      // And the logits do depend on the input: a different count or posterior moves them.
      if (counts) {
        std::vector<float> recounted = obs;
        recounted[m + m + 1] += 0.5f;  // peer 0 sampled process 0 more often
        ActorNetwork::RowMatrix other;
        net.Logits(recounted.data(), 1, other);
        EXPECT_GT(std::abs(other(0, 0) - before(0, 0)), 1e-6);
      }
      std::swap(obs[0], obs[1]);
      if (std::abs(obs[0] - obs[1]) > 0.05f) {
        ActorNetwork::RowMatrix swapped;
        net.Logits(obs.data(), 1, swapped);
        EXPECT_GT(std::abs(swapped(0, 0) - before(0, 0)), 1e-6);
      }
    }
  }
}

// An actor trained before env.peer_evidence was the default does not fit the default scenario;
// the error says which setting plays it.
TEST(ActorTest, AnActorWithoutPeerEvidenceIsRefusedWithTheSettingThatPlaysIt) {
  const EnvSpec without = SpecFromText("num_processes: 4 peer_evidence: false");
  const EnvSpec with = SpecFromText("num_processes: 4");
  ASSERT_TRUE(with.has_peer_evidence());
  PpoLearner learner(without, ValidatedPpoConfig(PpoConfig()), 1);
  const ActorNetwork actor = ActorNetwork::FromProto(learner.ExportActor());
  EXPECT_NO_THROW(CheckActorFitsSpec(actor, without));
  try {
    CheckActorFitsSpec(actor, with);
    ADD_FAILURE() << "an actor without peer evidence fitted a scenario with it";
  } catch (const WeightsError& e) {
    EXPECT_NE(std::string(e.what()).find("set env { peer_evidence: false }"), std::string::npos) << e.what();
  }
}

TEST(ActorTest, BadEquivariantWeightsAreRefused) {
  const EnvSpec spec = SpecFromText("num_processes: 4");
  PpoConfig config;
  config.set_actor(PERMUTATION_EQUIVARIANT);
  PpoLearner learner(spec, ValidatedPpoConfig(config), 1);
  const ActorWeights good = learner.ExportActor();
  EXPECT_NO_THROW(ActorNetwork::FromProto(good));
  ActorWeights bad = good;
  bad.clear_stop_head();
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  bad.set_num_processes(3);
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  bad.set_num_processes(0);
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  bad.mutable_stop_head()->set_inputs(bad.stop_head().inputs() + 1);
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  bad.mutable_layer(0)->set_inputs(spec.observation_size());  // as if it were an MLP
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  bad.mutable_layer(0)->set_activation(DenseLayer::LINEAR);  // hidden layers are tanh
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  bad.set_kind(MLP);  // an MLP message must not carry equivariant fields
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  bad.set_kind(static_cast<ActorKind>(7));
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  bad.set_peer_sample_counts(true);  // 4 + 5 observation slots cannot hold a peer's 9
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  bad.set_declaration_log_posterior(true);  // a single stop action declares by the env's rule
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
}

// Under LEARNED declarations, an untrained actor that stops names process i about as often as
// its posterior p_i says (the head's untrained logits are ~0.01); without declare_from_posterior
// it names them uniformly.
TEST(ActorTest, AnUntrainedLearnedActorDeclaresAsItsPosterior) {
  const EnvSpec spec = SpecFromText("num_processes: 5 declaration: LEARNED");
  const int m = spec.num_processes;
  std::vector<float> obs(static_cast<size_t>(spec.observation_size()), 0.0f);
  const float posterior[] = {0.6f, 0.2f, 0.1f, 0.07f, 0.03f};
  std::copy(std::begin(posterior), std::end(posterior), obs.begin());
  for (const bool from_posterior : {true, false}) {
    SCOPED_TRACE(from_posterior);
    PpoConfig ppo;
    ppo.set_declare_from_posterior(from_posterior);
    PpoLearner learner(spec, ValidatedPpoConfig(ppo), 5);
    EXPECT_EQ(learner.ExportActor().declaration_log_posterior(), from_posterior);
    const std::vector<float> torch_logits = learner.ActorLogits(obs, 1);
    ActorNetwork::RowMatrix eigen_logits;
    ActorNetwork::FromProto(learner.ExportActor()).Logits(obs.data(), 1, eigen_logits);
    double stop = 0;
    for (int i = 0; i < m; ++i) stop += std::exp(torch_logits[m + i]);
    for (int i = 0; i < m; ++i) {
      const double declared = std::exp(torch_logits[m + i]) / stop;
      EXPECT_NEAR(declared, from_posterior ? posterior[i] : 1.0 / m, 0.01) << i;
      EXPECT_NEAR(eigen_logits(0, m + i), torch_logits[m + i], 1e-5) << i;
    }
  }
}

TEST(ActorTest, BadWeightsAreRefused) {
  const EnvSpec spec = SpecFromText("num_processes: 4");
  PpoLearner learner(spec, ValidatedPpoConfig(PpoConfig()), 1);
  const ActorWeights good = learner.ExportActor();
  EXPECT_NO_THROW(ActorNetwork::FromProto(good));
  ActorWeights bad = good;
  bad.mutable_layer(0)->mutable_weight()->pop_back();
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  float nan = std::nanf("");
  std::memcpy(bad.mutable_layer(1)->mutable_bias()->data(), &nan, sizeof nan);
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  bad.mutable_layer(1)->set_inputs(63);
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  bad.set_num_actions(9);
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  bad = good;
  bad.clear_layer();
  EXPECT_THROW(ActorNetwork::FromProto(bad), WeightsError);
  // A network for another scenario does not fit.
  const ActorNetwork net = ActorNetwork::FromProto(good);
  EXPECT_THROW(CheckActorFitsSpec(net, SpecFromText("num_processes: 5")), WeightsError);
}

TEST(ImitationTest, TheActorLearnsToActLikeTheTeacher) {
  const EnvSpec spec = SpecFromText("num_processes: 5 declaration: LEARNED");
  auto teacher = MakeClassicalPolicy("threshold:0.9", spec, 1);
  const Demonstrations demo = CollectDemonstrations(spec, *teacher, 64, 3, 60000);
  ASSERT_GE(demo.rows(), 60000);
  PpoLearner learner(spec, ValidatedPpoConfig(PpoConfig()), 4);
  const uint64_t version = learner.policy_version();
  const ImitationStats stats = learner.Imitate(demo, 5, 256, 1e-3);
  EXPECT_LT(stats.last_epoch_loss, 0.5 * stats.first_epoch_loss);
  EXPECT_GT(stats.accuracy, 0.9);  // threshold:0.9 is a function of the agent's own posterior
  EXPECT_EQ(learner.policy_version(), version + 1);
  // The clone plays like the teacher: greedy clone vs teacher on the same 4000 episodes.
  ActorPolicy clone(std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor())),
                    WithObservationModel(spec),
                    /*greedy=*/true, 5, "clone");
  EvalOptions options;
  options.episodes = 4000;
  options.seed = 77;
  const EvalSummary mine = Evaluate(spec, clone, options);
  auto fresh_teacher = MakeClassicalPolicy("threshold:0.9", spec, 1);
  const EvalSummary theirs = Evaluate(spec, *fresh_teacher, options);
  // Both CIs are about ±0.03 here; a clone that stopped at random would be ~1.0 worse.
  EXPECT_NEAR(mine.bayes_risk.mean, theirs.bayes_risk.mean, 0.1)
      << "clone " << mine.bayes_risk.mean << ", teacher " << theirs.bayes_risk.mean;
}

// Under LEARNED_SYMBOLS a teacher names base actions only: the clone learns them, and its
// symbols stay as open as they were (imitation of the marginal teaches no code).
TEST(ImitationTest, UnderLearnedSymbolsTheCloneLearnsTheBaseActionsAndNoSymbol) {
  const EnvSpec spec = SpecFromText("num_processes: 5 declaration: LEARNED messages: LEARNED_SYMBOLS symbol_bits: 2");
  auto teacher = MakeClassicalPolicy("threshold:0.9", spec, 1);
  const Demonstrations demo = CollectDemonstrations(spec, *teacher, 64, 3, 30000);
  PpoLearner learner(spec, ValidatedPpoConfig(PpoConfig()), 4);
  const ImitationStats stats = learner.Imitate(demo, 3, 256, 1e-3);
  EXPECT_GT(stats.accuracy, 0.9);
  const int a = spec.base_actions(), symbols = spec.learned_symbols();
  const int rows = 2000;
  const std::vector<float> logits = learner.ActorLogits(
      std::vector<float>(demo.observation.begin(), demo.observation.begin() + rows * spec.observation_size()), rows);
  double lowest = 1.0;  // the least likely symbol's probability, over the rows
  for (int r = 0; r < rows; ++r) {
    const float* z = &logits[static_cast<size_t>(r) * spec.num_actions()];
    std::vector<double> symbol_mass(symbols, 0.0);
    double total = 0.0;
    for (int action = 0; action < spec.num_actions(); ++action) {
      const double w = std::exp(static_cast<double>(z[action] - z[0]));
      symbol_mass[action / a] += w;
      total += w;
    }
    for (double mass : symbol_mass) lowest = std::min(lowest, mass / total);
  }
  EXPECT_GT(lowest, 0.2) << "imitation drove some symbol towards 0 (uniform: 0.25)";
}

// A teacher that sends symbols of its own (fusion-code) is imitated action and symbol: the
// clone's most likely action carries the teacher's symbol, which it can compute from its own
// last sample (env.own_last_sample) and what it received (env.peer_sample_counts).
TEST(ImitationTest, ATeacherThatSendsSymbolsIsImitatedSymbolAndAll) {
  const EnvSpec spec = SpecFromText(
      "num_processes: 5 declaration: LEARNED messages: LEARNED_SYMBOLS symbol_bits: 4 peer_sample_counts: true "
      "own_last_sample: true");
  auto teacher = MakeClassicalPolicy("fusion-code:0.9", spec, 1);
  const Demonstrations demo = CollectDemonstrations(spec, *teacher, 64, 3, 30000);
  const int a = spec.base_actions();
  int64_t sent = 0;
  for (const int32_t action : demo.action) sent += action >= a;
  ASSERT_GT(sent, demo.rows() / 2) << "the teacher should send symbols other than 0";
  PpoLearner learner(spec, ValidatedPpoConfig(PpoConfig()), 4);
  const ImitationStats stats = learner.Imitate(demo, 3, 256, 1e-3);
  EXPECT_GT(stats.accuracy, 0.8);  // over whole actions: 16 symbols x 10 base actions
  const int rows = 2000;
  const std::vector<float> logits = learner.ActorLogits(
      std::vector<float>(demo.observation.begin(), demo.observation.begin() + rows * spec.observation_size()), rows);
  int same_symbol = 0;
  for (int r = 0; r < rows; ++r) {
    const float* z = &logits[static_cast<size_t>(r) * spec.num_actions()];
    int best = 0;
    for (int action = 0; action < spec.num_actions(); ++action) {
      if (demo.legal[static_cast<size_t>(r) * spec.num_actions() + action] && z[action] > z[best]) best = action;
    }
    same_symbol += spec.ActionSymbol(best) == spec.ActionSymbol(demo.action[r]);
  }
  EXPECT_GT(same_symbol, rows * 8 / 10) << "the clone's symbols are not the teacher's";
}

TEST(ImitationTest, AnUnknownTeacherIsAConfigErrorNamingTheField) {
  const EnvSpec spec = SpecFromText("num_processes: 5");
  PpoConfig ppo = ValidatedPpoConfig(PpoConfig());
  ppo.set_warm_start("oracle:0.9");
  PpoLearner learner(spec, ppo, 1);
  try {
    WarmStart(learner, spec, ppo, 1);
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("ppo.warm_start"), std::string::npos) << e.what();
  }
  for (const char* bad : {"fusion:2", "pooled:0.9"}) {  // a bad P; a centralized teacher
    ppo.set_warm_start(bad);
    EXPECT_THROW(WarmStart(learner, spec, ppo, 1), ConfigError) << bad;
  }
  ppo.clear_warm_start();
  EXPECT_FALSE(WarmStart(learner, spec, ppo, 1).has_value());
  ppo.set_warm_start("none");
  EXPECT_FALSE(WarmStart(learner, spec, ppo, 1).has_value());
}

TEST(ImitationTest, AutoPicksTheBestPOfTheRuleTheActorCanCopy) {
  PpoConfig ppo = ValidatedPpoConfig(PpoConfig());
  ppo.set_warm_start("fusion:0.8");
  EXPECT_EQ(ResolveWarmStart(ppo, SpecFromText("num_processes: 5"), 1), "fusion:0.8");
  ppo.set_warm_start("auto");
  const std::string learned = ResolveWarmStart(ppo, SpecFromText("num_processes: 5 declaration: LEARNED"), 1);
  const std::string argmax = ResolveWarmStart(ppo, SpecFromText("num_processes: 5"), 1);
  const std::string silent =
      ResolveWarmStart(ppo, SpecFromText("num_processes: 5 messages: NONE declaration: LEARNED"), 1);
  // Where the actor can copy fusion and aif, aif wins: on M = 5, c = 0.01, 20,000 episodes
  // (`marla eval --sweep fusion:0.9,fusion:0.95,aif:0.9,aif:0.95,aif:0.98 --paired-with
  // fusion:0.9`), aif:0.95 scores 0.4856 ± 0.0070 against fusion:0.9's 0.5046, paired
  // −0.0190 ± 0.0075, and is the lowest of the five.
  EXPECT_EQ(learned, "aif:0.95");
  EXPECT_EQ(argmax.rfind("threshold:", 0), 0u) << argmax;
  EXPECT_EQ(silent.rfind("threshold:", 0), 0u) << silent;
  // At c = 0.01 on M = 5 the best threshold P is 0.9: on 20,000 episodes (`marla eval --sweep
  // threshold:0.7,0.8,0.9,0.95`) 0.7165 against 0.7346 (0.8) and 0.7446 (0.95), ±0.007, and the
  // sweep's common random numbers make the differences tighter still; at c = 0.2, P = 0.7 wins
  // by 1.8 (7.44 vs 9.25 for 0.8).
  EXPECT_EQ(argmax, "threshold:0.9");
  EXPECT_EQ(ResolveWarmStart(ppo, SpecFromText("num_processes: 5 sampling_cost: 0.2"), 1), "threshold:0.7");
}

}  // namespace
}  // namespace marla

namespace marla {
namespace {

// The learner state an update may change, as bytes: actor, critic, Adam, KL coefficient, version.
std::string LearnerStateBytes(const PpoLearner& learner) {
  Checkpoint c;
  learner.SaveState(c);
  return c.SerializeAsString();
}

class UpdateGuardTest : public ::testing::Test {
 protected:
  UpdateGuardTest() : spec_(SpecFromText("num_processes: 5")) {
    PpoConfig ppo;
    ppo.set_batch_steps(1000);
    ppo.set_epochs(2);
    ppo_ = ValidatedPpoConfig(ppo);
    learner_ = std::make_unique<PpoLearner>(spec_, ppo_, 4);
    auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner_->ExportActor()));
    RolloutCollector collector(WithObservationModel(spec_), 16, 9);
    batch_ = collector.Collect(actor, 1000);
    learner_->Update(batch_, 0);  // Adam has state from here on
  }
  EnvSpec spec_;
  PpoConfig ppo_;
  std::unique_ptr<PpoLearner> learner_;
  TrajectoryBatch batch_;
};

TEST_F(UpdateGuardTest, AnUpdateWithNoFiniteMinibatchLeavesTheLearnerBitIdentical) {
  const std::string before = LearnerStateBytes(*learner_);
  const uint64_t version = learner_->policy_version();
  TrajectoryBatch poisoned = batch_;
  poisoned.reward[0] = std::numeric_limits<float>::quiet_NaN();  // every advantage becomes NaN
  EXPECT_THROW(learner_->Update(poisoned, 0), UpdateError);
  EXPECT_EQ(learner_->policy_version(), version);
  EXPECT_EQ(LearnerStateBytes(*learner_), before);
  // And the learner still trains on good data.
  const UpdateStats stats = learner_->Update(batch_, 0);
  EXPECT_TRUE(std::isfinite(stats.value_loss));
  EXPECT_EQ(stats.skipped_minibatches, 0);
  EXPECT_NE(LearnerStateBytes(*learner_), before);
}

TEST_F(UpdateGuardTest, ANonFiniteMinibatchIsSkippedAndTheRestTrains) {
  TrajectoryBatch poisoned = batch_;
  // One observation row: only the minibatch that holds it has a non-finite loss.
  poisoned.observation[0] = std::numeric_limits<float>::infinity();
  const int64_t minibatches_per_epoch = std::max<int64_t>(1, poisoned.steps() / ppo_.minibatch());
  ASSERT_GT(minibatches_per_epoch, 1);
  const UpdateStats stats = learner_->Update(poisoned, 0);
  // Minibatches are the first floor(n / mb) * mb of a shuffle: the row is in at most one per epoch.
  EXPECT_GE(stats.skipped_minibatches, 1);
  EXPECT_LE(stats.skipped_minibatches, ppo_.epochs());
  EXPECT_TRUE(std::isfinite(stats.value_loss));
  EXPECT_TRUE(std::isfinite(stats.kl));
  const ActorNetwork net = ActorNetwork::FromProto(learner_->ExportActor());  // finite weights or it throws
  EXPECT_EQ(net.num_actions(), spec_.num_actions());
}

}  // namespace
}  // namespace marla

namespace marla {
namespace {

// ppo.expected_terminal_cost changes the returns the critic is fitted to, and
// ppo.critic_log_odds widens the critic's input; both reach the update (same seed, same batch,
// so only the option can make the value loss differ).
TEST(CriticOptionsTest, EachChangesWhatTheCriticIsFittedOn) {
  const EnvSpec spec = SpecFromText("num_processes: 5 declaration: LEARNED terminal_cost: [0, 1, 2]");
  PpoConfig base;
  base.set_batch_steps(1000);
  base.set_epochs(2);
  base.set_expected_terminal_cost(false);
  auto value_loss = [&](const PpoConfig& ppo) {
    PpoLearner learner(spec, ValidatedPpoConfig(ppo), 4);
    auto actor = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(learner.ExportActor()));
    RolloutCollector collector(WithObservationModel(spec), 16, 9);
    const TrajectoryBatch batch = collector.Collect(actor, 1000);
    return learner.Update(batch, 0).value_loss;
  };
  const double plain = value_loss(base);
  PpoConfig expected = base, odds = base;
  expected.set_expected_terminal_cost(true);
  odds.set_critic_log_odds(true);
  EXPECT_EQ(plain, value_loss(base));  // deterministic: a difference below is the option's
  EXPECT_NE(plain, value_loss(expected));
  EXPECT_NE(plain, value_loss(odds));
}

}  // namespace
}  // namespace marla
