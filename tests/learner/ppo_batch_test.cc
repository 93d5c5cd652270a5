#include "learner/ppo_batch.h"

#include <gtest/gtest.h>

#include <numeric>
#include <random>
#include <set>
#include <vector>

namespace marla {
namespace {

std::vector<int64_t> Iota(int64_t n) {
  std::vector<int64_t> v(n);
  std::iota(v.begin(), v.end(), 0);
  return v;
}

TEST(EpochMinibatchesTest, RowsAreSlicesOfOneShuffleAndAShortLastOneIsDropped) {
  std::mt19937_64 rng(3);
  std::vector<int64_t> order = Iota(1000);
  for (int epoch = 0; epoch < 2; ++epoch) {
    const std::vector<int64_t> before = order;
    const std::vector<Minibatch> batches = EpochMinibatches(1000, 256, {}, {}, order, rng);
    ASSERT_EQ(batches.size(), 3u);  // 1000 = 3 x 256 + 232, the 232 dropped
    EXPECT_NE(order, before);       // each epoch shuffles again
    std::set<int64_t> seen;
    for (size_t b = 0; b < batches.size(); ++b) {
      EXPECT_TRUE(batches[b].chunks.empty());
      ASSERT_EQ(batches[b].rows.size(), 256u);
      for (size_t i = 0; i < 256; ++i) {
        EXPECT_EQ(batches[b].rows[i], order[b * 256 + i]);
        EXPECT_TRUE(seen.insert(batches[b].rows[i]).second);
      }
    }
  }
  order = Iota(100);
  const std::vector<Minibatch> one = EpochMinibatches(100, 100, {}, {}, order, rng);
  ASSERT_EQ(one.size(), 1u);
  EXPECT_EQ(std::set<int64_t>(one[0].rows.begin(), one[0].rows.end()).size(), 100u);
}

TEST(EpochMinibatchesTest, ChunksStayWholeAndEachMinibatchHasAtLeastTheRowsAskedFor) {
  // Chunks of lengths 1..7 laid end to end.
  std::vector<int64_t> start, length;
  int64_t n = 0;
  for (int c = 0; c < 60; ++c) {
    start.push_back(n);
    length.push_back(1 + c % 7);
    n += length.back();
  }
  std::mt19937_64 rng(5);
  std::vector<int64_t> order = Iota(static_cast<int64_t>(start.size()));
  const std::vector<Minibatch> batches = EpochMinibatches(n, 32, start, length, order, rng);
  ASSERT_GE(batches.size(), 2u);
  std::set<int64_t> chunks_seen;
  for (const Minibatch& mb : batches) {
    EXPECT_GE(mb.rows.size(), 32u);
    size_t row = 0;
    for (const int64_t chunk : mb.chunks) {
      EXPECT_TRUE(chunks_seen.insert(chunk).second) << "chunk " << chunk << " twice";
      for (int64_t t = 0; t < length[chunk]; ++t) ASSERT_EQ(mb.rows.at(row++), start[chunk] + t);
    }
    EXPECT_EQ(row, mb.rows.size());
  }
  // A batch smaller than one minibatch is one minibatch of every chunk.
  order = Iota(3);
  const std::vector<Minibatch> small = EpochMinibatches(6, 32, {0, 1, 3}, {1, 2, 3}, order, rng);
  ASSERT_EQ(small.size(), 1u);
  EXPECT_EQ(small[0].rows.size(), 6u);
  EXPECT_EQ(small[0].chunks.size(), 3u);
}

}  // namespace
}  // namespace marla
