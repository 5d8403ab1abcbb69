// Minimal fork-join helper for the embed kernels: runs fn over [0, count) in
// chunks on up to `threads` std::threads (the caller's thread is one of them).
//
// Thread-safety: fn is called concurrently from several threads with disjoint
// chunks; it must only write to state owned by its chunk or by its worker id.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <thread>

#include "engine/core/worker_threads.h"

namespace mocapdb::embed {

// 0 means "all hardware threads"; never less than 1.
inline int resolve_threads(int requested) {
  if (requested > 0) return requested;
  unsigned hw = std::thread::hardware_concurrency();
  return hw == 0 ? 1 : static_cast<int>(hw);
}

// Calls fn(begin, end, worker) for consecutive chunks of at most `chunk`
// items; worker is in [0, workers) where workers = min(threads, chunks).
// Returns the number of workers used so callers can size per-worker scratch
// beforehand with worker_count(). A thread that cannot be started leaves its
// chunks to the workers running (same results, fewer threads). An exception
// of fn reaches the caller once every worker has returned (run_worker_threads).
inline size_t worker_count(size_t count, size_t chunk, int threads) {
  size_t chunks = (count + chunk - 1) / chunk;
  return std::max<size_t>(1, std::min<size_t>(chunks, static_cast<size_t>(resolve_threads(threads))));
}

template <typename Fn>
void parallel_for(size_t count, size_t chunk, int threads, Fn&& fn) {
  if (count == 0) return;
  chunk = std::max<size_t>(1, chunk);
  const size_t workers = worker_count(count, chunk, threads);
  std::atomic<size_t> next{0};
  auto run = [&](size_t worker) {
    for (;;) {
      size_t begin = next.fetch_add(chunk);
      if (begin >= count) return;
      fn(begin, std::min(count, begin + chunk), worker);
    }
  };
  run_worker_threads(static_cast<int>(workers), [&](int w) { run(static_cast<size_t>(w)); });
}

}  // namespace mocapdb::embed
