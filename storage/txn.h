// Transactions and cursors over an Environment's tables.
//
// Thread-safety: a ReadTxn, WriteTxn or Cursor belongs to the thread that
// began it; distinct transactions may run in distinct threads at once
// (readers use MDB_NOTLS). Only one WriteTxn exists at a time.
//
// Lifetimes: every std::string_view returned by get(), Cursor::key() and
// Cursor::value() points into the memory map and is valid until the
// transaction ends (in a WriteTxn: until its next put/del/clear, LMDB's
// rule). A Cursor may outlive its transaction object safely: once the
// transaction has ended the cursor is invalid and its status() says so.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <filesystem>
#include <vector>

#include "mocapdb/status.h"
#include "storage/table.h"

struct MDB_txn;
struct MDB_cursor;

namespace mocapdb::storage {

class Environment;
class Cursor;

namespace detail {
// Shared by a transaction and its cursors so cursors can tell the
// transaction has ended (and never touch a freed LMDB cursor).
struct TxnState {
  MDB_txn* txn = nullptr;
  bool write = false;
  std::vector<MDB_cursor*> cursors;  // open cursors, closed when the txn ends
  std::vector<unsigned int> checked_dbis;  // write txns: tables whose pages were checked
  bool wrote = false;                      // write txns: a put, del or clear succeeded (the commit makes a snapshot)
  // Write txns only (one thread): the base snapshot's page owners for
  // check_longer_runs, built once: its trees' pages, and those plus the
  // free list's entries.
  std::vector<std::uint64_t> base_tree_pages, base_owners;
  bool base_owners_ready = false;
};
}  // namespace detail

// What ReadTxn::check_pages found.
struct PageCheck {
  std::uint64_t pages = 0;            // tree pages read (and overflow headers, when asked)
  std::vector<std::string> problems;  // "table: page N: what is wrong" (at most 20)
  // Damage that only a write would act on (a page of the file carrying
  // LMDB's in-memory marks: a write would change it in place in the
  // read-only map). Reads go on; writes, verify and compact refuse.
  std::vector<std::string> write_hazards;
  bool skipped = false;               // the file's map could not be located: nothing was checked
  // A whole-file check with overflow headers (check_pages("", true, ..)):
  // the pages up to the snapshot's last that no tree, overflow run or
  // free-list record claims (pages_accounted: when counted).
  bool pages_accounted = false;
  std::uint64_t unowned_pages = 0;
  // Overflow runs longer than their values (first page past the value,
  // count), when headers were read: LMDB frees them whole.
  std::vector<std::pair<std::uint64_t, std::uint64_t>> longer_runs;
  // The whole-file check's problems all come from ownership (a page of two
  // owners through the free list, pages nothing owns, a page past the
  // snapshot's last): the trees themselves hold and their records can be read.
  bool ownership_only = false;
  std::size_t ownership_problems = 0;  // of `problems`: a live page listed as free, one past the last, pages unowned
};

// The file's two LMDB meta pages, read before LMDB opens it (LMDB 0.9 maps
// the file with the newer one's page size and reads its roots unchecked: a
// damaged meta page stopped the process inside mdb_env_open): LMDB's mark
// and version, a page size both share, roots within the file and the
// snapshot's last page, transaction ids of the right parity one apart.
// Corruption naming the meta page (NotSupported for another data version);
// OK for a missing or empty file (LMDB creates or reports it).
Status check_meta_pages(const std::filesystem::path& file);

// What restore_meta_pages found and kept.
struct MetaRestore {
  std::string damage;             // what check_meta_pages found in the source
  int used = -1;                  // the meta page (0 or 1) whose snapshot the copy opens
  std::uint64_t txnid = 0;        // its transaction id
  bool mended = false;            // LMDB's constants in that page were wrong and are set right
  bool free_list_dropped = false; // its free list's root was damaged: the copy has no free list (its pages unused)
  bool whole_file_checks = false; // the copy's whole-file page check found nothing (but the dropped free list's pages)
  bool id_from_free_list = false; // the ids no pair: txnid is its free list's last key, not the id it read
  bool other_read = false;        // the other page could be read: other_txnid is its id as it reads
  std::uint64_t other_txnid = 0;  // (perhaps the damage itself)
  std::uint64_t other_free_key = 0;  // the other page's free list's last key (its commit when it freed pages; 0: none)
  std::uint64_t source_bytes = 0;    // the source's size
  // The copy grown past the source's size to the kept snapshot's last page
  // (the source was cut short and no snapshot held as it is): its size.
  // Open it with EnvOptions::readable_bytes = source_bytes, so that every
  // page check takes the pages past the source's end (zeros) as outside
  // the file. 0: the copy is the source's size.
  std::uint64_t grown_to = 0;
};

// For a file check_meta_pages refuses: writes `copy` (created; AlreadyExists
// if present), the file's bytes with both meta pages rebuilt from one of
// them, so that LMDB opens that page's snapshot. LMDB's constants in a page
// are set right (mark, version, meta flag; the page size: where meta page
// 1 lies; a map size past 2^46, a last page out of range or below the
// roots: the file's). A page whose catalog root lies outside the file is
// no candidate; one whose free list's root does is taken without a free
// list (its pages stay unused; the tables are whole). An id below its free
// list's last key is taken as damaged as check_meta_pages decides. With
// the ids a pair (each of its page's parity, one apart) the newer is tried
// first, the last commit; else each page's id is its free list's last key,
// the later first (without those keys: a page needing no mending, of its
// page's parity, the later last page, the higher id). Each is followed by
// itself without its free list when that list's own pages are damaged.
// The first whose catalog and free list hold in the copy is kept (else
// the first LMDB opens). The older page's snapshot is the commit before
// the newer one, whose pages no later commit reuses, so it is whole in the
// copy; when it is kept, the newer commit is not in the copy. Never writes
// `source`. NotFound (no source), NotSupported (both pages of another data
// version), FailedPrecondition when the metas hold, Corruption when no
// page can be restored (no copy left), IOError writing the copy.
[[nodiscard]] Result<MetaRestore> restore_meta_pages(const std::filesystem::path& source,
                                                     const std::filesystem::path& copy);

// restore_meta_pages for any file LMDB cannot read as it is, its meta pages
// damaged or not (then `damage` is empty and the newer page is tried
// first): a newer snapshot whose catalog is damaged (the older one is
// kept: the newer commit is not in the copy; a damaged free list costs
// only the free list, as above), or a file cut short through a tree. Every
// candidate is tried on the file as it is first; only when none holds so,
// each again in a copy grown to its last page (see grown_to; restore_meta_pages
// never grows its copy), to be opened with EnvOptions::readable_bytes =
// source_bytes. The same errors, but FailedPrecondition.
[[nodiscard]] Result<MetaRestore> restore_snapshot(const std::filesystem::path& source,
                                                   const std::filesystem::path& copy);

// Test seam: the page check finds the map as on btrfs, where
// /proc/self/maps does not name the file (from a catalog record instead).
// Affects Environments whose map is looked up after the call.
void hide_proc_maps_for_testing(bool hidden);

// A read-only snapshot. Move-only; the destructor ends the transaction.
class ReadTxn {
 public:
  ReadTxn(ReadTxn&& other) noexcept;
  ReadTxn& operator=(ReadTxn&& other) noexcept;
  ReadTxn(const ReadTxn&) = delete;
  ReadTxn& operator=(const ReadTxn&) = delete;
  ~ReadTxn();

  // The value stored under key. NotFound if absent; the view is valid
  // until the transaction ends.
  Result<std::string_view> get(Table table, std::string_view key) const;
  // A cursor over `table`; check Cursor::status() if it is not valid().
  Cursor cursor(Table table) const;
  // Number of entries (key/value pairs, counting duplicates).
  Result<uint64_t> entries(Table table) const;
  // LMDB's transaction id: the snapshot this transaction sees (a write
  // transaction: the id it will commit as).
  uint64_t snapshot_id() const;
  // The committed snapshot whose pages this transaction reads from the map:
  // snapshot_id(), or for a write transaction the one it began from.
  uint64_t base_snapshot() const;
  // Checks the B-tree pages of this snapshot that reading `table` ("" =
  // every table) goes through: the table catalog's and the table's own, each
  // page's header, node bounds and key order, and that every value's
  // overflow pages lie inside the file (with overflow_headers, also that
  // their headers say so; one more page read per large value). LMDB keeps
  // no page checksums and its cursors trust those bounds: a damaged page
  // header or node pointer makes them read out of the page or abort. Every
  // get() and cursor runs this first, once per table and snapshot (cached
  // by the Environment), and fails with the first problem as Corruption. A
  // write transaction checks the snapshot it began from (base_snapshot()),
  // before its first get, cursor, put, del or clear of each table, and the
  // catalog and free list when it begins: the pages it copies and changes
  // are those, and its own dirty copies are LMDB's. Every page has one
  // owner within a walk (a tree page, a page of one overflow run by its
  // header's length when read, or a free-list entry): a page reached twice
  // is a problem. With "" and overflow_headers, while this snapshot's meta
  // page names the catalog and free list, the walk covers the whole file
  // and a page up to the snapshot's last that nothing owns is one too (a
  // healthy LMDB file has none). Problems go to `out`; the Status is for
  // the check itself.
  Status check_pages(std::string_view table, bool overflow_headers, PageCheck& out) const;
  // The same for LMDB's free list (its table of reusable pages; check_pages
  // with "" includes it), and that it names no page in use (every tree is
  // walked for that, values by length; their own damage is not reported
  // here). Its root is read from this snapshot's meta page, which a commit
  // two transactions later rewrites: found is false then, and nothing was
  // checked.
  Status check_free_list(PageCheck& out, bool& found) const;
  // Only the free list's own pages (what a read of it follows), as above
  // but without walking the trees in use: for reads that count it.
  Status check_free_list_tree(PageCheck& out, bool& found) const;
  // The same for the table catalog (LMDB's list of named tables, which
  // opening a table searches), found from the meta page as above.
  Status check_catalog(PageCheck& out, bool& found) const;
  // That each page range of `runs` (from check_pages' longer_runs: the
  // pages of an overflow run past its value) is owned by nothing else in
  // the snapshot: no tree page, no other value, no free-list entry; else a
  // problem, named under `what`. Walks every tree (values by length).
  Status check_longer_runs(const std::vector<std::pair<std::uint64_t, std::uint64_t>>& runs, std::string_view what,
                           PageCheck& out) const;
  // Only the pages a lookup of `key` in `table` passes, root to leaf (each
  // checked whole): for reading a table that fails check_pages around its
  // damage (salvage), with an unchecked() handle once this found nothing.
  Status check_path(std::string_view table, std::string_view key, PageCheck& out) const;
  bool active() const { return state_ && state_->txn != nullptr; }
  // Ends the transaction now (releases the snapshot); idempotent.
  void end();

 protected:
  ReadTxn(const Environment* env, std::shared_ptr<detail::TxnState> state);
  Status check_usable(Table table) const;
  // check_usable, then the table's pages, once per snapshot (and, in a
  // write transaction, once per transaction).
  Status check_readable(Table table) const;

  const Environment* env_ = nullptr;
  std::shared_ptr<detail::TxnState> state_;

 private:
  friend class Environment;
};

enum class PutFlags : uint32_t {
  kOverwrite = 0,   // replace an existing value (or add a duplicate in a kDupSort table)
  kNoOverwrite,     // AlreadyExists if the key is present
  kAppend,          // key must sort after every existing key (fast bulk load); else AlreadyExists
  kNoDupData,       // kDupSort tables: AlreadyExists if this key/value pair exists
  kAppendDup,       // kDupSort tables: value must sort after the key's existing values
};

// The write transaction handed to Environment::write's callback. Not
// movable; it lives only inside write(), which commits it. A put that fails
// with AlreadyExists, or a del with NotFound, leaves it usable; after any
// other failure later operations fail too and fn should return the error.
// After a full map, write() retries fn from scratch on a larger map.
class WriteTxn : public ReadTxn {
 public:
  WriteTxn(const WriteTxn&) = delete;
  WriteTxn& operator=(const WriteTxn&) = delete;
  WriteTxn(WriteTxn&&) = delete;
  WriteTxn& operator=(WriteTxn&&) = delete;

  // In a table sealed with kRequire the value is stored with its seal
  // (storage/seal.h). REQUIRES: key and value do not point into the memory
  // map (e.g. a view from get() or a cursor): copy them first, the put may
  // move the page they lie on before it reads them.
  Status put(Table table, std::string_view key, std::string_view value,
             PutFlags flags = PutFlags::kOverwrite);
  // Deletes the key (all its values in a kDupSort table). NotFound if absent.
  Status del(Table table, std::string_view key);
  // Deletes one key/value pair of a kDupSort table. NotFound if absent.
  Status del_dup(Table table, std::string_view key, std::string_view value);
  // Removes every entry of the table (the table itself stays).
  Status clear(Table table);

  // True once an operation hit a full map; write() then retries.
  bool map_full() const { return map_full_; }

 private:
  friend class Environment;
  WriteTxn(const Environment* env, std::shared_ptr<detail::TxnState> state)
      : ReadTxn(env, std::move(state)) {}
  Status before_write(Table table, bool is_put);
  // Before a put or del replaces the value under `key` (not a kDupSort
  // table's: its values are small): when that value lies on overflow pages
  // of the file, their header, whose run LMDB frees or rewrites in place
  // (page_check.cpp). Corruption names the page.
  Status check_replaced_value(Table table, std::string_view key);
  Status note(int rc, std::string_view what);  // maps rc, remembers a full map

  bool map_full_ = false;
};

// Iterates a table in key order (and values of a key in value order for
// kDupSort tables). Positioning calls return valid(); at the end, or on an
// error, the cursor is invalid and status() tells which (OK at the end).
// Move-only; closing is automatic.
class Cursor {
 public:
  Cursor(Cursor&& other) noexcept;
  Cursor& operator=(Cursor&& other) noexcept;
  Cursor(const Cursor&) = delete;
  Cursor& operator=(const Cursor&) = delete;
  ~Cursor();

  bool first();
  bool last();
  bool next();       // next entry (next duplicate first, in kDupSort tables)
  bool prev();
  bool seek(std::string_view key);        // first key >= key (lower bound; "" = first)
  bool seek_exact(std::string_view key);  // exactly key, else invalid
  // kDupSort tables:
  bool next_key();    // first value of the next key
  bool first_dup();   // first value of the current key
  bool next_dup();    // next value of the current key; invalid after the last
  bool seek_dup(std::string_view key, std::string_view value);  // first value >= value of key
  Result<uint64_t> count_dups() const;    // values of the current key

  bool valid() const { return valid_; }
  // REQUIRES: valid(). Views valid until the transaction ends. In a sealed
  // table (Table::seal) value() is the payload; when the value fails its
  // seal the cursor stays valid (iteration goes on past a damaged record),
  // value() is empty and value_status() says why.
  std::string_view key() const { return key_; }
  std::string_view value() const { return value_; }
  // REQUIRES: valid(). OK, or the Corruption of the current value's seal.
  const Status& value_status() const { return value_status_; }
  // REQUIRES: valid(). The current value carried a valid seal (false in an
  // unsealed table, and for a value taken without one under kAccept).
  bool value_sealed() const { return value_sealed_; }
  // OK unless an error (not the end of the table) stopped the cursor.
  const Status& status() const { return status_; }

 private:
  friend class ReadTxn;
  Cursor(std::shared_ptr<detail::TxnState> state, MDB_cursor* cursor, Status status);
  bool move(int op, std::string_view key = {}, std::string_view value = {});
  void close();

  std::shared_ptr<detail::TxnState> state_;
  MDB_cursor* cursor_ = nullptr;
  std::string_view key_;
  std::string_view value_;
  bool valid_ = false;
  Status status_;
  Status value_status_;
  bool value_sealed_ = false;
  SealMode seal_ = SealMode::kNone;
  std::string_view table_name_;  // owned by the Environment
};

}  // namespace mocapdb::storage
