// Two-thread building blocks shared by core/ (header-only, std only): a barrier of two
// threads and a persistent second thread that runs half of each job. Both leave the
// arithmetic to the caller, whose results must not depend on the split (each thread
// writes its own outputs; reductions stay on one thread).
#pragma once

#include <atomic>
#include <exception>
#include <functional>
#include <thread>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace softservo {

// A barrier of two threads (the two-part advance meets it twice per substep, ~100 times
// a frame; the static gamma solve twice per CG iteration; WorkerPair twice per job). It
// spins first (the other thread is usually a few microseconds away, less
// than a futex wake-up), then sleeps on the phase (std::atomic::wait), so that a
// machine with more runnable threads than cores does not lose whole time slices to it.
class SpinBarrier {
 public:
  void Wait() {
    const int phase = phase_.load(std::memory_order_acquire);
    if (arrived_.fetch_add(1, std::memory_order_acq_rel) == 1) {
      arrived_.store(0, std::memory_order_relaxed);
      phase_.store(phase + 1, std::memory_order_release);
      phase_.notify_one();
      return;
    }
    for (int spins = 0; spins < 4000; ++spins) {
      if (phase_.load(std::memory_order_acquire) != phase) return;
#if defined(__x86_64__)
      _mm_pause();
#endif
    }
    phase_.wait(phase, std::memory_order_acquire);
  }

 private:
  std::atomic<int> arrived_{0}, phase_{0};
};

// Run(fn) calls fn(0) on the calling thread and fn(1) on a second thread (started by
// Start or else on the first call, kept until destruction, asleep between jobs), and returns when both are
// done; what fn(1) wrote is then visible to the caller. An exception from either half is
// rethrown by Run once both are done (fn(0)'s first) - but only if the halves do not wait
// on each other: a job whose halves meet at a SpinBarrier must not throw (the other half
// would wait forever), so such a job is noexcept and a throw terminates, as an exception
// in a std::thread does. Not reentrant; one caller.
class WorkerPair {
 public:
  WorkerPair() = default;
  WorkerPair(const WorkerPair&) = delete;
  WorkerPair& operator=(const WorkerPair&) = delete;
  ~WorkerPair() {
    if (!thread_.joinable()) return;
    job_ = nullptr;  // the worker's next job: quit
    go_.Wait();
    thread_.join();
  }
  // Starts the second thread if it is not running (Run does on its first call).
  void Start() {
    if (!thread_.joinable())
      thread_ = std::thread([this] {
        for (;;) {
          go_.Wait();
          if (!job_) return;
          try {
            (*job_)(1);
          } catch (...) {
            worker_error_ = std::current_exception();
          }
          done_.Wait();
        }
      });
  }
  bool started() const { return thread_.joinable(); }
  void Run(const std::function<void(int)>& fn) {
    Start();
    job_ = &fn;
    worker_error_ = nullptr;
    go_.Wait();
    std::exception_ptr error;
    try {
      fn(0);
    } catch (...) {
      error = std::current_exception();
    }
    done_.Wait();
    if (!error) error = worker_error_;
    if (error) std::rethrow_exception(error);
  }

 private:
  const std::function<void(int)>* job_ = nullptr;
  std::exception_ptr worker_error_;
  SpinBarrier go_, done_;
  std::thread thread_;
};

}  // namespace softservo
