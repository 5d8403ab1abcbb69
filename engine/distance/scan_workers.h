// The exact scans' worker plumbing (internal to engine/distance): which
// sequences a scan visits, how many workers it runs, and how they share a
// k-th distance. Used by scan.cpp and subsequence.cpp.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <thread>
#include <vector>

#include "engine/core/worker_threads.h"
#include "engine/distance/scan.h"

namespace mocapdb::distance {

inline constexpr size_t kBlock = 16;  // candidates claimed per atomic fetch

inline std::vector<uint32_t> eligible_indices(const SequenceSet& set, const ScanOptions& o) {
  std::vector<uint32_t> out;
  out.reserve(set.size());
  for (size_t i = 0; i < set.size(); ++i) {
    if (o.mask != nullptr && (i >= o.mask->size() || (*o.mask)[i] == 0)) continue;
    if (set.id(i) == o.exclude_id) continue;
    out.push_back(static_cast<uint32_t>(i));
  }
  return out;
}

inline int thread_count(const ScanOptions& o, size_t work) {
  int t = o.threads > 0 ? o.threads : static_cast<int>(std::thread::hardware_concurrency());
  const size_t useful = (work + 63) / 64;  // not worth a thread below ~64 candidates
  return static_cast<int>(std::clamp<size_t>(useful, 1, static_cast<size_t>(std::max(t, 1))));
}

// Runs body(worker) for every worker in [0, n): through o.parallel_for when
// given, else on up to n threads started here (the calling thread is worker
// 0). Workers claim blocks from a shared counter, so if the system refuses
// a thread (or a worker starts late) the others still do all the work.
// An exception of a worker (bad_alloc) reaches the caller: from threads
// started here through run_worker_threads, through parallel_for as that
// hook rethrows.
template <typename Body>
void run_workers(const ScanOptions& o, int n, Body body) {
  if (o.parallel_for && n > 1) {
    o.parallel_for(static_cast<size_t>(n), [&](size_t w) { body(static_cast<int>(w)); });
    return;
  }
  run_worker_threads(n, body);
}

// Lowers `bound` to `value` if smaller (shared k-th distance across threads).
inline void lower_to(std::atomic<double>& bound, double value) {
  double cur = bound.load(std::memory_order_relaxed);
  while (value < cur && !bound.compare_exchange_weak(cur, value, std::memory_order_relaxed)) {
  }
}

}  // namespace mocapdb::distance
