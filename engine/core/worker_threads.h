// Worker threads for one parallel step (import's parsing, build's embedding
// and hub radii, the embedding's parallel_for).
#pragma once

#include <cstddef>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace mocapdb {

// Runs worker(w) for w in [0, n): w = 0 on the calling thread, the others
// on threads started here, fewer when the system refuses one (the workers
// must share their items through a counter of the caller's, so that fewer
// still do all the work). No exception escapes a thread, which would end
// the host process: the first one thrown by any worker (bad_alloc, say) is
// rethrown on the calling thread once every worker has returned.
template <typename Worker>
void run_worker_threads(int n, Worker&& worker) {
  std::exception_ptr failure;
  std::mutex failure_mu;
  auto guarded = [&](int w) {
    try {
      worker(w);
    } catch (...) {
      std::lock_guard<std::mutex> lock(failure_mu);
      if (!failure) failure = std::current_exception();
    }
  };
  std::vector<std::thread> pool;
  for (int w = 1; w < n; ++w) {
    try {
      pool.emplace_back(guarded, w);
    } catch (...) {  // no thread to be had (EAGAIN), or no room to note one: the started ones do the work
      break;
    }
  }
  guarded(0);
  for (auto& t : pool) t.join();
  if (failure) std::rethrow_exception(failure);
}

}  // namespace mocapdb
