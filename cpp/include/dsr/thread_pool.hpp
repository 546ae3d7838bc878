/// @file thread_pool.hpp
/// @brief A small persistent pool of std::thread workers for the batched kernels' row loops.
///
/// The threads are created once, with the pool, and sleep on a condition variable between calls (they never
/// spin: on a machine whose cores the physics threads need, a spinning helper would steal their time). One call
/// of parallel_for splits the rows [0, n) into chunks handed out through an atomic counter; the calling thread
/// takes chunks too. A worker that wakes late finds no chunk left and goes back to sleep, so the caller never
/// waits for a worker that the OS has not scheduled yet, only for chunks already taken. Rows are independent
/// in every kernel that uses the pool, so the results do not depend on the partition or the thread count.
/// In a child process forked from the pool's owner the workers are gone; calls there run inline on the caller.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <thread>
#include <type_traits>
#include <vector>

#include "dsr/types.hpp"

namespace dsr {

class ThreadPool {
 public:
  /// @param num_threads threads taking part in a call, the caller included (>= 1; 1: no worker thread, every
  ///                    call runs inline). Values < 1 are treated as 1.
  explicit ThreadPool(int num_threads);
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  /// Threads taking part in a call, the caller included.
  int num_threads() const { return static_cast<int>(workers_.size()) + 1; }

  /// Calls fn(begin, end) on disjoint row ranges covering [0, n) and returns when all have run. Ranges hold
  /// at least min_chunk rows (the last one may hold fewer); a batch of at most min_chunk rows runs inline.
  /// fn must not throw. Not reentrant: one call at a time per pool (calls from several threads are
  /// serialized).
  template <class Fn>
  void parallel_for(Index n, Index min_chunk, Fn&& fn) {
    if (n <= 0) return;
    if (workers_.empty() || n <= min_chunk) {
      fn(Index(0), n);
      return;
    }
    using F = std::remove_reference_t<Fn>;
    run(n, min_chunk, [](void* ctx, Index b, Index e) { (*static_cast<F*>(ctx))(b, e); },
        const_cast<void*>(static_cast<const void*>(&fn)));
  }

 private:
  using Trampoline = void (*)(void*, Index, Index);

  void run(Index n, Index min_chunk, Trampoline call, void* ctx);
  void work_on_current_job();
  void worker_loop();

  std::vector<std::thread> workers_;
  std::mutex call_mutex_;  // serializes callers
  std::mutex mutex_;       // guards the fields below
  // Owned, on the heap so that a forked child can leak them (see the destructor).
  std::condition_variable* wake_ = new std::condition_variable;
  std::condition_variable* idle_ = new std::condition_variable;
  std::uint64_t generation_ = 0;
  int busy_ = 0;  // workers inside the current job
  bool stop_ = false;
  Trampoline call_ = nullptr;  // the current job; null between calls
  void* ctx_ = nullptr;
  Index n_ = 0, chunk_ = 1;
  std::atomic<Index> next_{0};  // first row not yet handed out
  long owner_process_ = 0;      // the process whose threads these are (see the destructor)
};

}  // namespace dsr
