// The worker pool's and the background worker's contracts: every part or job runs exactly once,
// results are visible after the wait, and an exception reaches the caller. The background worker is
// checked in both of its modes (sleeping between jobs, and polling for the next one for a spin time,
// as the SUMO controller uses it), with jobs that come faster and slower than the spin.
#include <atomic>
#include <chrono>
#include <stdexcept>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "common/worker_pool.h"

namespace racer {
namespace {

using std::chrono::microseconds;
using std::chrono::milliseconds;

TEST(WorkerPool, RunsEveryPartOnceAndRethrows) {
  WorkerPool pool(3);
  std::vector<int> hits(3, 0);
  for (int round = 0; round < 100; ++round) pool.run([&](int part) { ++hits[static_cast<std::size_t>(part)]; });
  EXPECT_EQ(hits, (std::vector<int>{100, 100, 100}));
  EXPECT_THROW(pool.run([](int part) {
    if (part == 2) throw std::runtime_error("part 2");
  }),
               std::runtime_error);
}

class AsyncWorkerModes : public ::testing::TestWithParam<int> {};

TEST_P(AsyncWorkerModes, RunsEachJobOnceInOrderAndRethrowsAtTheWait) {
  AsyncWorker worker{microseconds(GetParam())};
  std::vector<int> done;
  for (int k = 0; k < 300; ++k) {
    worker.start([&done, k] { done.push_back(k); });  // start() waits for the previous job itself
    // Every tenth job comes after a pause longer than the spin time: the worker has gone to sleep
    // and must be woken; the others arrive while it still polls.
    if (k % 10 == 0) std::this_thread::sleep_for(microseconds(GetParam()) + milliseconds(1));
  }
  worker.wait();
  ASSERT_EQ(done.size(), 300u);
  for (int k = 0; k < 300; ++k) EXPECT_EQ(done[static_cast<std::size_t>(k)], k);
  EXPECT_FALSE(worker.pending());

  worker.start([] { throw std::runtime_error("advance failed"); });
  EXPECT_TRUE(worker.pending());
  EXPECT_THROW(worker.wait(), std::runtime_error);
  EXPECT_FALSE(worker.pending());
  std::atomic<int> after{0};
  worker.start([&after] { after = 1; });  // still usable after a failed job
  worker.wait();
  EXPECT_EQ(after.load(), 1);
}

TEST_P(AsyncWorkerModes, TheDestructorJoinsAfterTheJobInFlight) {
  std::atomic<bool> finished{false};
  {
    AsyncWorker worker{microseconds(GetParam())};
    worker.start([&finished] {
      std::this_thread::sleep_for(milliseconds(20));
      finished = true;
    });
  }
  EXPECT_TRUE(finished.load());
}

// 0: sleeps between jobs; 3000: the controller's spin of 3 ms.
INSTANTIATE_TEST_SUITE_P(SleepAndSpin, AsyncWorkerModes, ::testing::Values(0, 3000));

}  // namespace
}  // namespace racer
