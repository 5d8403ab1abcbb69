// Environment: open/close, the process-wide open-file registry, and the
// write path with map growth. Tables, stats and copies: env_tables.cpp.
#include "storage/env.h"

#include <lmdb.h>
#include <sys/resource.h>
#include <sys/statvfs.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <set>
#include <vector>

#include "storage/lmdb_status.h"
#include "storage/txn.h"

namespace mocapdb::storage {

namespace {

// Environments of this process whose write() is running on this thread (a
// write of one may run inside another's callback, A -> B -> A included).
thread_local std::vector<const Environment*> tl_writing_envs;
bool writing_here(const Environment* e) {
  return std::find(tl_writing_envs.begin(), tl_writing_envs.end(), e) != tl_writing_envs.end();
}

constexpr uint64_t kMinMapSize = 32ull << 10;
constexpr int kMaxWriteAttempts = 80;  // > doublings from 32 KiB to 2^64

// LMDB forbids opening one file twice in a process (closing the second
// handle drops the first one's locks). Keys are "pid:canonical path" so a
// forked child, which starts with a copy of the parent's set, may open.
struct OpenRegistry {
  std::mutex mu;
  std::set<std::string> open;
};

OpenRegistry& registry() {
  static OpenRegistry r;
  return r;
}

uint64_t os_page_size() {
  static const uint64_t page = static_cast<uint64_t>(::sysconf(_SC_PAGESIZE));
  return page;
}

uint64_t round_up_to_page(uint64_t bytes) {
  return (bytes + os_page_size() - 1) / os_page_size() * os_page_size();
}

Status validate(const EnvOptions& o) {
  if (o.initial_map_size < kMinMapSize) {
    return Status::InvalidArgument("initial_map_size must be at least 32 KiB");
  }
  if (o.max_map_size < o.initial_map_size) {
    return Status::InvalidArgument("max_map_size is smaller than initial_map_size");
  }
  // check_meta_pages refuses a recorded map size past 2^46 bytes as damage.
  if (o.max_map_size > (1ull << 46)) return Status::InvalidArgument("max_map_size is past 2^46 bytes (64 TiB)");
  if (o.max_tables == 0 || o.max_readers == 0) {
    return Status::InvalidArgument("max_tables and max_readers must be positive");
  }
  if (o.no_lock && !o.read_only) return Status::InvalidArgument("no_lock requires read_only");
  // A write would allocate over the pages taken as outside the file.
  if (o.readable_bytes != 0 && !o.read_only) return Status::InvalidArgument("readable_bytes requires read_only");
  return Status::OK();
}

Result<std::unique_ptr<FaultInjector>> faults_from_environment() {
  const char* script = std::getenv("MOCAPDB_FAULT");
  if (script == nullptr || *script == '\0') return std::unique_ptr<FaultInjector>();
  Result<std::unique_ptr<ScriptedFaults>> parsed = ScriptedFaults::parse(script);
  if (!parsed.ok()) return parsed.status();
  return std::unique_ptr<FaultInjector>(std::move(parsed).value());
}

unsigned int env_flags(const EnvOptions& o) {
  unsigned int flags = MDB_NOSUBDIR | MDB_NOTLS;
  if (o.read_only) flags |= MDB_RDONLY;
  if (o.no_sync) flags |= MDB_NOSYNC;
  if (o.no_lock) flags |= MDB_NOLOCK;
  return flags;
}

// The file LMDB opens for `file`: its real path when it exists, and when
// it is a symbolic link (or a chain) to a file not there yet, the path the
// links end at (LMDB's "-lock" goes beside the name it is given, and every
// process must use the same one).
std::filesystem::path real_path(const std::filesystem::path& file, bool exists) {
  std::error_code ec;
  if (exists) {
    std::filesystem::path real = std::filesystem::canonical(file, ec);
    return ec ? file : real;
  }
  std::filesystem::path at = file;
  for (int hops = 0; hops < 40 && std::filesystem::symlink_status(at, ec).type() == std::filesystem::file_type::symlink;
       ++hops) {
    const std::filesystem::path to = std::filesystem::read_symlink(at, ec);
    if (ec) return file;
    at = to.is_absolute() ? to : at.parent_path() / to;
  }
  std::filesystem::path real = std::filesystem::weakly_canonical(at, ec);
  return ec ? std::filesystem::absolute(at, ec) : real;
}

// The other names of `file` (same device and inode) in its folder, for the
// hard-link refusal: " (also NAME, ...)", or "" when none is there. A
// crash between the link and the unlink of a publish leaves one (an
// import's DB.import-*, a salvage's DB.salvage-*, a compact's COPY.partial-*).
std::string other_links(const std::filesystem::path& file, const struct stat& st) {
  std::error_code ec;
  const std::filesystem::path real = std::filesystem::canonical(file, ec);
  if (ec) return "";
  std::string names;
  std::size_t shown = 0;
  for (auto it = std::filesystem::directory_iterator(real.parent_path(), ec);
       !ec && it != std::filesystem::directory_iterator() && shown < 3; it.increment(ec)) {
    struct stat other {};
    if (it->path() == real || ::lstat(it->path().c_str(), &other) != 0) continue;
    if (other.st_dev == st.st_dev && other.st_ino == st.st_ino) {
      names += (names.empty() ? "" : ", ") + it->path().string();
      ++shown;
    }
  }
  return names.empty() ? "" : " (also " + names + ")";
}

// Creates and opens the LMDB handle on `file` (named `shown` in errors);
// closes it again on any failure.
Result<MDB_env*> open_lmdb(const std::filesystem::path& file, const std::filesystem::path& shown, const EnvOptions& o,
                           bool exists) {
  MDB_env* env = nullptr;
  int rc = mdb_env_create(&env);
  if (rc != 0) return lmdb_status(rc, "create LMDB environment");
  rc = mdb_env_set_maxdbs(env, o.max_tables);
  if (rc == 0) rc = mdb_env_set_maxreaders(env, o.max_readers);
  // An existing file keeps its recorded map size (LMDB reads it when none is set).
  if (rc == 0 && !exists) rc = mdb_env_set_mapsize(env, round_up_to_page(o.initial_map_size));
  if (rc == 0 && exists) {
    Status meta = check_meta_pages(file);
    if (!meta.ok()) {
      mdb_env_close(env);
      return shown == file ? meta : meta.WithContext(shown.string());
    }
  }
  if (rc == 0) rc = mdb_env_open(env, file.c_str(), env_flags(o), 0664);
  if (rc != 0) {
    mdb_env_close(env);
    Status s = lmdb_status(rc, "open " + shown.string());
    if (o.read_only && (rc == EACCES || rc == EROFS)) {
      s = s.WithContext("read-only open needs a writable lock file beside the database, or no_lock");
    }
    return s;
  }
  return env;
}

}  // namespace

Result<std::unique_ptr<Environment>> Environment::open(const std::filesystem::path& file,
                                                       const EnvOptions& options) {
  MOCAPDB_RETURN_IF_ERROR(validate(options));
  Result<std::unique_ptr<FaultInjector>> env_faults = faults_from_environment();
  if (!env_faults.ok()) return env_faults.status();
  std::error_code ec;
  bool exists = std::filesystem::exists(file, ec);
  // A loop of symbolic links (ELOOP), a folder that cannot be searched:
  // named, before LMDB would create a lock file beside the name.
  if (ec && ec != std::errc::no_such_file_or_directory)
    return lmdb_status(ec.value(), file.string());
  // LMDB starts a new file in an empty one when it may write; read-only it
  // fails with an errno ("Bad file descriptor") that names nothing.
  if (exists && options.read_only && std::filesystem::is_regular_file(file, ec) &&
      std::filesystem::file_size(file, ec) == 0 && !ec)
    return Status::NotSupported(file.string() + ": an empty file, not a database");
  if (!exists && (options.read_only || !options.create_if_missing)) {
    return Status::NotFound(file.string() + ": no such database file");
  }
  // LMDB would create "<file>-lock" beside a directory or device before
  // failing on it, and wait forever on a FIFO.
  if (exists) {
    const auto type = std::filesystem::status(file, ec).type();
    if (type == std::filesystem::file_type::directory)
      return Status::InvalidArgument(file.string() + ": is a directory, not a database file");
    if (!ec && type != std::filesystem::file_type::regular)
      return Status::InvalidArgument(file.string() + ": not a regular file (a FIFO, device or socket), not a database file");
    // LMDB's lock file is per name: two hard-linked names would lock
    // apart, and two writers could run at once. Readers are safe while
    // every write open is refused.
    struct stat st {};
    if (!options.read_only && ::stat(file.c_str(), &st) == 0 && st.st_nlink > 1)
      return Status::FailedPrecondition(file.string() + ": the file has " + std::to_string(st.st_nlink) +
                                        " hard links" + other_links(file, st) +
                                        "; LMDB locks each name apart, so writes through two names could run "
                                        "at once: keep one name (remove the other links) to write, or open it "
                                        "read-only");
  }
  // One name per file for the lock and for this process's registry (see real_path).
  const std::filesystem::path real = real_path(file, exists);
  std::string key = std::to_string(::getpid()) + ":" + real.string();

  std::unique_ptr<Environment> env;
  {
    OpenRegistry& reg = registry();
    std::lock_guard<std::mutex> lock(reg.mu);
    if (reg.open.count(key) != 0) {
      return Status::Busy(file.string() + ": already open in this process (share the Environment)");
    }
    Result<MDB_env*> lmdb = open_lmdb(real, file, options, exists);
    if (!lmdb.ok()) return lmdb.status();
    env.reset(new Environment(*lmdb, file, options));
    env->registry_key_ = key;
    reg.open.insert(key);
  }
  // From here on a failure destroys env, which leaves the registry itself.
  if (options.faults == nullptr) {
    env->owned_faults_ = std::move(env_faults).value();
    env->faults_ = env->owned_faults_.get();
  }
  MOCAPDB_RETURN_IF_ERROR(env->finish_open());
  return env;
}

Environment::Environment(MDB_env* env, std::filesystem::path path, const EnvOptions& options)
    : env_(env), path_(std::move(path)), options_(options), faults_(options.faults) {
  options_.max_map_size = std::max(round_up_to_page(options.initial_map_size),
                                   options.max_map_size / os_page_size() * os_page_size());
}

Status Environment::finish_open() {
  if (!options_.no_lock) {
    int dead = 0;
    int rc = mdb_reader_check(env_, &dead);
    if (rc != 0) return lmdb_status(rc, "check stale readers of " + path_.string());
    stale_readers_cleared_ = dead;
  }
  MDB_envinfo info;
  mdb_env_info(env_, &info);
  uint64_t wanted = round_up_to_page(options_.initial_map_size);
  if (!options_.read_only && info.me_mapsize < wanted) {
    map_generation_.fetch_add(1);  // remapped (no transaction yet; map_region() must not keep an older find)
    int rc = mdb_env_set_mapsize(env_, wanted);
    if (rc != 0) return lmdb_status(rc, "set map size of " + path_.string());
    mdb_env_info(env_, &info);
  }
  mapped_size_.store(info.me_mapsize);
  // Opening a table searches the catalog's pages, which LMDB trusts: a
  // damaged one is refused here rather than followed out of the map.
  {
    auto txn = begin_read();
    if (!txn.ok()) return txn.status();
    PageCheck catalog;
    bool found = false;
    MOCAPDB_RETURN_IF_ERROR(txn->check_catalog(catalog, found));
    if (!catalog.problems.empty()) return Status::Corruption(path_.string() + ": " + catalog.problems.front());
  }
  MOCAPDB_RETURN_IF_ERROR(open_main_dbi());
  return check_not_truncated(info);  // its walk reads the catalog through the table list
}

// LMDB maps the file and would die of SIGBUS reading a page past its end.
// A healthy file can end before its last page: LMDB frees a dirty overflow
// run taken from the end without writing it (mdb_ovpage_free), so the free
// list names pages past the file. A file shorter than its last page is
// therefore walked whole: a tree page past its end means it was cut short.
Status Environment::check_not_truncated(const MDB_envinfo& info) const {
  MDB_stat st;
  int rc = mdb_env_stat(env_, &st);
  if (rc != 0) return lmdb_status(rc, "stat " + path_.string());
  std::error_code ec;
  uint64_t file_size = std::filesystem::file_size(path_, ec);
  if (ec) return Status::IOError(path_.string() + ": " + ec.message());
  uint64_t needed = (uint64_t{info.me_last_pgno} + 1) * st.ms_psize;
  if (file_size >= needed) return Status::OK();
  auto txn = begin_read();
  if (!txn.ok()) return txn.status();
  PageCheck whole;
  MOCAPDB_RETURN_IF_ERROR(txn->check_pages("", /*overflow_headers=*/false, whole));
  for (const std::string& problem : whole.problems)
    if (problem.find("beyond the file's last page") != std::string::npos || problem.find("runs past the file") != std::string::npos)
      return Status::Corruption(path_.string() + ": file is " + std::to_string(file_size) +
                                " bytes but its last committed page ends at " + std::to_string(needed) +
                                " and a tree reaches past its end (truncated): " + problem);
  return Status::OK();
}

Environment::~Environment() {
  mdb_env_close(env_);
  OpenRegistry& reg = registry();
  std::lock_guard<std::mutex> lock(reg.mu);
  reg.open.erase(registry_key_);
}

// LMDB reports a short write as EIO, which is what a full disk or a file
// size limit usually produce; say so when that is the likely cause.
Status Environment::explain_write_failure(int rc, const std::string& what) const {
  Status s = lmdb_status(rc, what);
  if (rc != EIO && rc != ENOSPC && rc != EFBIG && rc != EDQUOT) return s;
  std::error_code ec;
  uint64_t file_size = std::filesystem::file_size(path_, ec);
  struct rlimit limit;
  if (!ec && ::getrlimit(RLIMIT_FSIZE, &limit) == 0 && limit.rlim_cur != RLIM_INFINITY &&
      file_size + (1u << 20) > limit.rlim_cur) {
    return Status::ResourceExhausted(what + ": file size limit of " + std::to_string(limit.rlim_cur) +
                                     " bytes reached (" + s.message() + ")");
  }
  struct statvfs fs;
  std::filesystem::path dir = path_.has_parent_path() ? path_.parent_path() : std::filesystem::path(".");
  if (::statvfs(dir.c_str(), &fs) == 0) {
    uint64_t free_bytes = uint64_t{fs.f_bavail} * fs.f_frsize;
    if (free_bytes < (16u << 20)) {
      return Status::ResourceExhausted(what + ": disk full, " + std::to_string(free_bytes) + " bytes free (" +
                                       s.message() + ")");
    }
  }
  return s;
}

bool Environment::writing_on_this_thread() const { return writing_here(this); }

uint64_t Environment::map_size() const { return mapped_size_.load(); }

Status Environment::begin_raw(bool write, detail::TxnState& state) const {
  for (int attempt = 0;; ++attempt) {
    gate_.enter_shared();
    MDB_txn* txn = nullptr;
    int rc = mdb_txn_begin(env_, nullptr, write ? 0 : MDB_RDONLY, &txn);
    if (rc == 0) {
      state.txn = txn;
      state.write = write;
      return Status::OK();
    }
    gate_.leave_shared();
    // Another process grew the map beyond ours: adopt its size and retry.
    if (rc != MDB_MAP_RESIZED || attempt >= 3) {
      return lmdb_status(rc, write ? "begin write transaction" : "begin read transaction");
    }
    MOCAPDB_RETURN_IF_ERROR(adopt_resized_map());
  }
}

Result<ReadTxn> Environment::begin_read() const {
  auto state = std::make_shared<detail::TxnState>();
  MOCAPDB_RETURN_IF_ERROR(begin_raw(false, *state));
  return ReadTxn(this, std::move(state));
}

void Environment::end_txn(detail::TxnState& state) const {
  if (state.txn == nullptr) return;
  for (MDB_cursor* c : state.cursors) mdb_cursor_close(c);
  state.cursors.clear();
  mdb_txn_abort(state.txn);
  state.txn = nullptr;
  gate_.leave_shared();
}

int Environment::commit_txn(detail::TxnState& state) const {
  for (MDB_cursor* c : state.cursors) mdb_cursor_close(c);
  state.cursors.clear();
  int rc = mdb_txn_commit(state.txn);  // frees the txn even when it fails
  state.txn = nullptr;
  gate_.leave_shared();
  return rc;
}

Status Environment::adopt_resized_map() const {
  return gate_.exclusive([this]() -> Status {
    map_generation_.fetch_add(1);
    int rc = mdb_env_set_mapsize(env_, 0);
    if (rc != 0) return lmdb_status(rc, "adopt the map size another process set");
    MDB_envinfo info;
    mdb_env_info(env_, &info);
    mapped_size_.store(info.me_mapsize);
    return Status::OK();
  });
}

Status Environment::grow_map(uint64_t seen_size) {
  return gate_.exclusive([&]() -> Status {
    uint64_t current = mapped_size_.load();
    if (current != seen_size) return Status::OK();  // another thread grew it meanwhile
    if (current >= options_.max_map_size) {
      return Status::ResourceExhausted(path_.string() + ": database map is full at " +
                                       std::to_string(current) + " bytes (max_map_size)");
    }
    uint64_t next = std::min(options_.max_map_size, round_up_to_page(current * 2));
    map_generation_.fetch_add(1);
    int rc = mdb_env_set_mapsize(env_, next);
    if (rc != 0) return lmdb_status(rc, "grow the map of " + path_.string());
    MDB_envinfo info;
    mdb_env_info(env_, &info);
    mapped_size_.store(info.me_mapsize);
    return Status::OK();
  });
}

Status Environment::write(const std::function<Status(WriteTxn&)>& fn) {
  if (options_.read_only) return Status::NotSupported(path_.string() + " is open read-only");
  if (writing_here(this)) {
    return Status::FailedPrecondition("write() called inside write(): nested transactions are not supported");
  }
  for (int attempt = 0; attempt < kMaxWriteAttempts; ++attempt) {
    uint64_t seen = map_size();
    Status result;
    if (write_once(fn, result) == Attempt::kDone) return result;
    MOCAPDB_RETURN_IF_ERROR(grow_map(seen));
  }
  return Status::ResourceExhausted("transaction still reported a full map after " +
                                   std::to_string(kMaxWriteAttempts) + " attempts");
}

Environment::Attempt Environment::write_once(const std::function<Status(WriteTxn&)>& fn,
                                             Status& result) {
  auto state = std::make_shared<detail::TxnState>();
  result = begin_raw(true, *state);
  if (!result.ok()) return Attempt::kDone;
  WriteTxn txn(this, state);
  // The free list and catalog this commit will read and rewrite.
  if (Status checked = checked_core(txn); !checked.ok()) {
    end_txn(*state);
    result = checked;
    return Attempt::kDone;
  }
  struct WritingScope {
    explicit WritingScope(const Environment* e) { tl_writing_envs.push_back(e); }
    ~WritingScope() { tl_writing_envs.pop_back(); }
  };
  Status fn_status;
  {
    WritingScope scope(this);
    fn_status = fn(txn);  // if fn throws, ~WriteTxn aborts
  }
  if (txn.map_full()) {
    end_txn(*state);
    return Attempt::kMapFull;
  }
  if (fn_status.ok() && state->txn == nullptr) {
    fn_status = Status::FailedPrecondition("the write transaction was ended inside fn");
  }
  if (fn_status.ok() && faults_ != nullptr) fn_status = faults_->before_commit();
  if (!fn_status.ok()) {
    end_txn(*state);
    result = fn_status;
    return Attempt::kDone;
  }
  const uint64_t base = txn.base_snapshot();
  // LMDB commits a transaction that changed nothing without a new snapshot:
  // then base + 1 is some later writer's, and nothing is carried to it.
  const bool makes_snapshot = state->wrote;
  int rc = commit_txn(*state);
  if (rc == MDB_MAP_FULL) return Attempt::kMapFull;
  if (rc == 0 && makes_snapshot) carry_checks(base);
  result = rc == 0 ? Status::OK() : explain_write_failure(rc, "commit to " + path_.string());
  if (result.ok() && faults_ != nullptr) faults_->after_commit();
  return Attempt::kDone;
}

}  // namespace mocapdb::storage
