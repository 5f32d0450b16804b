#include "common/worker_pool.h"

#include <stdexcept>

namespace racer {

WorkerPool::WorkerPool(int threads) {
  if (threads < 1) throw std::invalid_argument("WorkerPool: threads must be >= 1");
  for (int part = 1; part < threads; ++part) workers_.emplace_back([this, part] { worker_loop(part); });
}

WorkerPool::~WorkerPool() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    quit_ = true;
  }
  start_cv_.notify_all();
  for (auto& t : workers_) t.join();
}

void WorkerPool::run(const std::function<void(int)>& job) {
  if (workers_.empty()) {
    job(0);
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    job_ = &job;
    pending_ = static_cast<int>(workers_.size());
    error_ = nullptr;
    ++generation_;
  }
  start_cv_.notify_all();
  std::exception_ptr mine;
  try {
    job(0);
  } catch (...) {
    mine = std::current_exception();
  }
  std::unique_lock<std::mutex> lock(mutex_);
  done_cv_.wait(lock, [this] { return pending_ == 0; });
  job_ = nullptr;
  if (mine) std::rethrow_exception(mine);
  if (error_) std::rethrow_exception(error_);
}

void WorkerPool::worker_loop(int part) {
  std::uint64_t seen = 0;
  for (;;) {
    const std::function<void(int)>* job = nullptr;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      start_cv_.wait(lock, [&] { return quit_ || generation_ != seen; });
      if (quit_) return;
      seen = generation_;
      job = job_;
    }
    std::exception_ptr err;
    try {
      (*job)(part);
    } catch (...) {
      err = std::current_exception();
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (err && !error_) error_ = err;
      --pending_;
    }
    done_cv_.notify_one();
  }
}

AsyncWorker::~AsyncWorker() {
  if (!thread_.joinable()) return;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    quit_ = true;
    job_posted_.store(true, std::memory_order_release);  // ends a spin at once (the loop sees quit_)
  }
  cv_.notify_all();
  thread_.join();
}

void AsyncWorker::start(std::function<void()> job) {
  wait();
  if (!thread_.joinable()) thread_ = std::thread([this] { loop(); });
  bool notify = false;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    job_ = std::move(job);
    has_job_ = true;
    pending_ = true;
    job_posted_.store(true, std::memory_order_release);
    notify = sleeping_;  // a spinning thread sees job_posted_ by itself
  }
  if (notify) cv_.notify_all();
}

void AsyncWorker::wait() {
  if (!pending_) return;
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait(lock, [this] { return !has_job_ && !running_; });
  pending_ = false;
  if (error_) {
    std::exception_ptr e = error_;
    error_ = nullptr;
    std::rethrow_exception(e);
  }
}

void AsyncWorker::loop() {
  using Clock = std::chrono::steady_clock;
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    if (!has_job_ && !quit_ && spin_.count() > 0) {
      // Poll without the lock for the spin time, then sleep as usual.
      lock.unlock();
      const auto until = Clock::now() + spin_;
      while (!job_posted_.load(std::memory_order_acquire) && Clock::now() < until) std::this_thread::yield();
      lock.lock();
    }
    sleeping_ = true;
    cv_.wait(lock, [this] { return quit_ || has_job_; });
    sleeping_ = false;
    if (has_job_) {
      std::function<void()> job = std::move(job_);
      has_job_ = false;
      job_posted_.store(false, std::memory_order_relaxed);
      running_ = true;
      lock.unlock();
      std::exception_ptr err;
      try {
        job();
      } catch (...) {
        err = std::current_exception();
      }
      lock.lock();
      running_ = false;
      error_ = err;
      cv_.notify_all();
      continue;
    }
    if (quit_) return;
  }
}

}  // namespace racer
