// The helper threads of one query: started once (lazily, on the first run
// with more than one item), then woken for each small round of work — the
// reference distances, the index's candidate rounds (index::QueryOptions::
// kRound distances each, row_order_round in row order), tens of
// microseconds apart, and the exact scan's tasks.
// Starting threads per round would cost as much as the round; a helper
// spins briefly between rounds before it sleeps.
//
// The caller's thread never waits for a helper that has not joined a round:
// it takes items itself until none are left, then waits only for helpers
// that joined (a helper preempted after joining can still hold it for a
// time slice; one that is not scheduled at all costs nothing).
//
// Thread-safety: run() is called by the owning thread only, one at a time;
// fn runs concurrently on every worker and must write only to state owned by
// its item or by its worker id. Destruction joins the helpers.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "engine/distance/cascade.h"
#include "engine/distance/distance.h"

namespace mocapdb::db {

class RoundWorkers {
 public:
  static constexpr int kMaxThreads = 256;
  // threads workers in all, the caller's thread included, clamped to
  // [1, kMaxThreads]; fewer if the system cannot start that many threads.
  explicit RoundWorkers(int threads);
  ~RoundWorkers();
  RoundWorkers(const RoundWorkers&) = delete;
  RoundWorkers& operator=(const RoundWorkers&) = delete;

  size_t size() const { return workers_; }

  // Starts the helper threads now instead of on the first round with more
  // than one item (idempotent; fewer if the system cannot start them). For
  // an owner with other work to do before that round: a thread's first
  // start took 1-3 ms on the 2-core VM, as long as a load's chunk.
  void start_helpers() {
    if (workers_ > 1 && helpers_.empty()) start();
  }

  // fn(item, worker) for every item in [0, count), worker in [0, size());
  // returns when all are done. Items are handed out one at a time, in order.
  // If fn throws, the remaining items are skipped and the first exception is
  // rethrown here once no worker is inside the round.
  void run(size_t count, const std::function<void(size_t item, size_t worker)>& fn);

 private:
  // state_: round number << kRoundShift | closed bit | helpers in the round.
  static constexpr uint64_t kJoinedMask = 0xffff, kClosed = 1u << 16;
  static constexpr int kRoundShift = 17;

  void start();
  void helper_loop(size_t worker);
  bool join_round(uint64_t round);
  void work(size_t worker);
  void work_catching(size_t worker);

  size_t workers_;
  std::vector<std::thread> helpers_;
  const std::function<void(size_t, size_t)>* fn_ = nullptr;
  size_t count_ = 0;
  std::atomic<size_t> next_{0};
  std::atomic<uint64_t> state_{kClosed};
  std::atomic<bool> stop_{false};
  std::mutex failure_mu_;
  std::exception_ptr failure_;
};

// One worker's scratch, on cache lines of its own: workers write their
// counters and workspace headers on every candidate.
struct alignas(64) WorkerScratch {
  distance::Workspace workspace;
  distance::CascadeCounters counters;
};

// A query's workers with their scratch (one per worker; workspaces stay warm
// across queries, counters are reset by each query).
struct QueryWorkers {
  explicit QueryWorkers(int threads) : workers(threads), scratch(workers.size()) {}
  RoundWorkers workers;
  std::vector<WorkerScratch> scratch;
};

// Idle QueryWorkers kept between queries (helpers asleep, stacks and
// workspaces warm), so that a query starts no thread and allocates little.
// Thread-safe: concurrent queries each lease their own. The pool must
// outlive every lease.
class QueryWorkerPool {
 public:
  struct GiveBack {
    QueryWorkerPool* pool;
    void operator()(QueryWorkers* w) const { pool->give_back(w); }
  };
  using Lease = std::unique_ptr<QueryWorkers, GiveBack>;

  // Workers for `threads` >= 1 threads: an idle set of that size, or a new one.
  Lease acquire(int threads);

 private:
  static constexpr size_t kMaxIdle = 8;  // beyond this, returned sets are destroyed
  void give_back(QueryWorkers* w);

  std::mutex mu_;
  std::vector<std::unique_ptr<QueryWorkers>> idle_;
};

}  // namespace mocapdb::db
