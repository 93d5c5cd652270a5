#include "env/scenario_identity.h"

#include <gtest/gtest.h>

#include <string>

#include "tests/test_util.h"

namespace marla {
namespace {

using testing::SpecFromText;

const char kBase[] = "num_processes: 4 agent { } agent { } messages: LAST_ACTION";

TEST(ScenarioIdentityTest, EqualScenariosAgreeAndEveryFieldThatChangesPlayIsNamed) {
  const std::string base = ScenarioIdentity(SpecFromText(kBase));
  EXPECT_EQ(ScenarioDifference(base, ScenarioIdentity(SpecFromText(kBase))), "");
  // Each of these changes what an agent does or how an episode is scored; Describe() left the
  // prior, the horizon penalty and the members of the access sets out.
  const std::pair<const char*, const char*> changes[] = {
      {" prior: 0.7 prior: 0.1 prior: 0.1 prior: 0.1", "prior"},
      {" horizon_penalty: 0.5", "horizon_penalty"},
      {" sampling_cost: 0.02", "sampling_cost"},
      {" noise_std: 1.25", "noise_std"},
      {" horizon: 40", "horizon"},
      {" channel { loss: 0.2 }", "channel_loss"},
  };
  for (const auto& [change, field] : changes) {
    const std::string difference =
        ScenarioDifference(base, ScenarioIdentity(SpecFromText(kBase + std::string(change))));
    EXPECT_EQ(difference.rfind(std::string(field) + ": the field's is ", 0), 0u) << change << " gave: " << difference;
  }
  // Two access layouts with the same sizes: one process swapped between the agents.
  const std::string a = "num_processes: 4 messages: LAST_ACTION declaration: NOT_MINE ",
                    left = a + "agent { processes: 0 processes: 1 } agent { processes: 2 processes: 3 }",
                    swapped = a + "agent { processes: 0 processes: 2 } agent { processes: 1 processes: 3 }";
  EXPECT_EQ(ScenarioDifference(ScenarioIdentity(SpecFromText(left)), ScenarioIdentity(SpecFromText(swapped))),
            "access: the field's is \"0,1|2,3\", the agent's \"0,2|1,3\"");
}

TEST(ScenarioIdentityTest, AnIdentityFromTheNetworkIsQuotedNotEchoed) {
  const std::string base = ScenarioIdentity(SpecFromText(kBase));
  EXPECT_EQ(ScenarioDifference(base, "garbage\x1B[2J")
                .rfind("num_processes: the agent's scenario does not give it; num_agents: ", 0),
            0u);
  std::string hostile = base;
  hostile.replace(hostile.find("prior="), 6, "prior=\x07\x07");
  EXPECT_NE(ScenarioDifference(base, hostile).find("\\x07\\x07"), std::string::npos);
  EXPECT_NE(ScenarioDifference(base, base + "extra=1\n").find("fields the field's does not"), std::string::npos);
}

}  // namespace
}  // namespace marla
