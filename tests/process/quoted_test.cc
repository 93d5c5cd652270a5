#include "process/quoted.h"

#include <gtest/gtest.h>

#include <string>

namespace marla {
namespace {

TEST(QuotedTest, BytesFromOutsideArePrintableAndCut) {
  EXPECT_EQ(Quoted("plain"), "\"plain\"");
  EXPECT_EQ(Quoted(std::string("a\0b\x1B[2J\"\\", 9)), "\"a\\x00b\\x1B[2J\\\"\\\\\"");
  EXPECT_EQ(Quoted("abcdef", 3), "\"abc...\"");
  EXPECT_EQ(Quoted("\xFF\xFE"), "\"\\xFF\\xFE\"");
}

TEST(QuotedTest, PrintableKeepsQuotesAndEscapesControlBytes) {
  EXPECT_EQ(Printable("Expected \"}\", got \x1B[2J"), "Expected \"}\", got \\x1B[2J");
  EXPECT_EQ(Printable(std::string(300, 'a')).size(), 203u);
}

}  // namespace
}  // namespace marla
