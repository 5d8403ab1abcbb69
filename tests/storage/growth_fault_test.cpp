// Map growth and fault injection: no MAP_FULL is ever visible while the
// map may grow, and failed or retried transactions leave nothing half done.
#include <doctest/doctest.h>

#include <cstdlib>

#include "storage/keys.h"
#include "storage_test_util.h"

using namespace mocapdb::storage;
using namespace mocapdb::storage::testutil;
using mocapdb::Status;
using mocapdb::testing::TempDir;

namespace {

std::string value_for(uint64_t i, size_t size) {
  std::string v(size, '\0');
  for (size_t j = 0; j < size; ++j) v[j] = static_cast<char>((i * 131 + j * 7) & 0xff);
  return v;
}

// Counts puts and commits; fails or reports a full map where told to.
struct CountingFaults : FaultInjector {
  int puts = 0;
  int commits_attempted = 0;
  int map_full_at = -1;       // put number (1-based) that reports a full map, once
  bool fail_commit = false;
  Status put_error;           // returned by every put when set
  bool simulate_map_full(std::string_view) override { return ++puts == map_full_at; }
  Status before_put(std::string_view) override { return put_error; }
  Status before_commit() override {
    ++commits_attempted;
    return fail_commit ? Status::IOError("injected: disk on fire") : Status::OK();
  }
};

}  // namespace

TEST_CASE("a 1 MiB map grows to hold 50 MiB without any visible error") {
  TempDir dir;
  EnvOptions o = fast_options();
  o.initial_map_size = 1 << 20;
  auto env = open_env(dir / "db", o);
  Table t = open_table(*env, "blobs");
  CHECK(env->map_size() == (1u << 20));
  // One transaction several times larger than the whole current map.
  Status big = env->write([&](WriteTxn& w) { return w.put(t, "big", value_for(7, 5 << 20)); });
  REQUIRE_MESSAGE(big.ok(), big.ToString());
  CHECK(env->map_size() >= (8u << 20));
  // 50 transactions of 1 MiB (one 1 MiB transaction alone does not fit at first).
  for (uint64_t i = 0; i < 50; ++i) {
    Status s = env->write([&](WriteTxn& w) {
      for (uint64_t j = 0; j < 16; ++j) MOCAPDB_RETURN_IF_ERROR(w.put(t, encode_u64(i * 16 + j), value_for(i * 16 + j, 65536)));
      return Status::OK();
    });
    REQUIRE_MESSAGE(s.ok(), "txn " << i << ": " << s.ToString());
  }
  auto txn = env->begin_read();
  CHECK(*txn->entries(t) == 50 * 16 + 1);
  for (uint64_t k = 0; k < 800; k += 37) CHECK(*txn->get(t, encode_u64(k)) == value_for(k, 65536));
  CHECK(*txn->get(t, "big") == value_for(7, 5 << 20));
  txn->end();
  env.reset();
  // The grown size is recorded in the file and kept on reopening.
  auto reopened = open_env(dir / "db", o);
  CHECK(reopened->map_size() >= 50ull << 20);
}

TEST_CASE("max_map_size stops growth with ResourceExhausted and nothing written") {
  TempDir dir;
  EnvOptions o = fast_options();
  o.initial_map_size = 1 << 20;
  o.max_map_size = 4 << 20;
  auto env = open_env(dir / "db", o);
  Table t = open_table(*env, "t");
  REQUIRE(env->write([&](WriteTxn& w) { return w.put(t, "small", "ok"); }).ok());
  Status s = env->write([&](WriteTxn& w) {
    for (uint64_t j = 0; j < 100; ++j) MOCAPDB_RETURN_IF_ERROR(w.put(t, encode_u64(j), value_for(j, 65536)));
    return Status::OK();
  });
  CHECK(s.code() == Status::Code::kResourceExhausted);
  CHECK(s.message().find("max_map_size") != std::string::npos);
  CHECK(env->map_size() == (4u << 20));
  auto txn = env->begin_read();
  CHECK(*txn->entries(t) == 1);
  txn->end();
  // Still usable afterwards.
  CHECK(env->write([&](WriteTxn& w) { return w.put(t, "after", "ok"); }).ok());
}

TEST_CASE("a failed commit leaves nothing visible") {
  TempDir dir;
  CountingFaults faults;
  EnvOptions o = fast_options();
  o.faults = &faults;
  auto env = open_env(dir / "db", o);
  Table t = open_table(*env, "t");
  REQUIRE(env->write([&](WriteTxn& w) { return w.put(t, "kept", "1"); }).ok());
  faults.fail_commit = true;
  Status s = env->write([&](WriteTxn& w) {
    MOCAPDB_RETURN_IF_ERROR(w.put(t, "lost1", "x"));
    MOCAPDB_RETURN_IF_ERROR(w.del(t, "kept"));
    return w.put(t, "lost2", "y");
  });
  CHECK(s.code() == Status::Code::kIOError);
  CHECK(s.message().find("disk on fire") != std::string::npos);
  faults.fail_commit = false;
  CHECK(get_or(*env, t, "kept") == "1");
  CHECK(get_or(*env, t, "lost1") == "<missing>");
  CHECK(get_or(*env, t, "lost2") == "<missing>");
  env.reset();
  auto reopened = open_env(dir / "db");
  Table t2 = open_table(*reopened, "t");
  CHECK(get_or(*reopened, t2, "kept") == "1");
  CHECK(get_or(*reopened, t2, "lost1") == "<missing>");
}

TEST_CASE("MAP_FULL on the Nth put: the map grows, fn reruns, the data is there once") {
  TempDir dir;
  CountingFaults faults;
  faults.map_full_at = 5;
  EnvOptions o = fast_options();
  o.faults = &faults;
  auto env = open_env(dir / "db", o);
  Table t = open_table(*env, "dup", TableFlags::kDupSort);
  uint64_t size_before = env->map_size();
  int runs = 0;
  Status s = env->write([&](WriteTxn& w) {
    ++runs;
    for (uint64_t i = 0; i < 10; ++i) MOCAPDB_RETURN_IF_ERROR(w.put(t, "set", encode_u64(i)));
    return Status::OK();
  });
  REQUIRE_MESSAGE(s.ok(), s.ToString());
  CHECK(runs == 2);
  CHECK(env->map_size() == 2 * size_before);
  CHECK(faults.commits_attempted == 1);
  auto txn = env->begin_read();
  CHECK(*txn->entries(t) == 10);  // the first, aborted run left nothing behind
}

TEST_CASE("a full map is retried even if fn swallows the error") {
  TempDir dir;
  CountingFaults faults;
  faults.map_full_at = 1;
  EnvOptions o = fast_options();
  o.faults = &faults;
  auto env = open_env(dir / "db", o);
  Table t = open_table(*env, "t");
  int runs = 0;
  Status s = env->write([&](WriteTxn& w) {
    ++runs;
    (void)w.put(t, "a", "1");
    CHECK((runs == 1) == w.map_full());
    return w.put(t, "b", "2").ok() || runs == 1 ? Status::OK() : Status::Aborted("b failed");
  });
  CHECK(s.ok());
  CHECK(runs == 2);
  CHECK(get_or(*env, t, "a") == "1");
  CHECK(get_or(*env, t, "b") == "2");
}

TEST_CASE("before_put errors reach fn unchanged") {
  TempDir dir;
  CountingFaults faults;
  EnvOptions o = fast_options();
  o.faults = &faults;
  auto env = open_env(dir / "db", o);
  Table t = open_table(*env, "t");
  faults.put_error = Status::IOError("injected write error");
  Status s = env->write([&](WriteTxn& w) { return w.put(t, "a", "1"); });
  CHECK(s.code() == Status::Code::kIOError);
  faults.put_error = Status::OK();
  CHECK(get_or(*env, t, "a") == "<missing>");
}

TEST_CASE("ScriptedFaults parses MOCAPDB_FAULT scripts") {
  CHECK(ScriptedFaults::parse("").ok());
  CHECK(ScriptedFaults::parse("commit_fail_after=3").ok());
  CHECK(ScriptedFaults::parse("commit_fail_after=3,map_full_at_put=2,kill_after_commit=9").ok());
  for (const char* bad : {"commit_fail_after", "commit_fail_after=", "commit_fail_after=x",
                          "commit_fail_after=-1", "explode=1", "commit_fail_after=1,,"}) {
    auto r = ScriptedFaults::parse(bad);
    CHECK_MESSAGE(r.status().IsInvalidArgument(), bad);
  }
}

TEST_CASE("MOCAPDB_FAULT=commit_fail_after=N fails commits after the Nth") {
  TempDir dir;
  REQUIRE(::setenv("MOCAPDB_FAULT", "commit_fail_after=2,map_full_at_put=1", 1) == 0);
  auto env = Environment::open(dir / "db", fast_options());
  ::unsetenv("MOCAPDB_FAULT");
  REQUIRE_MESSAGE(env.ok(), env.status().ToString());
  Table t = open_table(**env, "t");  // table creation is not a write() commit
  uint64_t size = (*env)->map_size();
  CHECK((*env)->write([&](WriteTxn& w) { return w.put(t, "1", "a"); }).ok());
  CHECK((*env)->map_size() == 2 * size);  // the first put reported a full map
  CHECK((*env)->write([&](WriteTxn& w) { return w.put(t, "2", "b"); }).ok());
  Status third = (*env)->write([&](WriteTxn& w) { return w.put(t, "3", "c"); });
  CHECK(third.code() == Status::Code::kIOError);
  CHECK(get_or(**env, t, "2") == "b");
  CHECK(get_or(**env, t, "3") == "<missing>");
  REQUIRE(::setenv("MOCAPDB_FAULT", "bogus=1", 1) == 0);
  auto bad = Environment::open(dir / "other", fast_options());
  ::unsetenv("MOCAPDB_FAULT");
  CHECK(bad.status().IsInvalidArgument());
}
