// Read-only open: MDB_RDONLY on a file the process may not write.
#include <doctest/doctest.h>

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "storage/keys.h"
#include "storage_test_util.h"

using namespace mocapdb::storage;
using namespace mocapdb::storage::testutil;
using mocapdb::Status;
using mocapdb::testing::TempDir;

namespace {

void make_database(const std::filesystem::path& file) {
  auto env = open_env(file);
  Table t = open_table(*env, "clips");
  open_table(*env, "tags", TableFlags::kDupSort);
  REQUIRE(env->write([&](WriteTxn& w) {
    for (uint64_t i = 0; i < 100; ++i) MOCAPDB_RETURN_IF_ERROR(w.put(t, encode_u64(i), "clip" + std::to_string(i)));
    return Status::OK();
  }).ok());
}

EnvOptions read_only() {
  EnvOptions o;
  o.read_only = true;
  return o;
}

}  // namespace

TEST_CASE("read-only open of a read-only file reads everything and refuses writes") {
  TempDir dir;
  auto file = dir / "db";
  make_database(file);
  REQUIRE(::chmod(file.c_str(), 0444) == 0);
  if (::geteuid() != 0) {  // root ignores file modes
    CHECK(Environment::open(file, fast_options()).status().code() == Status::Code::kIOError);
  }
  auto env = open_env(file, read_only());
  CHECK(env->read_only());
  Table t = open_table(*env, "clips");
  CHECK(get_or(*env, t, encode_u64(42)) == "clip42");
  CHECK(env->table("tags", TableFlags::kDupSort).ok());
  CHECK(env->table("tags", TableFlags::kNone).status().IsInvalidArgument());
  CHECK(env->table("absent").status().IsNotFound());
  Status w = env->write([&](WriteTxn& txn) { return txn.put(t, "k", "v"); });
  CHECK(w.code() == Status::Code::kNotSupported);
  auto st = env->stats();
  REQUIRE(st.ok());
  CHECK(st->tables.size() == 2);
  CHECK(st->tables[0].entries == 100);
  CHECK(env->copy_compact(dir / "copy").ok());
  struct stat s;
  REQUIRE(::stat(file.c_str(), &s) == 0);
  CHECK((s.st_mode & 0777) == 0444);  // untouched
}

TEST_CASE("read-only open needs the file; no_lock reads without a lock file") {
  TempDir dir;
  CHECK(Environment::open(dir / "absent", read_only()).status().IsNotFound());
  CHECK(!std::filesystem::exists(dir / "absent"));
  auto file = dir / "db";
  make_database(file);
  std::filesystem::remove(file.string() + "-lock");
  EnvOptions o = read_only();
  o.no_lock = true;
  auto env = open_env(file, o);
  Table t = open_table(*env, "clips");
  CHECK(get_or(*env, t, encode_u64(7)) == "clip7");
  CHECK(!std::filesystem::exists(file.string() + "-lock"));
  CHECK(*env->clear_stale_readers() == 0);
}

TEST_CASE("a read-only reader sees a writer's later commits") {
  TempDir dir;
  auto file = dir / "db";
  make_database(file);
  auto env = open_env(file, read_only());
  Table t = open_table(*env, "clips");
  auto before = env->begin_read();
  REQUIRE(before.ok());
  // Two Environments of one file may not coexist in a process, so the
  // writer is a child process, writing while our snapshot is open.
  pid_t child = ::fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    auto wenv = Environment::open(file, fast_options());
    if (!wenv.ok()) ::_exit(10);
    auto wt = (*wenv)->table("clips");
    if (!wt.ok()) ::_exit(11);
    Status s = (*wenv)->write([&](WriteTxn& w) {
      for (uint64_t i = 1000; i < 3000; ++i) MOCAPDB_RETURN_IF_ERROR(w.put(*wt, encode_u64(i), std::string(2000, 'n')));
      return Status::OK();
    });
    ::_exit(s.ok() ? 0 : 12);
  }
  int status = 0;
  REQUIRE(::waitpid(child, &status, 0) == child);
  REQUIRE(WIFEXITED(status));
  REQUIRE(WEXITSTATUS(status) == 0);
  CHECK(before->get(t, encode_u64(1000)).status().IsNotFound());  // the old snapshot
  before->end();
  CHECK(get_or(*env, t, encode_u64(2999)) == std::string(2000, 'n'));
}
