// Environment: named tables, statistics, compacting copy, reader slots.
#include <fcntl.h>
#include <lmdb.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

#include "storage/env.h"
#include "storage/lmdb_status.h"
#include "storage/private_file.h"

namespace mocapdb::storage {

namespace {

constexpr unsigned int kPersistentFlags = MDB_DUPSORT | MDB_DUPFIXED;

unsigned int to_lmdb(TableFlags f) {
  unsigned int out = 0;
  if (has_flag(f, TableFlags::kDupSort)) out |= MDB_DUPSORT;
  if (has_flag(f, TableFlags::kDupFixed)) out |= MDB_DUPSORT | MDB_DUPFIXED;
  return out;
}

TableFlags from_lmdb(unsigned int f) {
  TableFlags out = TableFlags::kNone;
  if (f & MDB_DUPSORT) out = out | TableFlags::kDupSort;
  if (f & MDB_DUPFIXED) out = out | TableFlags::kDupFixed;
  return out;
}

TableFlags normalise(TableFlags f) {
  return has_flag(f, TableFlags::kDupFixed) ? f | TableFlags::kDupSort : f;
}

std::string flag_names(TableFlags f) {
  if (f == TableFlags::kNone) return "none";
  return has_flag(f, TableFlags::kDupFixed) ? "dupsort|dupfixed" : "dupsort";
}

}  // namespace

Status Environment::open_main_dbi() {
  detail::TxnState state;
  MOCAPDB_RETURN_IF_ERROR(begin_raw(false, state));
  int rc = mdb_dbi_open(state.txn, nullptr, 0, &main_dbi_);
  if (rc != 0) {
    end_txn(state);
    return lmdb_status(rc, "open the table list of " + path_.string());
  }
  return lmdb_status(commit_txn(state), "open the table list of " + path_.string());
}

Result<Table> Environment::table(std::string_view name, TableFlags flags) {
  if (name.empty() || name.find('\0') != std::string_view::npos || name.size() > 255) {
    return Status::InvalidArgument("table name must be 1-255 bytes without NUL");
  }
  if (writing_on_this_thread()) {
    return Status::FailedPrecondition("table('" + std::string(name) +
                                      "') called inside write(); open tables before writing");
  }
  flags = normalise(flags);
  std::lock_guard<std::mutex> lock(tables_mu_);
  return open_table_locked(std::string(name), &flags, !options_.read_only);
}

Result<Table> Environment::open_table_locked(const std::string& name, const TableFlags* wanted,
                                             bool create) {
  auto it = tables_.find(name);
  if (it == tables_.end()) {
    // Creating a table writes a page, so a full map is possible: grow, retry.
    for (int attempt = 0;; ++attempt) {
      uint64_t seen = map_size();
      Result<Table> opened = open_table_once(name, wanted, create);
      if (opened.ok() || opened.status().code() != Status::Code::kResourceExhausted ||
          !create || attempt > 40) {
        return opened;
      }
      MOCAPDB_RETURN_IF_ERROR(grow_map(seen));
    }
  }
  const TableEntry& e = *it->second;
  if (wanted != nullptr && *wanted != e.flags) {
    return Status::InvalidArgument("table '" + name + "' has flags " + flag_names(e.flags) +
                                   ", asked for " + flag_names(*wanted));
  }
  return Table(this, e.dbi, e.name, e.flags);
}

Result<Table> Environment::open_table_once(const std::string& name, const TableFlags* wanted,
                                           bool create) {
  auto shared = std::make_shared<detail::TxnState>();
  detail::TxnState& state = *shared;
  MOCAPDB_RETURN_IF_ERROR(begin_raw(create, state));
  WriteTxn checks(this, shared);  // aborts the transaction if it is still open when this returns
  MDB_dbi dbi = 0;
  int rc = mdb_dbi_open(state.txn, name.c_str(), 0, &dbi);
  if (rc == MDB_NOTFOUND && create) {
    // Creating writes the catalog and the free list at commit: checked
    // first, as every write transaction's are (LMDB writes through a
    // damaged page). An existing table's open writes nothing.
    MOCAPDB_RETURN_IF_ERROR(checked_core(checks));
    rc = mdb_dbi_open(state.txn, name.c_str(), MDB_CREATE | to_lmdb(*wanted), &dbi);
  }
  unsigned int stored = 0;
  if (rc == 0) rc = mdb_dbi_flags(state.txn, dbi, &stored);
  if (rc != 0) {
    end_txn(state);
    if (rc == MDB_NOTFOUND) return Status::NotFound("table '" + name + "' does not exist in " + path_.string());
    return lmdb_status(rc, "open table '" + name + "'");
  }
  TableFlags stored_flags = from_lmdb(stored & kPersistentFlags);
  if (wanted != nullptr && stored_flags != *wanted) {
    end_txn(state);  // aborting closes the handle again
    return Status::InvalidArgument("table '" + name + "' was created with flags " + flag_names(stored_flags) +
                                   ", asked for " + flag_names(*wanted));
  }
  rc = commit_txn(state);
  if (rc != 0) return lmdb_status(rc, "create table '" + name + "'");
  auto entry = std::make_unique<TableEntry>(TableEntry{name, dbi, stored_flags});
  Table t(this, entry->dbi, entry->name, entry->flags);
  tables_.emplace(name, std::move(entry));
  return t;
}

Result<std::vector<std::string>> Environment::table_names() const {
  detail::TxnState state;
  MOCAPDB_RETURN_IF_ERROR(begin_raw(false, state));
  MDB_cursor* cursor = nullptr;
  int rc = mdb_cursor_open(state.txn, main_dbi_, &cursor);
  std::vector<std::string> names;
  MDB_val k, v;
  if (rc == 0) {
    for (rc = mdb_cursor_get(cursor, &k, &v, MDB_FIRST); rc == 0;
         rc = mdb_cursor_get(cursor, &k, &v, MDB_NEXT)) {
      names.emplace_back(static_cast<const char*>(k.mv_data), k.mv_size);
    }
    mdb_cursor_close(cursor);
  }
  end_txn(state);
  if (rc != MDB_NOTFOUND) return lmdb_status(rc, "list tables of " + path_.string());
  return names;
}

namespace {

// Sums the page counts on LMDB's free list (dbi 0), as mdb_stat -f does.
Result<uint64_t> count_free_pages(MDB_txn* txn) {
  MDB_cursor* cursor = nullptr;
  int rc = mdb_cursor_open(txn, 0, &cursor);
  if (rc != 0) return lmdb_status(rc, "open the free list");
  uint64_t pages = 0;
  MDB_val k, v;
  for (rc = mdb_cursor_get(cursor, &k, &v, MDB_FIRST); rc == 0;
       rc = mdb_cursor_get(cursor, &k, &v, MDB_NEXT)) {
    if (v.mv_size >= sizeof(size_t)) {
      size_t n = 0;
      std::memcpy(&n, v.mv_data, sizeof n);
      pages += n;
    }
  }
  mdb_cursor_close(cursor);
  if (rc != MDB_NOTFOUND) return lmdb_status(rc, "read the free list");
  return pages;
}

int count_reader_line(const char* msg, void* ctx) {
  // mdb_reader_list prints a header line, then one line per live reader.
  if (std::strstr(msg, "pid") == nullptr && std::strstr(msg, "no active") == nullptr) {
    ++*static_cast<uint32_t*>(ctx);
  }
  return 0;
}

}  // namespace

Result<std::vector<Table>> Environment::all_tables() const {
  Result<std::vector<std::string>> names = table_names();
  if (!names.ok()) return names.status();
  std::vector<Table> tables;
  std::lock_guard<std::mutex> lock(tables_mu_);
  auto* self = const_cast<Environment*>(this);  // the cache is logically const
  for (const std::string& name : *names) {
    Result<Table> t = self->open_table_locked(name, nullptr, false);
    if (t.ok()) tables.push_back(*t);
    else if (t.status().code() != Status::Code::kInvalidArgument) return t.status();  // skips non-tables
  }
  return tables;
}

namespace {

Status add_table_stats(MDB_txn* txn, const std::vector<Table>& tables, bool free_list_checked, EnvStats& out) {
  for (const Table& t : tables) {
    MDB_stat st;
    int rc = mdb_stat(txn, t.dbi(), &st);
    if (rc != 0) return lmdb_status(rc, "stat table '" + std::string(t.name()) + "'");
    uint64_t pages = st.ms_branch_pages + st.ms_leaf_pages + st.ms_overflow_pages;
    out.tables.push_back(TableStats{std::string(t.name()), t.flags(), st.ms_entries, st.ms_depth,
                                    st.ms_branch_pages, st.ms_leaf_pages, st.ms_overflow_pages,
                                    pages * st.ms_psize});
  }
  if (free_list_checked) {  // else left at 0: walking an unchecked free list could stop the process
    Result<uint64_t> free_pages = count_free_pages(txn);
    if (!free_pages.ok()) return free_pages.status();
    out.free_pages = *free_pages;
  }
  out.last_txn_id = mdb_txn_id(txn);
  return Status::OK();
}

}  // namespace

Result<EnvStats> Environment::stats() const {
  if (writing_on_this_thread()) return Status::FailedPrecondition("stats() called inside write()");
  Result<std::vector<Table>> tables = all_tables();
  if (!tables.ok()) return tables.status();
  EnvStats out;
  auto txn = begin_read();
  if (!txn.ok()) return txn.status();
  PageCheck free_list;
  bool found = false;
  // A read of the free list's pages: its entries naming pages in use (a
  // write's hazard, which verify reports) need not walk every tree here.
  MOCAPDB_RETURN_IF_ERROR(txn->check_free_list_tree(free_list, found));
  if (!free_list.problems.empty()) return Status::Corruption(free_list.problems.front());
  Status s = add_table_stats(txn->state_->txn, *tables, found, out);
  MDB_envinfo info;
  mdb_env_info(env_, &info);  // under the gate: the map is not being resized
  txn->end();
  MOCAPDB_RETURN_IF_ERROR(s);
  MDB_stat env_stat;
  mdb_env_stat(env_, &env_stat);
  out.page_size = env_stat.ms_psize;
  out.map_size = info.me_mapsize;
  out.used_pages = info.me_last_pgno + 1;
  out.max_readers = info.me_maxreaders;
  if (!options_.no_lock) mdb_reader_list(env_, count_reader_line, &out.readers_used);
  out.stale_readers_cleared = stale_readers_cleared_;
  std::error_code ec;
  out.file_size = std::filesystem::file_size(path_, ec);
  return out;
}


Status Environment::checked_pages(const ReadTxn& txn, Table table) const {
  return checked(txn, table.dbi(), [&](PageCheck& check) { return txn.check_pages(table.name(), false, check); });
}

Status Environment::checked_core(const ReadTxn& txn) const {
  // LMDB's own trees under their own ids (FREE_DBI 0, MAIN_DBI 1; tables are 2 and up).
  for (unsigned int which : {0u, 1u}) {
    MOCAPDB_RETURN_IF_ERROR(checked(txn, which, [&](PageCheck& check) {
      bool found = false;
      Status s = which == 0 ? txn.check_free_list(check, found) : txn.check_catalog(check, found);
      if (s.ok() && !found) check.skipped = true;
      return s;
    }));
  }
  return Status::OK();
}

Status Environment::checked(const ReadTxn& txn, unsigned int tree, const std::function<Status(PageCheck&)>& run) const {
  const uint64_t snapshot = txn.base_snapshot();
  const bool write = txn.state_->write;
  const std::pair<unsigned int, uint64_t> key{tree, snapshot};
  {
    std::lock_guard<std::mutex> lock(checked_mu_);
    if (auto it = checked_.find(key); it != checked_.end()) return write ? it->second.write : it->second.read;
  }
  PageCheck check;
  Status s = run(check);
  if (!s.ok()) return s;  // the check itself failed (not cached: it may pass next time)
  if (check.skipped) return Status::OK();  // the map not located: read as LMDB reads (not cached either)
  const auto first_of = [](const std::vector<std::string>& problems) {
    if (problems.empty()) return Status::OK();
    return Status::Corruption(problems.front() + (problems.size() > 1 ? " (and " + std::to_string(problems.size() - 1) +
                                                                            " more problems)"
                                                                      : std::string()));
  };
  CheckedTree result;
  result.read = first_of(check.problems);
  result.write = !result.read.ok() ? result.read : first_of(check.write_hazards);
  std::lock_guard<std::mutex> lock(checked_mu_);
  remember_check(key, result);
  return write ? result.write : result.read;
}

// REQUIRES: checked_mu_ held. A few snapshots per table: readers of an
// older snapshot and of the newest one do not evict each other; the oldest
// entries go first.
void Environment::remember_check(const std::pair<unsigned int, uint64_t>& key, const CheckedTree& result) const {
  checked_[key] = result;
  while (checked_.size() > kCheckedEntries) {
    auto oldest = checked_.begin();
    for (auto it = checked_.begin(); it != checked_.end(); ++it)
      if (it->first.second < oldest->first.second) oldest = it;
    checked_.erase(oldest);
  }
}

void Environment::carry_checks(uint64_t base) const {
  std::lock_guard<std::mutex> lock(checked_mu_);
  std::vector<std::pair<unsigned int, CheckedTree>> passed;
  for (const auto& [key, result] : checked_)
    if (key.second == base && result.write.ok()) passed.emplace_back(key.first, result);
  for (const auto& [tree, result] : passed)  // an entry a reader of base + 1 made meanwhile stays
    if (checked_.find({tree, base + 1}) == checked_.end()) remember_check({tree, base + 1}, result);
}

Status Environment::copy_compact(const std::filesystem::path& dest) const {
  // LMDB's copy walks every page as it stands: check them first (a damaged
  // one would stop the copy, or this process).
  {
    auto txn = begin_read();
    if (!txn.ok()) return txn.status();
    // With the overflow headers: the copy needs every page accounted for
    // (LMDB's own count fails it with a bare MDB_INCOMPATIBLE otherwise).
    PageCheck check;
    MOCAPDB_RETURN_IF_ERROR(txn->check_pages("", true, check));
    if (!check.problems.empty())
      return Status::Corruption("compacting copy refused: " + check.problems.front());
    if (!check.write_hazards.empty())  // the copy would carry them (LMDB copies the flags)
      return Status::Corruption("compacting copy refused: " + check.write_hazards.front());
  }
  std::error_code ec;
  if (std::filesystem::symlink_status(dest, ec).type() != std::filesystem::file_type::not_found)
    return ec && ec != std::errc::no_such_file_or_directory ? lmdb_status(ec.value(), "create " + dest.string())
                                                           : Status::AlreadyExists(dest.string() + " already exists");
  // Written under a private name and given dest's only when whole: a crash
  // or a full disk midway never leaves a partial copy under dest. Created
  // here, not by LMDB (which would use mode 0666 minus umask).
  // A name of its own (private_file.h), created exclusively, never removed before use.
  std::filesystem::path partial;
  int fd = -1;
  for (int attempt = 0; fd < 0; ++attempt) {
    partial = private_name(dest, "partial");
    fd = ::open(partial.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0664);
    if (fd < 0 && (errno != EEXIST || attempt == 100)) return lmdb_status(errno, "create " + partial.string());
  }
  gate_.enter_shared();
  int rc = mdb_env_copyfd2(env_, fd, MDB_CP_COMPACT);
  gate_.leave_shared();
  if (rc == 0 && ::fsync(fd) != 0) rc = errno;
  if (::close(fd) != 0 && rc == 0) rc = errno;
  if (rc == 0) rc = rename_no_replace(partial, dest);
  if (rc == 0 && (rc = fsync_parent_dir(dest)) != 0) ::unlink(dest.c_str());  // the new name survives a crash too
  if (rc != 0) {
    ::unlink(partial.c_str());
    if (rc == EEXIST) return Status::AlreadyExists(dest.string() + " already exists (created during the copy)");
    return lmdb_status(rc, "compacting copy to " + dest.string());
  }
  return Status::OK();
}

Result<int> Environment::clear_stale_readers() const {
  if (options_.no_lock) return 0;
  int dead = 0;
  int rc = mdb_reader_check(env_, &dead);
  if (rc != 0) return lmdb_status(rc, "check stale readers");
  return dead;
}

}  // namespace mocapdb::storage
