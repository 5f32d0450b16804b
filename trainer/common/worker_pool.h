#pragma once
// A fixed set of threads that run the same job split into parts and wait for all of them. The
// trainer splits each mini-batch into one contiguous part per thread and sums the parts'
// gradients in part order afterwards, so a given thread count gives the same numbers on every run;
// the inference runtime (runtime/net_model.h) splits a batched call's vehicle blocks the same way.
// Threads are started once (not per batch): a training batch is short (bench_net_loss prints its
// time), and thread start-up would eat a visible share of it.
#include <atomic>
#include <chrono>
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

// One background thread that runs one job at a time, for work that overlaps the caller's own: the
// SUMO controller advances a streaming model's recurrent states while the simulation steps.
// start(job) returns at once; wait() returns when the job has finished and rethrows what it threw.
// The thread starts with the first job and is joined by the destructor (after the job in flight).
// With a spin time, the thread keeps polling for the next job (yielding the core to anything else
// runnable) for that long after each job before it sleeps: waking a sleeping thread is a futex call
// and, on a virtual machine, the wake-up of an idle vCPU, a visible share of a SUMO step where a job
// comes every step (bench_sumo prints the step's parts, the advance's wait among them). Zero (the
// default) always sleeps.
class AsyncWorker {
 public:
  explicit AsyncWorker(std::chrono::microseconds spin = std::chrono::microseconds(0)) : spin_(spin) {}
  ~AsyncWorker();
  AsyncWorker(const AsyncWorker&) = delete;
  AsyncWorker& operator=(const AsyncWorker&) = delete;

  void start(std::function<void()> job);  // waits for the previous job first
  void wait();
  bool pending() const { return pending_; }  // a job was started and not yet waited for

 private:
  void loop();

  std::chrono::microseconds spin_;
  std::thread thread_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::function<void()> job_;
  bool has_job_ = false, running_ = false, quit_ = false, pending_ = false;
  bool sleeping_ = false;                   // the thread waits on cv_ (start() must notify)
  std::atomic<bool> job_posted_{false};     // what the spinning thread polls (has_job_, lock-free)
  std::exception_ptr error_;
};

}  // namespace racer
