#include "field/peer_endpoint.h"

#include <gtest/gtest.h>

#include <string>

namespace marla {
namespace {

TEST(PeerEndpointTest, WhatZeroMqCanConnectToPasses) {
  for (const char* ok : {"tcp://127.0.0.1:5561", "tcp://agent-3.team.example:65535", "tcp://[::1]:1",
                         "tcp://[fe80::1]:7000", "ipc:///tmp/marla-agent-0", "ipc://@abstract-name"}) {
    EXPECT_EQ(PeerEndpointProblem(ok), "") << ok;
  }
}

TEST(PeerEndpointTest, WhatWouldMakeConnectThrowIsRefusedByName) {
  const auto problem = [](const std::string& e) { return PeerEndpointProblem(e); };
  EXPECT_NE(problem("tcp://127.0.0.1").find("no port"), std::string::npos);
  EXPECT_NE(problem("tcp://:5561").find("no host"), std::string::npos);
  EXPECT_NE(problem("tcp://127.0.0.1:*").find("wildcard"), std::string::npos);
  EXPECT_NE(problem("tcp://*:5561").find("wildcard"), std::string::npos);
  EXPECT_NE(problem("tcp://127.0.0.1:0").find("outside 1..65535"), std::string::npos);
  EXPECT_NE(problem("tcp://127.0.0.1:65536").find("outside 1..65535"), std::string::npos);
  EXPECT_NE(problem("tcp://127.0.0.1:123456").find("no port number"), std::string::npos);
  EXPECT_NE(problem("tcp://10.0.0.1:1;127.0.0.1:5561").find("host with a character"), std::string::npos);
  EXPECT_NE(problem("tcp://[::1:5561").find("IPv6"), std::string::npos);
  EXPECT_NE(problem("tcp://" + std::string(254, 'a') + ":1").find("longer than 253"), std::string::npos);
  EXPECT_NE(problem("ipc://").find("empty"), std::string::npos);
  EXPECT_NE(problem("ipc:///" + std::string(107, 'x')).find("108 bytes"), std::string::npos);
  EXPECT_EQ(problem("ipc:///" + std::string(106, 'x')), "");
  EXPECT_NE(problem(std::string("ipc:///tmp/a\nb")).find("control character"), std::string::npos);
  EXPECT_NE(problem("inproc://x").find("not tcp:// or ipc://"), std::string::npos);
  EXPECT_NE(problem("").find("not tcp:// or ipc://"), std::string::npos);
}

}  // namespace
}  // namespace marla
