#include "dsr/thread_pool.hpp"

#include <algorithm>

#if defined(__unix__) || defined(__APPLE__)
#include <unistd.h>
#define DSR_HAVE_GETPID 1
#endif

namespace dsr {

namespace {
long current_process() {
#ifdef DSR_HAVE_GETPID
  return static_cast<long>(getpid());
#else
  return 0;
#endif
}
}  // namespace

ThreadPool::ThreadPool(int num_threads) : owner_process_(current_process()) {
  const int workers = std::max(1, num_threads) - 1;
  workers_.reserve(workers);
  for (int i = 0; i < workers; ++i) workers_.emplace_back([this] { worker_loop(); });
}

ThreadPool::~ThreadPool() {
  if (current_process() != owner_process_) {
    // A process forked after the pool was made has none of its workers, and the condition variable still
    // counts them as waiters (a notify there would wait for them forever): touch neither, leak the handles
    // (they can be neither joined nor detached there).
    static_cast<void>(new std::vector<std::thread>(std::move(workers_)));
    return;  // wake_ and idle_ leak too: destroying a condition variable waits for its (phantom) waiters
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_->notify_all();
  for (std::thread& t : workers_) t.join();
  delete wake_;
  delete idle_;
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
    wake_->wait(lock, [&] { return stop_ || (call_ != nullptr && generation_ != seen); });
    if (stop_) return;
    seen = generation_;
    ++busy_;
    lock.unlock();
    work_on_current_job();
    lock.lock();
    if (--busy_ == 0) idle_->notify_all();
  }
}

void ThreadPool::run(Index n, Index min_chunk, Trampoline call, void* ctx) {
  if (current_process() != owner_process_) {  // a forked child: no workers (see the destructor)
    call(ctx, 0, n);
    return;
  }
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
  wake_->notify_all();
  work_on_current_job();
  std::unique_lock<std::mutex> lock(mutex_);
  // Every chunk has been handed out; wait only for the workers still running one.
  idle_->wait(lock, [&] { return busy_ == 0; });
  call_ = nullptr;
  ctx_ = nullptr;
}

}  // namespace dsr
