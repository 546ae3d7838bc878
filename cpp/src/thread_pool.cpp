#include "dsr/thread_pool.hpp"

#include <algorithm>

namespace dsr {

ThreadPool::ThreadPool(int num_threads) {
  const int workers = std::max(1, num_threads) - 1;
  workers_.reserve(workers);
  for (int i = 0; i < workers; ++i) workers_.emplace_back([this] { worker_loop(); });
}

ThreadPool::~ThreadPool() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  for (std::thread& t : workers_) t.join();
}

void ThreadPool::work_on_current_job() {
  // call_, ctx_, n_, chunk_ are stable while this thread counts as busy (or is the caller).
  for (;;) {
    const Index begin = next_.fetch_add(chunk_, std::memory_order_relaxed);
    if (begin >= n_) return;
    call_(ctx_, begin, std::min(n_, begin + chunk_));
  }
}

void ThreadPool::worker_loop() {
  std::uint64_t seen = 0;
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    wake_.wait(lock, [&] { return stop_ || (call_ != nullptr && generation_ != seen); });
    if (stop_) return;
    seen = generation_;
    ++busy_;
    lock.unlock();
    work_on_current_job();
    lock.lock();
    if (--busy_ == 0) idle_.notify_all();
  }
}

void ThreadPool::run(Index n, Index min_chunk, Trampoline call, void* ctx) {
  std::lock_guard<std::mutex> serial(call_mutex_);
  const Index threads = num_threads();
  // About four chunks per thread: enough for one thread to take over a descheduled one's share, few enough
  // that the atomic counter costs nothing next to a chunk's rows.
  const Index chunk = std::max<Index>(std::max<Index>(1, min_chunk), (n + 4 * threads - 1) / (4 * threads));
  {
    std::lock_guard<std::mutex> lock(mutex_);
    call_ = call;
    ctx_ = ctx;
    n_ = n;
    chunk_ = chunk;
    next_.store(0, std::memory_order_relaxed);
    ++generation_;
  }
  wake_.notify_all();
  work_on_current_job();
  std::unique_lock<std::mutex> lock(mutex_);
  // Every chunk has been handed out; wait only for the workers still running one.
  idle_.wait(lock, [&] { return busy_ == 0; });
  call_ = nullptr;
  ctx_ = nullptr;
}

}  // namespace dsr
