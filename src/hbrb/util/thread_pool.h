// The one pool of worker threads of the libraries and tools (training, feature
// extraction, evaluation): a fixed set of threads running index ranges.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace hbrb {

class ThreadPool {
 public:
  // threads <= 0: one per hardware thread. The calling thread counts as one.
  // Throws std::system_error when a thread cannot be made (those already
  // started are joined first).
  explicit ThreadPool(int threads);
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int size() const { return static_cast<int>(workers_.size()) + 1; }

  // Runs task(i) for every i in [0, count) on all threads and waits. The first
  // exception thrown by a task stops the hand-out of further indices and is
  // rethrown here. Not reentrant: a task must not call For.
  void For(std::size_t count, const std::function<void(std::size_t)>& task);

 private:
  void WorkerLoop();
  void RunTasks();

  std::vector<std::thread> workers_;
  std::mutex mutex_;
  std::condition_variable wake_;
  std::condition_variable done_;
  std::size_t generation_ = 0;
  bool stopping_ = false;
  const std::function<void(std::size_t)>* task_ = nullptr;
  std::size_t count_ = 0;
  std::atomic<std::size_t> next_{0};
  std::size_t busy_ = 0;
  std::exception_ptr error_;
  std::atomic<bool> failed_{false};
};

}  // namespace hbrb
