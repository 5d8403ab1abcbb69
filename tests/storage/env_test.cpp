// Environment, transactions, cursors: round trips of every operation.
#include <doctest/doctest.h>

#include <sys/stat.h>
#include <unistd.h>

#include <fstream>
#include <map>
#include <random>

#include "storage/format.h"
#include "storage/keys.h"
#include "storage_test_util.h"

using namespace mocapdb::storage;
using namespace mocapdb::storage::testutil;
using mocapdb::Status;
using mocapdb::testing::TempDir;

TEST_CASE("put/get/del round trip and survive reopening") {
  TempDir dir;
  auto file = dir / "db.mdb";
  {
    auto env = open_env(file);
    Table t = open_table(*env, "clips");
    REQUIRE(env->write([&](WriteTxn& w) {
      MOCAPDB_RETURN_IF_ERROR(w.put(t, encode_u64(1), "one"));
      MOCAPDB_RETURN_IF_ERROR(w.put(t, encode_u64(2), "two"));
      MOCAPDB_RETURN_IF_ERROR(w.put(t, encode_u64(3), std::string(100000, 'z')));  // overflow pages
      CHECK(*w.get(t, encode_u64(2)) == "two");  // own writes visible
      return w.put(t, encode_u64(2), "TWO");      // overwrite
    }).ok());
    REQUIRE(env->write([&](WriteTxn& w) { return w.del(t, encode_u64(1)); }).ok());
    CHECK(env->write([&](WriteTxn& w) { return w.del(t, encode_u64(1)); }).IsNotFound());
  }
  CHECK(std::filesystem::exists(file));
  CHECK(std::filesystem::exists(file.string() + "-lock"));
  CHECK(std::filesystem::is_regular_file(file));  // one file, not a folder
  auto env = open_env(file);
  Table t = open_table(*env, "clips");
  CHECK(get_or(*env, t, encode_u64(1)) == "<missing>");
  CHECK(get_or(*env, t, encode_u64(2)) == "TWO");
  CHECK(get_or(*env, t, encode_u64(3)) == std::string(100000, 'z'));
  auto txn = env->begin_read();
  REQUIRE(txn.ok());
  auto missing = txn->get(t, encode_u64(99));
  CHECK(missing.status().IsNotFound());
  CHECK(missing.status().message().find("clips") != std::string::npos);
  CHECK(*txn->entries(t) == 2);
}

TEST_CASE("a file opened through a symbolic link keeps its lock file beside the target, which every process shares") {
  TempDir dir;
  std::filesystem::create_directories(dir / "real");
  const auto target = dir / "real" / "db.mdb";
  { auto env = open_env(target); }
  std::filesystem::create_symlink(target, dir / "link.mdb");
  std::filesystem::create_symlink("link.mdb", dir / "chain.mdb");  // relative, through another link
  std::filesystem::remove(target.string() + "-lock");
  for (const char* name : {"link.mdb", "chain.mdb"}) {
    auto env = open_env(dir / name);
    Table t = open_table(*env, "clips");
    REQUIRE(env->write([&](WriteTxn& w) { return w.put(t, encode_u64(1), name); }).ok());
    CHECK(env->path() == dir / name);  // messages keep the name given
  }
  CHECK(std::filesystem::exists(target.string() + "-lock"));
  CHECK_FALSE(std::filesystem::exists(dir / "link.mdb-lock"));  // before: a lock of its own, not the target's
  CHECK_FALSE(std::filesystem::exists(dir / "chain.mdb-lock"));
  auto env = open_env(target);
  CHECK(get_or(*env, open_table(*env, "clips"), encode_u64(1)) == "chain.mdb");
  // Through the link the file is already open in this process: the same file.
  CHECK(Environment::open(dir / "link.mdb", EnvOptions{}).status().code() == Status::Code::kBusy);
}

TEST_CASE("a file created through a symbolic link to a missing file has its lock beside the target") {
  TempDir dir;
  std::filesystem::create_directories(dir / "real");
  std::filesystem::create_symlink(dir / "real" / "new.mdb", dir / "link.mdb");
  std::filesystem::create_symlink("link.mdb", dir / "chain.mdb");
  {
    auto env = open_env(dir / "chain.mdb");  // created through two links
    CHECK(std::filesystem::is_regular_file(dir / "real" / "new.mdb"));
    CHECK(std::filesystem::exists(dir / "real" / "new.mdb-lock"));
    CHECK_FALSE(std::filesystem::exists(dir / "chain.mdb-lock"));  // before: the creator's own lock file
    CHECK_FALSE(std::filesystem::exists(dir / "link.mdb-lock"));
    // While open, the target is the same file to this process.
    CHECK(Environment::open(dir / "real" / "new.mdb", EnvOptions{}).status().code() == Status::Code::kBusy);
  }
}

TEST_CASE("a file with two hard links is refused for writing (each name would lock apart), read-only it opens") {
  TempDir dir;
  const auto file = dir / "db.mdb";
  {
    auto env = open_env(file);
    Table t = open_table(*env, "clips");
    REQUIRE(env->write([&](WriteTxn& w) { return w.put(t, encode_u64(1), "one"); }).ok());
  }
  std::filesystem::create_hard_link(file, dir / "other.mdb");
  for (const char* name : {"db.mdb", "other.mdb"}) {
    auto refused = Environment::open(dir / name, fast_options());
    REQUIRE_FALSE(refused.ok());  // before: two writers, one per name, could commit at once (clips were lost)
    CHECK(refused.status().code() == Status::Code::kFailedPrecondition);
    CHECK(refused.status().message().find("2 hard links") != std::string::npos);
    const char* other = std::string(name) == "db.mdb" ? "other.mdb" : "db.mdb";
    CHECK(refused.status().message().find("(also " + (dir / other).string() + ")") != std::string::npos);
  }
  EnvOptions ro = fast_options();
  ro.read_only = true;
  {
    auto env = open_env(dir / "other.mdb", ro);
    CHECK(get_or(*env, open_table(*env, "clips"), encode_u64(1)) == "one");
  }
  std::filesystem::remove(dir / "other.mdb");
  auto env = open_env(file);
  CHECK(get_or(*env, open_table(*env, "clips"), encode_u64(1)) == "one");
}

TEST_CASE("a loop of symbolic links is named, and no lock file is left beside it") {
  TempDir dir;
  std::filesystem::create_symlink("b.mdb", dir / "a.mdb");
  std::filesystem::create_symlink("a.mdb", dir / "b.mdb");
  auto refused = Environment::open(dir / "a.mdb", fast_options());
  REQUIRE_FALSE(refused.ok());
  CHECK(refused.status().message().find("symbolic links") != std::string::npos);
  CHECK_FALSE(std::filesystem::exists(dir / "a.mdb-lock"));
  EnvOptions ro = fast_options();
  ro.read_only = true;
  CHECK(Environment::open(dir / "a.mdb", ro).status().message().find("symbolic links") != std::string::npos);
}

TEST_CASE("options that need read_only are refused without it") {
  TempDir dir;
  EnvOptions o;
  o.no_lock = true;
  CHECK(Environment::open(dir / "db", o).status().IsInvalidArgument());
  o.no_lock = false;
  o.readable_bytes = 1 << 20;
  CHECK(Environment::open(dir / "db", o).status().IsInvalidArgument());
  CHECK_FALSE(std::filesystem::exists(dir / "db"));
  o.readable_bytes = 0;
  CHECK(Environment::open(dir / "db", o).ok());
}

TEST_CASE("put flags: no_overwrite and append") {
  TempDir dir;
  auto env = open_env(dir / "db");
  Table t = open_table(*env, "t");
  Status s = env->write([&](WriteTxn& w) {
    for (uint64_t i = 10; i < 20; ++i) MOCAPDB_RETURN_IF_ERROR(w.put(t, encode_u64(i), "a", PutFlags::kAppend));
    CHECK(w.put(t, encode_u64(5), "a", PutFlags::kAppend).code() == Status::Code::kAlreadyExists);
    MOCAPDB_RETURN_IF_ERROR(w.put(t, "k", "v1"));
    Status again = w.put(t, "k", "v2", PutFlags::kNoOverwrite);
    CHECK(again.code() == Status::Code::kAlreadyExists);
    return Status::OK();  // a failed AlreadyExists put leaves the txn usable
  });
  REQUIRE_MESSAGE(s.ok(), s.ToString());
  CHECK(get_or(*env, t, "k") == "v1");
  auto txn = env->begin_read();
  CHECK(*txn->entries(t) == 11);
}

TEST_CASE("cursor: first/next/prev/last/seek against a model") {
  TempDir dir;
  auto env = open_env(dir / "db");
  Table t = open_table(*env, "t");
  std::map<std::string, std::string> model;
  std::mt19937_64 rng(99);
  REQUIRE(env->write([&](WriteTxn& w) {
    for (int i = 0; i < 500; ++i) {
      uint64_t k = rng() % 100000;
      model[encode_u64(k)] = std::to_string(k);
      MOCAPDB_RETURN_IF_ERROR(w.put(t, encode_u64(k), std::to_string(k)));
    }
    return Status::OK();
  }).ok());
  auto txn = env->begin_read();
  REQUIRE(txn.ok());
  Cursor c = txn->cursor(t);
  auto it = model.begin();
  for (bool ok = c.first(); ok; ok = c.next(), ++it) {
    REQUIRE(it != model.end());
    CHECK(c.key() == it->first);
    CHECK(c.value() == it->second);
  }
  CHECK(it == model.end());
  CHECK(c.status().ok());
  REQUIRE(c.last());
  CHECK(c.key() == model.rbegin()->first);
  REQUIRE(c.prev());
  CHECK(c.key() == std::next(model.rbegin())->first);
  for (int i = 0; i < 200; ++i) {
    std::string probe = encode_u64(rng() % 110000);
    auto lb = model.lower_bound(probe);
    bool found = c.seek(probe);
    CHECK(found == (lb != model.end()));
    if (found) CHECK(c.key() == lb->first);
    CHECK(c.seek_exact(probe) == (model.count(probe) == 1));
  }
  CHECK(c.seek(""));  // empty key = first
  CHECK(c.key() == model.begin()->first);
}

TEST_CASE("dupsort tables: sets of fixed-size ids") {
  TempDir dir;
  auto env = open_env(dir / "db");
  Table far = open_table(*env, "far", TableFlags::kDupFixed);
  CHECK(far.flags() == (TableFlags::kDupSort | TableFlags::kDupFixed));
  REQUIRE(env->write([&](WriteTxn& w) {
    for (uint64_t ref = 1; ref <= 3; ++ref) {
      for (uint64_t clip = 0; clip < 10 * ref; ++clip) {
        MOCAPDB_RETURN_IF_ERROR(w.put(far, encode_u64(ref), encode_u64(clip * 7)));
      }
    }
    CHECK(w.put(far, encode_u64(1), encode_u64(0), PutFlags::kNoDupData).code() ==
          Status::Code::kAlreadyExists);
    MOCAPDB_RETURN_IF_ERROR(w.put(far, encode_u64(1), encode_u64(0)));  // duplicate pair: no-op
    MOCAPDB_RETURN_IF_ERROR(w.del_dup(far, encode_u64(2), encode_u64(7)));
    CHECK(w.del_dup(far, encode_u64(2), encode_u64(8)).IsNotFound());
    return Status::OK();
  }).ok());
  auto txn = env->begin_read();
  CHECK(*txn->entries(far) == 10 + 19 + 30);
  Cursor c = txn->cursor(far);
  REQUIRE(c.seek_exact(encode_u64(2)));
  CHECK(*c.count_dups() == 19);
  std::vector<uint64_t> ids;
  for (bool ok = c.first_dup(); ok; ok = c.next_dup()) ids.push_back(*decode_u64(c.value()));
  REQUIRE(ids.size() == 19);
  CHECK(ids.front() == 0);
  CHECK(ids[1] == 14);
  CHECK(std::is_sorted(ids.begin(), ids.end()));
  REQUIRE(c.seek_dup(encode_u64(3), encode_u64(100)));
  CHECK(*decode_u64(c.value()) == 105);
  REQUIRE(c.first());
  REQUIRE(c.next_key());
  CHECK(*decode_u64(c.key()) == 2);
  txn->end();
  REQUIRE(env->write([&](WriteTxn& w) { return w.del(far, encode_u64(3)); }).ok());
  REQUIRE(env->write([&](WriteTxn& w) { return w.put(far, encode_u64(9), encode_u64(1)); }).ok());
  auto txn2 = env->begin_read();
  CHECK(*txn2->entries(far) == 10 + 19 + 1);
  txn2->end();
  REQUIRE(env->write([&](WriteTxn& w) { return w.clear(far); }).ok());
  auto txn3 = env->begin_read();
  CHECK(*txn3->entries(far) == 0);
}

TEST_CASE("table flags are fixed at creation and checked") {
  TempDir dir;
  auto file = dir / "db";
  {
    auto env = open_env(file);
    open_table(*env, "tags", TableFlags::kDupSort);
    CHECK(env->table("tags", TableFlags::kNone).status().IsInvalidArgument());  // cached
    CHECK(env->table("", TableFlags::kNone).status().IsInvalidArgument());
  }
  auto env = open_env(file);
  CHECK(env->table("tags", TableFlags::kNone).status().IsInvalidArgument());  // stored
  CHECK(env->table("tags", TableFlags::kDupSort).ok());
}

TEST_CASE("more tables than max_tables is ResourceExhausted") {
  TempDir dir;
  EnvOptions o = fast_options();
  o.max_tables = 3;
  auto env = open_env(dir / "db", o);
  for (int i = 0; i < 3; ++i) open_table(*env, "t" + std::to_string(i));
  CHECK(env->table("t3").status().code() == Status::Code::kResourceExhausted);
}

TEST_CASE("fn errors abort: nothing of the transaction is visible") {
  TempDir dir;
  auto env = open_env(dir / "db");
  Table t = open_table(*env, "t");
  Status s = env->write([&](WriteTxn& w) {
    MOCAPDB_RETURN_IF_ERROR(w.put(t, "a", "1"));
    MOCAPDB_RETURN_IF_ERROR(w.put(t, "b", "2"));
    return Status::Aborted("caller changed its mind");
  });
  CHECK(s.code() == Status::Code::kAborted);
  CHECK(get_or(*env, t, "a") == "<missing>");
  CHECK(get_or(*env, t, "b") == "<missing>");
}

TEST_CASE("misuse is a clear error, not a crash") {
  TempDir dir;
  auto env = open_env(dir / "db");
  Table t = open_table(*env, "t");
  Status nested = env->write([&](WriteTxn& w) {
    CHECK(env->write([](WriteTxn&) { return Status::OK(); }).code() == Status::Code::kFailedPrecondition);
    CHECK(env->table("other").status().code() == Status::Code::kFailedPrecondition);
    CHECK(w.put(Table(), "k", "v").IsInvalidArgument());
    CHECK(w.put(t, std::string(600, 'k'), "v").IsInvalidArgument());  // key longer than LMDB's 511
    CHECK(w.put(t, "", "v").IsInvalidArgument());
    return Status::OK();
  });
  CHECK(nested.ok());
  // A table of another database.
  TempDir dir2;
  auto env2 = open_env(dir2 / "db");
  Table other = open_table(*env2, "t");
  auto txn = env->begin_read();
  CHECK(txn->get(other, "k").status().IsInvalidArgument());
  // A cursor that outlives its transaction.
  Cursor c = txn->cursor(t);
  txn->end();
  CHECK(!c.first());
  CHECK(c.status().code() == Status::Code::kFailedPrecondition);
  CHECK(txn->get(t, "k").status().code() == Status::Code::kFailedPrecondition);
}

TEST_CASE("opening: missing file, not an LMDB file, double open, options") {
  TempDir dir;
  EnvOptions no_create = fast_options();
  no_create.create_if_missing = false;
  CHECK(Environment::open(dir / "absent", no_create).status().IsNotFound());
  CHECK(Environment::open(dir / "no" / "such" / "dir" / "db", fast_options()).status().IsNotFound());
  {
    std::ofstream junk(dir / "junk");
    for (int i = 0; i < 2000; ++i) junk << "this is not an lmdb file\n";
  }
  auto junk = Environment::open(dir / "junk", fast_options());
  CHECK(junk.status().IsCorruption());
  auto env = open_env(dir / "db");
  auto again = Environment::open(dir / "db", fast_options());
  CHECK(again.status().code() == Status::Code::kBusy);
  auto via_other_path = Environment::open(dir / "." / "db", fast_options());
  CHECK(via_other_path.status().code() == Status::Code::kBusy);
  EnvOptions bad = fast_options();
  bad.initial_map_size = 1 << 30;
  bad.max_map_size = 1 << 20;
  CHECK(Environment::open(dir / "db2", bad).status().IsInvalidArgument());
  bad = fast_options();
  bad.max_map_size = (1ull << 46) + 4096;  // a recorded map size past 2^46 reads as a damaged meta page
  CHECK(Environment::open(dir / "db2", bad).status().IsInvalidArgument());
  bad = fast_options();
  bad.no_lock = true;
  CHECK(Environment::open(dir / "db2", bad).status().IsInvalidArgument());
}

TEST_CASE("new files respect the umask and are never world-writable") {
  for (mode_t mask : {mode_t{022}, mode_t{002}, mode_t{0}, mode_t{077}}) {
    TempDir dir;
    mode_t old = ::umask(mask);
    {
      auto env = open_env(dir / "db");
      open_table(*env, "t");
      REQUIRE(env->copy_compact(dir / "copy").ok());
    }
    ::umask(old);
    for (const char* name : {"db", "db-lock", "copy"}) {
      struct stat st;
      REQUIRE(::stat((dir / name).c_str(), &st) == 0);
      mode_t perms = st.st_mode & 0777;
      CHECK_MESSAGE(perms == (0664 & ~mask), name << " mode " << std::oct << perms);
      CHECK((perms & S_IWOTH) == 0);
    }
  }
}

TEST_CASE("format version: written, checked, mismatch is NotSupported") {
  TempDir dir;
  auto env = open_env(dir / "db");
  Table meta = open_table(*env, kMetaTableName);
  {
    auto txn = env->begin_read();
    CHECK(check_format(*txn, meta).IsNotFound());
  }
  REQUIRE(env->write([&](WriteTxn& w) { return write_format_version(w, meta); }).ok());
  {
    auto txn = env->begin_read();
    CHECK(check_format(*txn, meta).ok());
    CHECK(*read_format_version(*txn, meta) == kFormatVersion);
  }
  REQUIRE(env->write([&](WriteTxn& w) { return write_format_version(w, meta, 3); }).ok());
  {
    auto txn = env->begin_read();
    Status s = check_format(*txn, meta);
    CHECK(s.code() == Status::Code::kNotSupported);
    CHECK(s.message() == "database format 3, this build reads 1");
    CHECK(check_format(*txn, meta, 1, 3).ok());
  }
  REQUIRE(env->write([&](WriteTxn& w) { return w.put(meta, kFormatVersionKey, "garbage"); }).ok());
  auto txn = env->begin_read();
  CHECK(check_format(*txn, meta).IsCorruption());
}

TEST_CASE("stats list every table; compact copy opens with the same data") {
  TempDir dir;
  auto env = open_env(dir / "db");
  Table a = open_table(*env, "a");
  Table b = open_table(*env, "b", TableFlags::kDupSort);
  REQUIRE(env->write([&](WriteTxn& w) {
    for (uint64_t i = 0; i < 1000; ++i) MOCAPDB_RETURN_IF_ERROR(w.put(a, encode_u64(i), std::string(200, 'v')));
    for (uint64_t i = 0; i < 50; ++i) MOCAPDB_RETURN_IF_ERROR(w.put(b, "k", encode_u64(i)));
    return Status::OK();
  }).ok());
  REQUIRE(env->write([&](WriteTxn& w) {
    for (uint64_t i = 0; i < 1000; i += 2) MOCAPDB_RETURN_IF_ERROR(w.del(a, encode_u64(i)));
    return Status::OK();
  }).ok());
  auto st = env->stats();
  REQUIRE_MESSAGE(st.ok(), st.status().ToString());
  REQUIRE(st->tables.size() == 2);
  CHECK(st->tables[0].name == "a");
  CHECK(st->tables[0].entries == 500);
  CHECK(st->tables[0].leaf_pages > 10);
  CHECK(st->tables[0].bytes == (st->tables[0].branch_pages + st->tables[0].leaf_pages) * st->page_size);
  CHECK(st->tables[1].name == "b");
  CHECK(st->tables[1].flags == TableFlags::kDupSort);
  CHECK(st->tables[1].entries == 50);
  CHECK(st->map_size == env->map_size());
  CHECK(st->file_size >= st->used_pages * st->page_size);
  CHECK(st->free_pages > 0);
  // A partial copy another process left (a crash) is not touched; the copy leaves none of its own.
  const std::string stale = (dir / "copy").string() + ".partial-" + std::to_string(::getpid());
  { std::ofstream(stale) << "stale"; }
  CHECK(env->copy_compact(dir / "copy").ok());
  CHECK(env->copy_compact(dir / "copy").code() == Status::Code::kAlreadyExists);
  CHECK(std::filesystem::file_size(dir / "copy") < st->file_size);
  for (const auto& entry : std::filesystem::directory_iterator(dir.path()))
    if (entry.path().filename().string().find(".partial-") != std::string::npos) CHECK(entry.path() == stale);
  CHECK(std::filesystem::file_size(stale) == 5);
  env.reset();
  auto copy = open_env(dir / "copy");
  Table ca = open_table(*copy, "a");
  CHECK(get_or(*copy, ca, encode_u64(1)) == std::string(200, 'v'));
  CHECK(get_or(*copy, ca, encode_u64(2)) == "<missing>");
  auto cst = copy->stats();
  CHECK(cst->free_pages == 0);
  CHECK(cst->tables[0].entries == 500);
}
