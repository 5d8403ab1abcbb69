#include <doctest/doctest.h>

#include <atomic>
#include <new>
#include <stdexcept>
#include <thread>

#include "engine/core/worker_threads.h"

using namespace mocapdb;

TEST_CASE("run_worker_threads: every worker runs, worker 0 on the calling thread") {
  std::atomic<int> ran{0};
  std::atomic<bool> zero_here{false};
  const auto caller = std::this_thread::get_id();
  run_worker_threads(4, [&](int w) {
    ++ran;
    if (w == 0) zero_here = std::this_thread::get_id() == caller;
  });
  CHECK(ran == 4);
  CHECK(zero_here);
  run_worker_threads(0, [&](int) { ++ran; });  // n < 1: the caller's worker still runs
  CHECK(ran == 5);
}

TEST_CASE("run_worker_threads: an exception on a started thread reaches the caller after all workers ended") {
  std::atomic<int> finished{0};
  bool caught = false;
  try {
    run_worker_threads(3, [&](int w) {
      if (w == 2) throw std::bad_alloc();  // on a thread: would end the process if it escaped
      ++finished;
    });
  } catch (const std::bad_alloc&) {
    caught = true;
  }
  CHECK(caught);
  CHECK(finished == 2);
  CHECK_THROWS_AS(run_worker_threads(2, [](int w) {
                    if (w == 0) throw std::runtime_error("caller's own");
                  }),
                  std::runtime_error);
}
