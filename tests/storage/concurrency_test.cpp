// Readers (threads and a second process) see consistent snapshots while a
// writer commits and the map grows; stale reader slots are cleared.
#include <doctest/doctest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <fstream>
#include <thread>
#include <vector>

#include "storage/keys.h"
#include "storage_test_util.h"

using namespace mocapdb::storage;
using namespace mocapdb::storage::testutil;
using mocapdb::Status;
using mocapdb::testing::TempDir;

namespace {

constexpr size_t kValueSize = 3000;

// One commit: items[n] plus counter = n + 1.
Status write_item(Environment& env, Table items, Table meta, uint64_t n) {
  return env.write([&](WriteTxn& w) {
    MOCAPDB_RETURN_IF_ERROR(w.put(items, encode_u64(n), std::string(kValueSize, static_cast<char>('a' + n % 26))));
    return w.put(meta, "count", encode_u64(n + 1));
  });
}

// Checks one snapshot: the counter agrees with the rows. Returns the count
// seen, or -1 (and a message) on an inconsistency.
int64_t check_snapshot(const Environment& env, Table items, Table meta, std::string& problem) {
  auto txn = env.begin_read();
  if (!txn.ok()) {
    problem = txn.status().ToString();
    return -1;
  }
  uint64_t count = 0;
  if (auto c = txn->get(meta, "count"); c.ok()) count = *decode_u64(*c);
  auto entries = txn->entries(items);
  if (!entries.ok() || *entries != count) {
    problem = "counter " + std::to_string(count) + " but " + std::to_string(entries.ok() ? *entries : 0) + " rows";
    return -1;
  }
  Cursor cur = txn->cursor(items);
  uint64_t expect = 0;
  for (bool ok = cur.first(); ok; ok = cur.next(), ++expect) {
    if (*decode_u64(cur.key()) != expect || cur.value().size() != kValueSize ||
        cur.value()[0] != static_cast<char>('a' + expect % 26)) {
      problem = "row " + std::to_string(expect) + " wrong";
      return -1;
    }
  }
  if (!cur.status().ok() || expect != count) {
    problem = "cursor saw " + std::to_string(expect) + " rows: " + cur.status().ToString();
    return -1;
  }
  return static_cast<int64_t>(count);
}

}  // namespace

TEST_CASE("reader threads see consistent, advancing snapshots while the writer grows the map") {
  TempDir dir;
  EnvOptions o = fast_options();
  o.initial_map_size = 256 << 10;
  auto env = open_env(dir / "db", o);
  Table items = open_table(*env, "items");
  Table meta = open_table(*env, "meta");
  constexpr uint64_t kItems = 1500;
  std::atomic<bool> done{false};
  std::atomic<int> failures{0};
  std::atomic<uint64_t> snapshots{0};
  std::vector<std::string> problems(3);
  std::vector<std::thread> readers;
  for (int r = 0; r < 3; ++r) {
    readers.emplace_back([&, r] {
      int64_t last = 0;
      while (!done.load()) {
        int64_t seen = check_snapshot(*env, items, meta, problems[r]);
        if (seen < last) {
          problems[r] = "snapshot went backwards";
          seen = -1;
        }
        if (seen < 0) {
          failures.fetch_add(1);
          return;
        }
        last = seen;
        snapshots.fetch_add(1);
      }
    });
  }
  Status writer_status;
  for (uint64_t n = 0; n < kItems && writer_status.ok(); ++n) writer_status = write_item(*env, items, meta, n);
  done.store(true);
  for (auto& t : readers) t.join();
  CHECK_MESSAGE(writer_status.ok(), writer_status.ToString());
  for (const auto& p : problems) CHECK_MESSAGE(p.empty(), p);
  CHECK(failures.load() == 0);
  CHECK(snapshots.load() > 0);
  CHECK(env->map_size() > (256u << 10));  // growth happened beside the readers
  std::string problem;
  CHECK(check_snapshot(*env, items, meta, problem) == static_cast<int64_t>(kItems));
}

TEST_CASE("a long-lived snapshot keeps its view across commits") {
  TempDir dir;
  auto env = open_env(dir / "db");
  Table items = open_table(*env, "items");
  Table meta = open_table(*env, "meta");
  REQUIRE(write_item(*env, items, meta, 0).ok());
  auto old = env->begin_read();
  REQUIRE(old.ok());
  for (uint64_t n = 1; n < 20; ++n) REQUIRE(write_item(*env, items, meta, n).ok());
  CHECK(*decode_u64(*old->get(meta, "count")) == 1);
  CHECK(*old->entries(items) == 1);
  auto fresh = env->begin_read();
  CHECK(*fresh->entries(items) == 20);
  CHECK(fresh->snapshot_id() > old->snapshot_id());
}

TEST_CASE("growth needed while this thread holds a reader: a clear error, not a deadlock") {
  TempDir dir;
  EnvOptions o = fast_options();
  o.initial_map_size = 256 << 10;
  auto env = open_env(dir / "db", o);
  Table items = open_table(*env, "items");
  auto reader = env->begin_read();
  REQUIRE(reader.ok());
  Status s = env->write([&](WriteTxn& w) { return w.put(items, "big", std::string(1 << 20, 'x')); });
  CHECK(s.code() == mocapdb::Status::Code::kFailedPrecondition);
  reader->end();
  CHECK(env->write([&](WriteTxn& w) { return w.put(items, "big", std::string(1 << 20, 'x')); }).ok());
}

TEST_CASE("a reader process sees consistent snapshots while this process writes") {
  TempDir dir;
  auto file = dir / "db";
  EnvOptions o = fast_options();
  o.initial_map_size = 256 << 10;
  auto env = open_env(file, o);
  Table items = open_table(*env, "items");
  Table meta = open_table(*env, "meta");
  REQUIRE(write_item(*env, items, meta, 0).ok());
  int ready[2];
  REQUIRE(::pipe(ready) == 0);
  pid_t child = ::fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    // Child: its own read-only Environment; exit code 0 = all snapshots good.
    ::close(ready[0]);
    EnvOptions ro;
    ro.read_only = true;
    auto cenv = Environment::open(file, ro);
    if (!cenv.ok()) ::_exit(10);
    auto ci = (*cenv)->table("items");
    auto cm = (*cenv)->table("meta");
    if (!ci.ok() || !cm.ok()) ::_exit(11);
    (void)!::write(ready[1], "r", 1);
    std::string problem;
    int64_t last = 0;
    while (last < 800) {
      int64_t seen = check_snapshot(**cenv, *ci, *cm, problem);
      if (seen < last) ::_exit(12);
      last = seen;
    }
    ::_exit(0);
  }
  ::close(ready[1]);
  char byte;
  REQUIRE(::read(ready[0], &byte, 1) == 1);
  ::close(ready[0]);
  for (uint64_t n = 1; n <= 800; ++n) REQUIRE(write_item(*env, items, meta, n).ok());
  int status = 0;
  REQUIRE(::waitpid(child, &status, 0) == child);
  CHECK(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  CHECK(env->map_size() > (256u << 10));
}

TEST_CASE("the meta-page check never refuses a file another process is committing to") {
  TempDir dir;
  auto file = dir / "db";
  auto env = open_env(file, fast_options());  // no_sync: commits as fast as LMDB makes them
  Table items = open_table(*env, "items");
  Table meta = open_table(*env, "meta");
  REQUIRE(write_item(*env, items, meta, 0).ok());
  int ready[2];
  REQUIRE(::pipe(ready) == 0);
  pid_t child = ::fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    // Child: checks the file as every open does, until the parent's commits end; exit 0 = never refused.
    ::close(ready[0]);
    (void)!::write(ready[1], "r", 1);
    for (int i = 0; i < 20000; ++i) {
      if (!check_meta_pages(file).ok()) ::_exit(20);
      if (std::filesystem::exists(dir / "done")) ::_exit(0);
    }
    ::_exit(0);
  }
  ::close(ready[1]);
  char byte;
  REQUIRE(::read(ready[0], &byte, 1) == 1);
  ::close(ready[0]);
  for (uint64_t n = 1; n <= 1500; ++n) REQUIRE(write_item(*env, items, meta, n).ok());
  { std::ofstream(dir / "done") << "1"; }
  int status = 0;
  REQUIRE(::waitpid(child, &status, 0) == child);
  CHECK(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  CHECK(check_meta_pages(file).ok());
}

TEST_CASE("reader slots of a killed process are cleared") {
  TempDir dir;
  auto file = dir / "db";
  auto env = open_env(file);
  Table items = open_table(*env, "items");
  REQUIRE(env->write([&](WriteTxn& w) { return w.put(items, "k", "v"); }).ok());
  int ready[2];
  REQUIRE(::pipe(ready) == 0);
  pid_t child = ::fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    auto cenv = Environment::open(file, fast_options());
    if (!cenv.ok()) ::_exit(10);
    auto txn = (*cenv)->begin_read();  // holds a reader slot
    (void)!::write(ready[1], "r", 1);
    ::pause();
    ::_exit(0);
  }
  char byte;
  REQUIRE(::read(ready[0], &byte, 1) == 1);
  ::close(ready[0]);
  ::close(ready[1]);
  CHECK(env->stats()->readers_used >= 1);
  ::kill(child, SIGKILL);
  int status = 0;
  REQUIRE(::waitpid(child, &status, 0) == child);
  auto cleared = env->clear_stale_readers();
  REQUIRE(cleared.ok());
  CHECK(*cleared == 1);
  CHECK(env->stats()->readers_used == 0);
}
