#include "field/replay.h"

#include <gtest/gtest.h>

#include <fstream>
#include <functional>
#include <string>

#include "tests/test_util.h"

namespace marla {
namespace {

std::string ReplayRefusal(const std::string& rows) {
  const std::string path = ::testing::TempDir() + "replay-" + std::to_string(std::hash<std::string>{}(rows)) + ".csv";
  std::ofstream(path) << "episode,anomaly,agent,step,process,value\n" << rows;
  try {
    ReplaySource::Load(path, testing::SpecFromText("num_processes: 4 agent { } agent { processes: [0, 1] }"));
  } catch (const ReplayError& e) {
    return e.what();
  }
  return "";
}

TEST(ReplayTest, ReadsValuesAndRefusesBadRowsNamingLineAndField) {
  EXPECT_EQ(ReplayRefusal("0,2,0,0,3,1.25\n0,2,1,0,1,-0.5\n"), "");
  EXPECT_NE(ReplayRefusal("0,2,0,0,3,nan\n").find(":2: value = nan"), std::string::npos);
  EXPECT_NE(ReplayRefusal("0,2,0,0,3,1\n0,1,0,1,3,1\n").find(":3: anomaly = 1"), std::string::npos);
  EXPECT_NE(ReplayRefusal("0,2,1,0,3,1\n").find("process = 3: agent 1 cannot sample it"), std::string::npos);
  EXPECT_NE(ReplayRefusal("0,2,2,0,3,1\n").find("agent = 2"), std::string::npos);
  EXPECT_NE(ReplayRefusal("0,2,0,0,3,1\n0,2,0,0,3,2\n").find("a second row"), std::string::npos);
  EXPECT_NE(ReplayRefusal("0,2,0,x,3,1\n").find("step = \"x\""), std::string::npos);
  EXPECT_NE(ReplayRefusal("0,2,0,0,3\n").find("expected 6 fields"), std::string::npos);
  // Bytes of the file are quoted, not echoed (a terminal escape stays text).
  EXPECT_NE(ReplayRefusal("0,2,0,\x1B[2J,3,1\n").find("step = \"\\x1B[2J\""), std::string::npos);
}

TEST(ReplayTest, ADeviceIsNotAReplayFile) {
  const EnvSpec spec = testing::SpecFromText("num_processes: 4 agent { } agent { }");
  try {
    ReplaySource::Load("/dev/zero", spec);
    ADD_FAILURE() << "/dev/zero was read as a replay";
  } catch (const ReplayError& e) {
    EXPECT_NE(std::string(e.what()).find("/dev/zero is not a regular file"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace marla
