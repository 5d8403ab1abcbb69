#include "engine/db/round_workers.h"

#include <algorithm>
#include <chrono>
#include <utility>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#define MOCAPDB_SPIN_PAUSE() _mm_pause()
#else
#define MOCAPDB_SPIN_PAUSE() std::this_thread::yield()
#endif

namespace mocapdb::db {
namespace {

// How long a helper spins for the next round before it sleeps: about the
// gap between two candidate rounds, so that it rarely pays a wake-up.
constexpr auto kSpinFor = std::chrono::microseconds(50);

// Spins until load() != old or the spin time is over; returns the last value.
template <typename Load>
uint64_t spin_while_equal(uint64_t old, Load load) {
  const auto until = std::chrono::steady_clock::now() + kSpinFor;
  uint64_t v = load();
  for (int i = 1; v == old; ++i) {
    MOCAPDB_SPIN_PAUSE();
    v = load();
    if (i % 64 == 0 && std::chrono::steady_clock::now() > until) break;
  }
  return v;
}

}  // namespace

RoundWorkers::RoundWorkers(int threads)
    : workers_(static_cast<size_t>(std::clamp(threads, 1, kMaxThreads))) {}

RoundWorkers::~RoundWorkers() {
  if (helpers_.empty()) return;
  stop_.store(true, std::memory_order_relaxed);
  state_.fetch_add(uint64_t{1} << kRoundShift, std::memory_order_release);
  state_.notify_all();
  for (auto& t : helpers_) t.join();
}

void RoundWorkers::start() {
  try {
    helpers_.reserve(workers_ - 1);
    for (size_t w = 1; w < workers_; ++w) helpers_.emplace_back([this, w] { helper_loop(w); });
  } catch (const std::exception&) {
    workers_ = helpers_.size() + 1;  // the threads the system gave us
  }
}

// An exception from fn (bad_alloc in a workspace) ends the round for every
// worker; the owner rethrows the first one once nobody is inside the round.
void RoundWorkers::work_catching(size_t worker) {
  try {
    work(worker);
  } catch (...) {
    next_.store(count_, std::memory_order_relaxed);
    std::lock_guard<std::mutex> lock(failure_mu_);
    if (!failure_) failure_ = std::current_exception();
  }
}

void RoundWorkers::work(size_t worker) {
  for (;;) {
    const size_t item = next_.fetch_add(1, std::memory_order_relaxed);
    if (item >= count_) return;
    (*fn_)(item, worker);
  }
}

// Joins round `round` if it is still open; the owner then waits for us.
bool RoundWorkers::join_round(uint64_t round) {
  uint64_t s = state_.load(std::memory_order_acquire);
  while ((s >> kRoundShift) == round && !(s & kClosed)) {
    if (state_.compare_exchange_weak(s, s + 1, std::memory_order_acq_rel, std::memory_order_acquire)) return true;
  }
  return false;
}

void RoundWorkers::helper_loop(size_t worker) {
  uint64_t seen_round = 0;
  for (;;) {
    const auto round_of = [this] { return state_.load(std::memory_order_acquire) >> kRoundShift; };
    uint64_t round = spin_while_equal(seen_round, round_of);
    while (round == seen_round) {
      const uint64_t s = state_.load(std::memory_order_acquire);
      if ((s >> kRoundShift) == seen_round) state_.wait(s, std::memory_order_acquire);
      round = round_of();
    }
    seen_round = round;
    if (stop_.load(std::memory_order_relaxed)) return;
    if (!join_round(round)) continue;  // the owner finished it alone
    work_catching(worker);
    const uint64_t after = state_.fetch_sub(1, std::memory_order_acq_rel) - 1;
    if ((after & kClosed) && (after & kJoinedMask) == 0) state_.notify_all();
  }
}

void RoundWorkers::run(size_t count, const std::function<void(size_t, size_t)>& fn) {
  if (count == 0) return;
  if (workers_ == 1 || count == 1) {
    for (size_t i = 0; i < count; ++i) fn(i, 0);
    return;
  }
  if (helpers_.empty()) start();
  if (helpers_.empty()) {  // no thread could be started: run alone
    for (size_t i = 0; i < count; ++i) fn(i, 0);
    return;
  }
  // The previous round is closed with nobody in it: nobody reads these now.
  fn_ = &fn;
  count_ = count;
  next_.store(0, std::memory_order_relaxed);
  const uint64_t round = (state_.load(std::memory_order_relaxed) >> kRoundShift) + 1;
  state_.store(round << kRoundShift, std::memory_order_release);  // open, nobody joined
  state_.notify_all();
  work_catching(0);
  // Close the round to late helpers, then wait for those still on an item
  // (spinning first: they are usually a fraction of an item away).
  uint64_t s = state_.fetch_or(kClosed, std::memory_order_acq_rel) | kClosed;
  const auto until = std::chrono::steady_clock::now() + kSpinFor;
  for (int i = 1; (s & kJoinedMask) != 0; ++i) {
    MOCAPDB_SPIN_PAUSE();
    s = state_.load(std::memory_order_acquire);
    if (i % 64 == 0 && std::chrono::steady_clock::now() > until) break;
  }
  while ((s & kJoinedMask) != 0) {
    state_.wait(s, std::memory_order_acquire);
    s = state_.load(std::memory_order_acquire);
  }
  fn_ = nullptr;
  if (failure_) std::rethrow_exception(std::exchange(failure_, nullptr));
}

QueryWorkerPool::Lease QueryWorkerPool::acquire(int threads) {
  const size_t want = static_cast<size_t>(std::max(1, threads));
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = idle_.begin(); it != idle_.end(); ++it) {
      if ((*it)->workers.size() != want) continue;
      QueryWorkers* w = it->release();
      idle_.erase(it);
      return Lease(w, GiveBack{this});
    }
  }
  return Lease(new QueryWorkers(threads), GiveBack{this});
}

void QueryWorkerPool::give_back(QueryWorkers* w) {
  std::unique_ptr<QueryWorkers> owned(w), evicted;  // destroyed (helpers joined) after the lock
  std::lock_guard<std::mutex> lock(mu_);
  if (idle_.size() >= kMaxIdle) {
    // Full: make room by dropping a set of another size if there is one
    // (the sizes in use changed), else drop this one.
    auto other = std::find_if(idle_.begin(), idle_.end(),
                              [&](const auto& x) { return x->workers.size() != owned->workers.size(); });
    if (other == idle_.end()) return;
    evicted = std::move(*other);
    idle_.erase(other);
  }
  idle_.push_back(std::move(owned));
}

}  // namespace mocapdb::db
