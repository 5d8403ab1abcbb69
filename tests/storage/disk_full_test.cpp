// A full disk (simulated with RLIMIT_FSIZE in a child process) is a clear
// error, and the database keeps exactly the transactions that committed.
#include <doctest/doctest.h>

#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>

#include "storage/keys.h"
#include "storage_test_util.h"

using namespace mocapdb::storage;
using namespace mocapdb::storage::testutil;
using mocapdb::Status;
using mocapdb::testing::TempDir;

TEST_CASE("file size limit reached: ResourceExhausted, committed data intact, nothing half-written") {
  TempDir dir;
  auto file = dir / "db";
  int fds[2];
  REQUIRE(::pipe(fds) == 0);
  pid_t child = ::fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    ::close(fds[0]);
    ::signal(SIGXFSZ, SIG_IGN);  // writes past the limit then fail with EFBIG
    struct rlimit limit = {4 << 20, 4 << 20};
    if (::setrlimit(RLIMIT_FSIZE, &limit) != 0) ::_exit(20);
    EnvOptions o;  // durable commits
    o.initial_map_size = 1 << 20;
    auto env = Environment::open(file, o);
    if (!env.ok()) ::_exit(21);
    auto t = (*env)->table("rows");
    if (!t.ok()) ::_exit(22);
    for (uint64_t n = 0; n < 1000; ++n) {
      Status s = (*env)->write([&](WriteTxn& w) {
        for (uint64_t j = 0; j < 4; ++j) MOCAPDB_RETURN_IF_ERROR(w.put(*t, encode_u64(n * 4 + j), std::string(30000, 'r')));
        return Status::OK();
      });
      if (!s.ok()) {
        int code = s.code() == Status::Code::kResourceExhausted ? 0 : 23;
        if (code != 0) std::fprintf(stderr, "child: %s\n", s.ToString().c_str());
        (void)!::write(fds[1], &n, sizeof n);
        ::_exit(code);
      }
    }
    ::_exit(24);  // never ran out
  }
  ::close(fds[1]);
  int status = 0;
  REQUIRE(::waitpid(child, &status, 0) == child);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 0);
  uint64_t failed_at = 0;
  REQUIRE(::read(fds[0], &failed_at, sizeof failed_at) == sizeof failed_at);
  ::close(fds[0]);
  MESSAGE("write failed at transaction " << failed_at);
  CHECK(failed_at > 10);
  auto env = open_env(file);
  Table t = open_table(*env, "rows");
  auto txn = env->begin_read();
  REQUIRE(txn.ok());
  CHECK(*txn->entries(t) == failed_at * 4);
  Cursor c = txn->cursor(t);
  uint64_t n = 0;
  for (bool ok = c.first(); ok; ok = c.next(), ++n) {
    CHECK(*decode_u64(c.key()) == n);
    CHECK(c.value() == std::string(30000, 'r'));
  }
  CHECK(n == failed_at * 4);
}
