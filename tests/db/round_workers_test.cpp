// RoundWorkers / QueryWorkerPool: every item of every round runs exactly once
// on a valid worker, rounds do not overlap, and concurrent queries lease
// distinct worker sets. Named "concurrency: ..." so the TSan job runs them.
#include <doctest/doctest.h>

#include <atomic>
#include <stdexcept>
#include <string>
#include <set>
#include <thread>
#include <vector>

#include "engine/db/round_workers.h"

using mocapdb::db::QueryWorkerPool;
using mocapdb::db::RoundWorkers;

TEST_CASE("concurrency: round workers run every item of every round once, on a valid worker") {
  for (int threads : {1, 2, 3, 5}) {
    CAPTURE(threads);
    RoundWorkers workers(threads);
    CHECK(workers.size() == static_cast<size_t>(threads));
    std::vector<int> seen;
    std::vector<size_t> worker_of;
    uint64_t rounds_checked = 0;
    for (size_t round = 0; round < 400; ++round) {
      const size_t count = round % 19;  // 0, 1 (run inline) and wider rounds
      seen.assign(count, 0);
      worker_of.assign(count, 99);
      workers.run(count, [&](size_t item, size_t w) {
        ++seen[item];  // distinct items: no two workers touch one slot
        worker_of[item] = w;
      });
      for (size_t i = 0; i < count; ++i) {
        CHECK(seen[i] == 1);
        CHECK(worker_of[i] < workers.size());
      }
      ++rounds_checked;
    }
    CHECK(rounds_checked == 400);
  }
}

TEST_CASE("concurrency: the worker pool leases distinct sets to concurrent queries and reuses them") {
  QueryWorkerPool pool;
  const mocapdb::db::QueryWorkers* first = nullptr;
  {
    auto a = pool.acquire(2);
    auto b = pool.acquire(2);
    CHECK(a.get() != b.get());
    CHECK(a->workers.size() == 2);
    CHECK(a->scratch.size() == 2);
    first = a.get();
  }
  {
    auto again = pool.acquire(2);  // an idle set comes back
    auto other = pool.acquire(2);
    CHECK((again.get() == first || other.get() == first));
    auto one = pool.acquire(1);
    CHECK(one->workers.size() == 1);
  }
  std::atomic<uint64_t> total{0};
  std::vector<std::thread> queries;
  for (int q = 0; q < 4; ++q)
    queries.emplace_back([&] {
      for (int rep = 0; rep < 50; ++rep) {
        auto lease = pool.acquire(2);
        std::vector<uint64_t> partial(lease->workers.size(), 0);
        lease->workers.run(16, [&](size_t item, size_t w) { partial[w] += item + 1; });
        uint64_t sum = 0;
        for (uint64_t p : partial) sum += p;
        CHECK(sum == 136);  // 1 + ... + 16
        total += sum;
      }
    });
  for (auto& t : queries) t.join();
  CHECK(total == 4u * 50u * 136u);
}

TEST_CASE("concurrency: an exception in a round reaches the caller and the workers stay usable") {
  for (int threads : {1, 3}) {
    CAPTURE(threads);
    RoundWorkers workers(threads);
    for (int rep = 0; rep < 20; ++rep) {
      std::atomic<int> ran{0};
      bool thrown = false;
      try {
        workers.run(40, [&](size_t item, size_t) {
          ++ran;
          if (item == 7) throw std::runtime_error("item 7");
        });
      } catch (const std::runtime_error& e) {
        thrown = std::string(e.what()) == "item 7";
      }
      CHECK(thrown);
      CHECK(ran.load() >= 8);  // items up to 7 ran; the rest may be skipped
      std::vector<int> seen(30, 0);
      workers.run(30, [&](size_t item, size_t) { ++seen[item]; });
      for (int v : seen) CHECK(v == 1);
    }
  }
  RoundWorkers huge(1 << 20);  // clamped, not a million threads
  CHECK(huge.size() == static_cast<size_t>(RoundWorkers::kMaxThreads));
}
