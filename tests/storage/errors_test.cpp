// The one LMDB-code-to-Status mapping, and limits reported as values.
#include <doctest/doctest.h>

#include <lmdb.h>
#include <sys/stat.h>

#include <cerrno>
#include <vector>

#include "storage/lmdb_status.h"
#include "storage_test_util.h"

using namespace mocapdb::storage;
using namespace mocapdb::storage::testutil;
using mocapdb::Status;
using mocapdb::testing::TempDir;

TEST_CASE("lmdb_status maps every LMDB code once, keeping mdb_strerror's text") {
  using C = Status::Code;
  struct Case { int rc; C code; };
  const std::vector<Case> cases = {
      {MDB_SUCCESS, C::kOk}, {MDB_NOTFOUND, C::kNotFound}, {MDB_KEYEXIST, C::kAlreadyExists},
      {MDB_CORRUPTED, C::kCorruption}, {MDB_PAGE_NOTFOUND, C::kCorruption}, {MDB_INVALID, C::kCorruption},
      {MDB_VERSION_MISMATCH, C::kNotSupported}, {MDB_MAP_FULL, C::kResourceExhausted},
      {MDB_READERS_FULL, C::kResourceExhausted}, {MDB_DBS_FULL, C::kResourceExhausted},
      {MDB_TXN_FULL, C::kResourceExhausted}, {ENOSPC, C::kResourceExhausted},
      {MDB_BAD_VALSIZE, C::kInvalidArgument}, {MDB_INCOMPATIBLE, C::kInvalidArgument},
      {EINVAL, C::kInvalidArgument}, {MDB_BAD_TXN, C::kFailedPrecondition}, {EAGAIN, C::kBusy},
      {ENOENT, C::kNotFound}, {EACCES, C::kIOError}, {EIO, C::kIOError}, {MDB_PANIC, C::kIOError},
  };
  for (const Case& c : cases) {
    Status s = lmdb_status(c.rc, "ctx");
    CHECK_MESSAGE(s.code() == c.code, "rc " << c.rc);
    if (c.rc != 0) CHECK(s.message() == std::string("ctx: ") + mdb_strerror(c.rc));
  }
}

TEST_CASE("running out of reader slots is ResourceExhausted, and slots come back") {
  TempDir dir;
  EnvOptions o = fast_options();
  o.max_readers = 2;
  auto env = open_env(dir / "db", o);
  auto r1 = env->begin_read();
  auto r2 = env->begin_read();
  REQUIRE(r1.ok());
  REQUIRE(r2.ok());
  auto r3 = env->begin_read();
  CHECK(r3.status().code() == Status::Code::kResourceExhausted);
  r1->end();
  CHECK(env->begin_read().ok());
}

TEST_CASE("a directory given as the database file is refused before LMDB leaves a lock file beside it") {
  TempDir dir;
  const auto folder = dir / "db.mocapdb";
  std::filesystem::create_directory(folder);
  EnvOptions o;
  o.create_if_missing = true;
  auto env = Environment::open(folder, o);
  REQUIRE_FALSE(env.ok());
  CHECK(env.status().IsInvalidArgument());
  CHECK(env.status().message() == folder.string() + ": is a directory, not a database file");
  CHECK_FALSE(std::filesystem::exists(folder.string() + "-lock"));
  const auto fifo = dir / "fifo.mocapdb";  // LMDB would wait on it forever
  REQUIRE(::mkfifo(fifo.c_str(), 0600) == 0);
  auto on_fifo = Environment::open(fifo, o);
  REQUIRE_FALSE(on_fifo.ok());
  CHECK(on_fifo.status().message().find("not a regular file") != std::string::npos);
  CHECK_FALSE(std::filesystem::exists(fifo.string() + "-lock"));
}
