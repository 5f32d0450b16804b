#pragma once
// A fixed set of threads that run the same job split into parts and wait for all of them. The
// trainer splits each mini-batch into one contiguous part per thread and sums the parts'
// gradients in part order afterwards, so a given thread count gives the same numbers on every run.
// Threads are started once (not per batch): a batch takes about a millisecond, thread start-up
// would eat a visible share of that.
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace racer {

class WorkerPool {
 public:
  explicit WorkerPool(int threads);  // threads >= 1; threads - 1 background threads
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  int threads() const { return static_cast<int>(workers_.size()) + 1; }

  // Calls job(part) for part = 0 .. threads()-1 (part 0 on the calling thread) and returns when all
  // have finished; the first exception thrown by any part is rethrown here.
  void run(const std::function<void(int part)>& job);

 private:
  void worker_loop(int part);

  std::vector<std::thread> workers_;
  std::mutex mutex_;
  std::condition_variable start_cv_, done_cv_;
  const std::function<void(int)>* job_ = nullptr;
  std::uint64_t generation_ = 0;
  int pending_ = 0;
  bool quit_ = false;
  std::exception_ptr error_;
};

}  // namespace racer
