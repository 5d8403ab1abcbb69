// Environment: one LMDB database file (MDB_NOSUBDIR) plus LMDB's
// "<file>-lock", its named tables, and the write path with automatic map
// growth. storage/ knows nothing about motion; see storage/FORMAT.md.
//
// Thread-safety: an Environment may be shared by threads. Transactions
// belong to the thread that began them. Only one write transaction runs at
// a time (a second writer, in this or another process, blocks until the
// first ends). Many readers (threads and processes) run beside the writer
// and see consistent snapshots.
//
// A file may be opened only once per process at a time (LMDB's rule: a
// second open would break its locks); open() returns Busy otherwise.
// REQUIRES: every transaction and cursor ends before the Environment dies.
#pragma once

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "mocapdb/status.h"
#include "storage/fault.h"
#include "storage/resize_gate.h"
#include "storage/table.h"
#include "storage/txn.h"

struct MDB_env;
struct MDB_envinfo;

namespace mocapdb::storage {

struct EnvOptions {
  // Open with MDB_RDONLY: no writes, no table creation; works on a file
  // the process cannot write. The lock file must be creatable/writable in
  // the file's folder, unless the file lives on a read-only file system
  // (then LMDB runs without it) or no_lock is set. Fixed at open.
  bool read_only = false;
  // Create the file if it does not exist (ignored when read_only).
  bool create_if_missing = true;
  // Bytes of address space mapped at first; grows by doubling when full.
  // An existing file keeps its recorded size if that is larger. Cheap:
  // address space only, the file grows with the data.
  uint64_t initial_map_size = 64ull << 20;
  // Growth stops here (at most 2^46 bytes); a transaction that still does
  // not fit gets ResourceExhausted and nothing of it is written.
  uint64_t max_map_size = 1ull << 40;
  // Most named tables this Environment can open (LMDB maxdbs). Fixed at open.
  uint32_t max_tables = 32;
  // Reader slots in the lock file, shared by all processes (LMDB maxreaders).
  // Only the first process to open the file sets it.
  uint32_t max_readers = 126;
  // MDB_NOSYNC: commits are not flushed to disk. Survives a process crash,
  // not a power loss. Tests only.
  bool no_sync = false;
  // MDB_NOLOCK: no lock file at all. Only for read_only use of a file that
  // no process writes (e.g. on read-only media where the folder is not
  // writable). REQUIRES: read_only.
  bool no_lock = false;
  // A file grown past what it holds (salvage's copy of a file cut short,
  // restore_snapshot): the bytes from its start that hold its pages; every
  // page check takes the pages at or past this as outside the file, so a
  // tree page or overflow run there is refused before LMDB reads its
  // zeros. The open itself does not refuse a tree reaching past it (each
  // read's check does). 0: the whole file. REQUIRES: read_only.
  uint64_t readable_bytes = 0;
  // Test seam, not owned; must outlive the Environment. When null, the
  // MOCAPDB_FAULT environment variable is read (see ScriptedFaults).
  FaultInjector* faults = nullptr;
};

struct TableStats {
  std::string name;
  TableFlags flags = TableFlags::kNone;
  uint64_t entries = 0;
  uint32_t depth = 0;
  uint64_t branch_pages = 0;
  uint64_t leaf_pages = 0;
  uint64_t overflow_pages = 0;
  uint64_t bytes = 0;  // (branch + leaf + overflow) pages * page size
};

struct EnvStats {
  std::vector<TableStats> tables;  // every named table in the file, by name
  uint64_t map_size = 0;           // bytes currently mapped
  uint64_t file_size = 0;          // bytes on disk
  uint32_t page_size = 0;
  uint64_t used_pages = 0;         // last page number + 1
  uint64_t free_pages = 0;         // pages on LMDB's free list (reusable)
  uint64_t last_txn_id = 0;
  uint32_t max_readers = 0;
  uint32_t readers_used = 0;       // reader slots in use (all processes)
  int stale_readers_cleared = 0;   // by mdb_reader_check at open
};

class Environment {
 public:
  // Opens (or creates) the database file. Errors: NotFound (no file and
  // create_if_missing false, or read_only), Busy (already open in this
  // process), Corruption (not an LMDB file), NotSupported (LMDB version),
  // IOError (permissions, ...), InvalidArgument (bad options or
  // MOCAPDB_FAULT). New files get mode 0664 minus the umask.
  static Result<std::unique_ptr<Environment>> open(const std::filesystem::path& file,
                                                   const EnvOptions& options);
  ~Environment();
  Environment(const Environment&) = delete;
  Environment& operator=(const Environment&) = delete;

  // Runs fn in a write transaction and commits. On a full map (in a put or
  // in the commit) the transaction is aborted, the map doubled (up to
  // max_map_size) and fn run again from scratch, so fn must be re-runnable
  // (no side effects outside the transaction). Growing waits until every
  // transaction of this process has ended. A non-OK Status from fn
  // aborts (nothing written) and is returned. Errors: NotSupported when
  // read_only; ResourceExhausted when max_map_size is reached;
  // FailedPrecondition if the map must grow while this thread holds a
  // ReadTxn (end it first); ResourceExhausted when the disk is full or the
  // file size limit is reached; what fn or the commit returned.
  Status write(const std::function<Status(WriteTxn&)>& fn);

  // A snapshot of the last committed state. ResourceExhausted when all
  // reader slots are taken.
  Result<ReadTxn> begin_read() const;

  // The named table, opened once and cached (cheap afterwards). Created,
  // with `flags`, in its own write transaction if missing (NotFound instead
  // when read_only). InvalidArgument if the table exists with other flags
  // or the name is empty; ResourceExhausted beyond max_tables.
  // REQUIRES: not called from inside write() (FailedPrecondition).
  Result<Table> table(std::string_view name, TableFlags flags = TableFlags::kNone);

  // mdb_stat-style figures for every table and the file.
  // REQUIRES: not called from inside write() (FailedPrecondition).
  Result<EnvStats> stats() const;

  // Writes a compacted copy (free pages omitted) to dest, which must not
  // exist (AlreadyExists), then fsyncs it and its directory. Runs as a
  // reader: writers are not blocked, except that a write of this process
  // that must grow the map waits for the copy (the resize gate is held
  // shared throughout), and new transactions wait behind that resize.
  Status copy_compact(const std::filesystem::path& dest) const;

  // Clears reader slots left by dead processes; returns how many.
  Result<int> clear_stale_readers() const;

  uint64_t map_size() const;
  const std::filesystem::path& path() const { return path_; }
  bool read_only() const { return options_.read_only; }
  uint64_t readable_bytes() const { return options_.readable_bytes; }
  FaultInjector* faults() const { return faults_; }

 private:
  friend class ReadTxn;
  friend class WriteTxn;
  struct TableEntry {
    std::string name;
    unsigned int dbi;
    TableFlags flags;
  };
  enum class Attempt { kDone, kMapFull };

  Environment(MDB_env* env, std::filesystem::path path, const EnvOptions& options);
  Status finish_open();
  Status check_not_truncated(const MDB_envinfo& info) const;
  bool writing_on_this_thread() const;
  Status explain_write_failure(int rc, const std::string& what) const;
  Status open_main_dbi();
  Status begin_raw(bool write, detail::TxnState& state) const;
  void end_txn(detail::TxnState& state) const;        // abort, release the gate
  int commit_txn(detail::TxnState& state) const;      // commit, release the gate; LMDB rc
  Attempt write_once(const std::function<Status(WriteTxn&)>& fn, Status& result);
  Status grow_map(uint64_t seen_size);
  Status adopt_resized_map() const;
  // REQUIRES: tables_mu_ held. wanted == nullptr accepts the stored flags.
  Result<Table> open_table_locked(const std::string& name, const TableFlags* wanted, bool create);
  Result<Table> open_table_once(const std::string& name, const TableFlags* wanted, bool create);
  Result<std::vector<std::string>> table_names() const;
  Result<std::vector<Table>> all_tables() const;  // every table in the file, opened
  // ReadTxn::check_pages of `table` for txn's snapshot, cached per table:
  // OK, or Corruption naming the first problem.
  Status checked_pages(const ReadTxn& txn, Table table) const;
  // The same for LMDB's free list and table catalog (a write transaction
  // reads and rewrites both when it commits).
  Status checked_core(const ReadTxn& txn) const;
  // Where the file is mapped: from /proc/self/maps, or else from a catalog
  // record read in a read transaction of its own (page_check.cpp); a find
  // is kept until the next remap. REQUIRES: a transaction of this
  // Environment is active (so no remap runs).
  Result<std::pair<const unsigned char*, uint64_t>> map_region() const;
  // After a commit of this process from snapshot `base`: the trees checked
  // at base hold at base + 1 too (LMDB wrote the new pages from memory).
  void carry_checks(uint64_t base) const;
  // checked()'s results: (tree, snapshot id) -> OK or Corruption, for
  // reads and for writes (PageCheck::write_hazards count only there).
  struct CheckedTree {
    Status read, write;
  };
  void remember_check(const std::pair<unsigned int, uint64_t>& key, const CheckedTree& result) const;
  // The cache behind both: `tree` is a table's dbi, or 0 / 1 for LMDB's own.
  Status checked(const ReadTxn& txn, unsigned int tree, const std::function<Status(PageCheck&)>& run) const;

  MDB_env* env_;
  std::filesystem::path path_;
  std::string registry_key_;
  EnvOptions options_;
  std::unique_ptr<FaultInjector> owned_faults_;
  FaultInjector* faults_ = nullptr;
  int stale_readers_cleared_ = 0;
  unsigned int main_dbi_ = 0;                     // LMDB's unnamed DB: lists the tables
  mutable std::atomic<uint64_t> mapped_size_{0};  // changed only under gate_ exclusive
  mutable ResizeGate gate_;
  mutable std::mutex tables_mu_;
  std::map<std::string, std::unique_ptr<TableEntry>, std::less<>> tables_;
  static constexpr std::size_t kCheckedEntries = 64;
  mutable std::mutex checked_mu_;
  mutable std::map<std::pair<unsigned int, uint64_t>, CheckedTree> checked_;
  // map_region()'s cache, valid while map_generation_ (bumped under gate_
  // exclusive, before every remap) is the one it was found for.
  struct MapRegion {
    std::mutex mu;
    uint64_t generation = ~uint64_t{0};
    const unsigned char* base = nullptr;
    uint64_t size = 0;
  };
  mutable MapRegion map_region_;
  mutable std::atomic<uint64_t> map_generation_{0};
};

}  // namespace mocapdb::storage
