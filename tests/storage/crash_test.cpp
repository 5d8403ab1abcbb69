// A child process killed with SIGKILL in the middle of a write loop leaves a
// database that opens and holds exactly the committed transactions.
#include <doctest/doctest.h>

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <random>
#include <thread>

#include "storage/keys.h"
#include "storage_test_util.h"

using namespace mocapdb::storage;
using namespace mocapdb::storage::testutil;
using mocapdb::Status;
using mocapdb::testing::TempDir;

namespace {

constexpr int kRowsPerTxn = 4;

std::string row_value(uint64_t txn, int row) {
  size_t size = 500 + (txn * 7919 + static_cast<uint64_t>(row) * 104729) % 40000;  // some overflow pages
  return std::string(size, static_cast<char>('A' + (txn + static_cast<uint64_t>(row)) % 26));
}

std::string row_key(uint64_t txn, int row) {
  std::string k = encode_u64(txn);
  append_u32(k, static_cast<uint32_t>(row));
  return k;
}

// Child: commit transactions forever, reporting each committed number on
// the pipe. Each transaction writes kRowsPerTxn rows and the counter.
[[noreturn]] void writer_child(const std::filesystem::path& file, int report_fd, bool sync) {
  EnvOptions o;
  o.no_sync = !sync;
  o.initial_map_size = 1 << 20;  // growth happens during the trials too
  auto env = Environment::open(file, o);
  if (!env.ok()) ::_exit(10);
  auto rows = (*env)->table("rows");
  auto meta = (*env)->table("meta");
  if (!rows.ok() || !meta.ok()) ::_exit(11);
  uint64_t next = 0;
  {
    auto txn = (*env)->begin_read();
    if (!txn.ok()) ::_exit(12);
    if (auto c = txn->get(*meta, "committed"); c.ok()) next = *decode_u64(*c);
  }
  for (;; ++next) {
    Status s = (*env)->write([&](WriteTxn& w) {
      for (int r = 0; r < kRowsPerTxn; ++r) MOCAPDB_RETURN_IF_ERROR(w.put(*rows, row_key(next, r), row_value(next, r)));
      return w.put(*meta, "committed", encode_u64(next + 1));
    });
    if (!s.ok()) ::_exit(13);
    uint64_t done = next + 1;
    if (::write(report_fd, &done, sizeof done) != sizeof done) ::_exit(14);
  }
}

// Reads every report available on fd; returns the highest.
uint64_t drain_reports(int fd, uint64_t highest) {
  uint64_t v;
  while (::read(fd, &v, sizeof v) == static_cast<ssize_t>(sizeof v)) highest = std::max(highest, v);
  return highest;
}

// After the kill: the counter says `committed`, and exactly the rows of
// transactions [0, committed) are present, each byte-identical.
void check_database(const std::filesystem::path& file, uint64_t reported, unsigned seed, int trial) {
  auto env = Environment::open(file, fast_options());
  REQUIRE_MESSAGE(env.ok(), "seed " << seed << " trial " << trial << ": " << env.status().ToString());
  Table rows = open_table(**env, "rows");
  Table meta = open_table(**env, "meta");
  auto txn = (*env)->begin_read();
  REQUIRE(txn.ok());
  uint64_t committed = 0;
  if (auto c = txn->get(meta, "committed"); c.ok()) committed = *decode_u64(*c);
  // Every commit that was reported is there; at most one more (killed after
  // its commit, before its report).
  CHECK_MESSAGE(committed >= reported, "seed " << seed << " trial " << trial);
  CHECK_MESSAGE(committed <= reported + 1, "seed " << seed << " trial " << trial);
  CHECK(*txn->entries(rows) == committed * kRowsPerTxn);
  Cursor c = txn->cursor(rows);
  uint64_t n = 0;
  for (bool ok = c.first(); ok; ok = c.next(), ++n) {
    uint64_t t = n / kRowsPerTxn;
    int r = static_cast<int>(n % kRowsPerTxn);
    if (c.key() != row_key(t, r) || c.value() != row_value(t, r)) {
      FAIL_CHECK("seed " << seed << " trial " << trial << ": row " << n << " differs");
      break;
    }
  }
  CHECK(c.status().ok());
  CHECK(n == committed * kRowsPerTxn);
}

}  // namespace

TEST_CASE("SIGKILL during a write loop: the database opens with exactly the committed transactions") {
  const char* env_trials = std::getenv("MOCAPDB_CRASH_TRIALS");
  const int trials = env_trials ? std::atoi(env_trials) : 20;
  const unsigned seed = std::random_device{}();
  MESSAGE("crash trials: " << trials << ", seed " << seed);
  std::mt19937 rng(seed);
  TempDir dir;
  auto file = dir / "crash.mdb";
  uint64_t reported = 0;
  for (int trial = 0; trial < trials; ++trial) {
    int fds[2];
    REQUIRE(::pipe(fds) == 0);
    pid_t child = ::fork();
    REQUIRE(child >= 0);
    if (child == 0) {
      ::close(fds[0]);
      writer_child(file, fds[1], trial % 2 == 0);
    }
    ::close(fds[1]);
    // Let it commit a random number of transactions, then kill it at a
    // random moment (often in the middle of a transaction or commit).
    const int wait_for = 1 + static_cast<int>(rng() % 30);
    for (int got = 0; got < wait_for;) {
      uint64_t v;
      ssize_t n = ::read(fds[0], &v, sizeof v);
      if (n != static_cast<ssize_t>(sizeof v)) break;  // child died early
      reported = std::max(reported, v);
      ++got;
    }
    std::this_thread::sleep_for(std::chrono::microseconds(rng() % 3000));
    ::kill(child, SIGKILL);
    int status = 0;
    REQUIRE(::waitpid(child, &status, 0) == child);
    REQUIRE_MESSAGE(WIFSIGNALED(status), "child exited with " << WEXITSTATUS(status) << " (seed " << seed << ")");
    ::fcntl(fds[0], F_SETFL, O_NONBLOCK);
    reported = drain_reports(fds[0], reported);
    ::close(fds[0]);
    check_database(file, reported, seed, trial);
    // The next trial continues from what is committed.
    auto env = Environment::open(file, fast_options());
    REQUIRE(env.ok());
    Table meta = open_table(**env, "meta");
    auto txn = (*env)->begin_read();
    if (auto c = txn->get(meta, "committed"); c.ok()) reported = *decode_u64(*c);
  }
  CHECK(reported > 0);
}

TEST_CASE("MOCAPDB_FAULT=kill_before_commit=N: the process dies with N commits durable") {
  TempDir dir;
  auto file = dir / "db";
  int fds[2];
  REQUIRE(::pipe(fds) == 0);
  pid_t child = ::fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    ::close(fds[0]);
    ::setenv("MOCAPDB_FAULT", "kill_before_commit=5", 1);
    writer_child(file, fds[1], true);
  }
  ::close(fds[1]);
  int status = 0;
  REQUIRE(::waitpid(child, &status, 0) == child);
  CHECK(WIFSIGNALED(status));
  CHECK(WTERMSIG(status) == SIGKILL);
  uint64_t reported = drain_reports(fds[0], 0);
  ::close(fds[0]);
  CHECK(reported == 5);
  check_database(file, 5, 0, 0);
}
