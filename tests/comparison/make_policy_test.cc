// A checkpoint's actor observes through the peer-evidence increments stored with it, whatever
// this build fits for the scenario (policies/observation_model.h).
#include "comparison/make_policy.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "env/config.h"
#include "policies/actor_policy.h"
#include "policies/observation_model.h"
#include "process/checkpoint_file.h"
#include "tests/random_actor.h"
#include "tests/test_util.h"

namespace marla {
namespace {

const char kScenario[] =
    "seed: 4 env { num_processes: 4 agent { } agent { } messages: LAST_ACTION peer_evidence: true }";

EnvSpec Spec() { return MakeEnvSpec(ParseExperimentConfig(kScenario, "<test>").env(), "<test>"); }

ActorWeights Actor() { return testing::RandomLinearActor(Spec(), /*seed=*/11, /*scale=*/4.0, /*stop_bias=*/-3.0f); }

// Increments another fit could have given: the scenario's own, each moved by a third.
PeerEvidenceModel OtherFit() {
  PeerEvidenceModel model = ObservedPeerEvidence(Spec());
  for (double& v : model.stay) v = 0.66 * v + 0.01;
  for (double& v : model.leave) v = 1.33 * v - 0.01;
  return model;
}

std::string WriteCheckpoint(const std::string& name, const PeerEvidenceModel* model) {
  const auto path = testing::TempDir("make-policy", true) / name;
  Checkpoint checkpoint;
  *checkpoint.mutable_config() = ParseExperimentConfig(kScenario, "<test>");
  *checkpoint.mutable_actor() = Actor();
  if (model) {
    EnvSpec with = Spec();
    with.peer_evidence_model = std::make_shared<PeerEvidenceModel>(*model);
    *checkpoint.mutable_observation_model() = ObservationModelOf(with);
  }
  marla::WriteCheckpoint(path.string(), checkpoint);
  return path.string();
}

// Each episode's Bayes risk of `policy`, acting in an env made from `observed`.
std::vector<double> Play(const EnvSpec& observed, TeamPolicy& policy) {
  EvalOptions options;
  options.episodes = 400;
  options.seed = 99;
  return Evaluate(observed, policy, options).episode_bayes_risk;
}

TEST(MakePolicyTest, ACheckpointPlaysOnItsOwnIncrementsNotOnTheBuildsFit) {
  const PeerEvidenceModel other = OtherFit();
  ASSERT_NE(PeerEvidenceDifference(ObservedPeerEvidence(Spec()), other), "");
  const std::string path = WriteCheckpoint("other-fit.ckpt", &other);
  auto policy = MakePolicy("checkpoint:" + path, Spec(), 7);
  ASSERT_TRUE(policy->observation_model());
  EXPECT_EQ(PeerEvidenceDifference(*policy->observation_model(), other), "");
  const std::vector<double> played = Play(Spec(), *policy);
  // The same actor, by hand, in an env observing through the checkpoint's increments: the same
  // episodes bit for bit; through the build's fit instead: other episodes.
  EnvSpec theirs = Spec();
  theirs.peer_evidence_model = std::make_shared<PeerEvidenceModel>(other);
  const auto network = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(Actor()));
  ActorPolicy by_hand(network, theirs, false, DeriveSeed(7, 0xE7A1), "by hand");
  EXPECT_EQ(Play(theirs, by_hand), played);
  ActorPolicy on_the_fit(network, WithObservationModel(Spec()), false, DeriveSeed(7, 0xE7A1), "on the fit");
  EXPECT_NE(Play(Spec(), on_the_fit), played) << "the two increments should make the actor play differently";
}

TEST(MakePolicyTest, ACheckpointWithoutIncrementsIsRefusedUnlessARefitIsAskedFor) {
  const std::string path = WriteCheckpoint("no-model.ckpt", nullptr);
  try {
    MakePolicy("checkpoint:" + path, Spec(), 7);
    ADD_FAILURE() << "a checkpoint without its increments was played";
  } catch (const PolicySpecError& e) {
    EXPECT_NE(std::string(e.what()).find("holds no peer-evidence increments"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("--refit-observation-model"), std::string::npos);
  }
  auto refit = MakePolicy("checkpoint:" + path, Spec(), 7, false, CheckpointPlay{.refit_observation_model = true});
  ASSERT_TRUE(refit->observation_model());
  EXPECT_EQ(PeerEvidenceDifference(*refit->observation_model(), ObservedPeerEvidence(Spec())), "")
      << "a refit plays on the scenario's own fit";
  // Without peer evidence there is nothing to store or refit.
  EnvSpec plain = Spec();
  plain.peer_evidence = false;
  Checkpoint checkpoint = ReadCheckpoint(path);
  *checkpoint.mutable_actor() = testing::RandomLinearActor(plain, 11, 4.0, -3.0f);
  checkpoint.mutable_config()->mutable_env()->set_peer_evidence(false);
  marla::WriteCheckpoint(path, checkpoint);
  EXPECT_FALSE(MakePolicy("checkpoint:" + path, plain, 7)->observation_model());
  // Played with peer evidence on, that actor is refused for what it is, naming the setting that
  // plays it, not for the increments it never needed.
  try {
    MakePolicy("checkpoint:" + path, Spec(), 7, false, CheckpointPlay{.other_scenario = true});
    ADD_FAILURE() << "an actor without peer evidence was played with it";
  } catch (const PolicySpecError& e) {
    EXPECT_NE(std::string(e.what()).find("set env { peer_evidence: false }"), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find("holds no peer-evidence increments"), std::string::npos) << e.what();
  }
}

// A checkpoint trained at one cost is not played at another without a word.
TEST(MakePolicyTest, ACheckpointOnAnotherScenarioIsRefusedNamingTheFieldsUnlessAsked) {
  const PeerEvidenceModel fit = ObservedPeerEvidence(Spec());
  const std::string path = WriteCheckpoint("scenario.ckpt", &fit);
  EnvSpec other = Spec();
  other.sampling_cost = 0.02;
  other.noise_std = 1.25;
  try {
    MakePolicy("checkpoint:" + path, other, 7);
    ADD_FAILURE() << "a checkpoint played on another scenario without a word";
  } catch (const PolicySpecError& e) {
    EXPECT_NE(std::string(e.what()).find("trained on another scenario: noise_std: the scenario's is \"1.25\", the "
                                         "checkpoint's \"1.5\"; sampling_cost: the scenario's is \"0.02\", the "
                                         "checkpoint's \"0.01\""),
              std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("--other-scenario"), std::string::npos);
  }
  CheckpointPlay robustness;
  robustness.other_scenario = true;
  EXPECT_EQ(Play(other, *MakePolicy("checkpoint:" + path, other, 7, false, robustness)).size(), 400u);
}

TEST(MakePolicyTest, AnActorRefusesAnEnvThatObservesThroughOtherIncrements) {
  const PeerEvidenceModel other = OtherFit();
  auto policy = MakePolicy("checkpoint:" + WriteCheckpoint("refuses.ckpt", &other), Spec(), 7);
  VecEnv env(WithObservationModel(Spec()), 2, 1);  // the build's fit, not the checkpoint's
  std::vector<int32_t> actions(4), declarations(4);
  try {
    policy->Act(env, actions, declarations);
    ADD_FAILURE() << "the actor acted on inputs it was not trained on";
  } catch (const WeightsError& e) {
    EXPECT_NE(std::string(e.what()).find("other increments than the actor was trained on (stay[0]: "),
              std::string::npos)
        << e.what();
  }
}

// An echo-aware checkpoint (env.peer_evidence_echo) stores its echo tables and plays on them:
// the same episodes as by hand through its model, other episodes through its stay/leave alone.
TEST(MakePolicyTest, AnEchoAwareCheckpointPlaysOnItsEchoTables) {
  const std::string scenario =
      "seed: 4 env { num_processes: 4 agent { } agent { } messages: LAST_ACTION peer_evidence: true "
      "peer_evidence_echo: true }";
  const ExperimentConfig config = ParseExperimentConfig(scenario, "<test>");
  const EnvSpec spec = MakeEnvSpec(config.env(), "<test>");
  const PeerEvidenceModel& fit = ObservedPeerEvidence(spec);
  ASSERT_TRUE(fit.echo());
  const ObservationModel stored = ObservationModelOf(WithObservationModel(spec));
  EXPECT_EQ(stored.peer_evidence_echo_stay_size(), kPeerEvidenceEchoTable);
  EXPECT_EQ(PeerEvidenceDifference(*PeerEvidenceModelFromProto(stored), fit), "");

  const auto path = testing::TempDir("make-policy", true) / "echo.ckpt";
  Checkpoint checkpoint;
  *checkpoint.mutable_config() = config;
  *checkpoint.mutable_actor() = Actor();
  *checkpoint.mutable_observation_model() = stored;
  marla::WriteCheckpoint(path.string(), checkpoint);
  auto policy = MakePolicy("checkpoint:" + path.string(), spec, 7);
  ASSERT_TRUE(policy->observation_model());
  EXPECT_EQ(PeerEvidenceDifference(*policy->observation_model(), fit), "");
  const std::vector<double> played = Play(spec, *policy);
  const auto network = std::make_shared<const ActorNetwork>(ActorNetwork::FromProto(Actor()));
  ActorPolicy by_hand(network, WithObservationModel(spec), false, DeriveSeed(7, 0xE7A1), "by hand");
  EXPECT_EQ(Play(spec, by_hand), played);
  EnvSpec plain = spec;
  PeerEvidenceModel without = fit;
  without.echo_stay.clear();
  without.echo_leave.clear();
  plain.peer_evidence_model = std::make_shared<PeerEvidenceModel>(without);
  ActorPolicy unechoed(network, plain, false, DeriveSeed(7, 0xE7A1), "stay/leave alone");
  EXPECT_NE(Play(plain, unechoed), played) << "the echo tables should change what the actor observes";
}

TEST(MakePolicyTest, AnEchoTableOfTheWrongSizeIsRefusedNamingIt) {
  ObservationModel model = ObservationModelOf(WithObservationModel(Spec()));
  for (int i = 0; i < 5; ++i) model.add_peer_evidence_echo_stay(0.1);
  try {
    PeerEvidenceModelFromProto(model);
    ADD_FAILURE() << "accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("observation_model.peer_evidence_echo_stay has 5 values, want 144"),
              std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace marla
