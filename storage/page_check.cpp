// The structural page check of ReadTxn::check_pages (storage/txn.h).
//
// LMDB 0.9 keeps no page checksums and trusts what it reads: a damaged node
// pointer or page header sends its cursors out of the page (a segfault) or
// into mdb_cassert (an abort). This walks one snapshot's B-trees straight
// from the memory map, with LMDB 0.9's on-disk layout (mdb.c: MDB_db,
// MDB_page, MDB_node; stable across 0.9.x), and checks every bound LMDB's
// own reads rely on before any cursor or lookup of the engine reads there.
// The catalog is read through LMDB (its leaf holding each table's record is
// checked after): a damaged catalog branch page is beyond this check.
// Every page has one owner within a walk (a tree page, a page of one
// overflow run, a free-list entry), so a pointer moved to another live page
// or a run lengthened over one is found; a whole-file walk also finds pages
// nothing owns. What it cannot see: a value's bytes (the engine's seals
// cover those) and damage that leaves every bound and owner plausible.
#include <fcntl.h>
#include <lmdb.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <set>
#include <string>
#include <vector>

#include "storage/env.h"
#include "storage/keys.h"
#include "storage/lmdb_status.h"
#include "storage/txn.h"

namespace mocapdb::storage {
namespace {

// mdb.c's layout, 64-bit pgno_t / size_t.
constexpr std::size_t kPageHeader = 16;  // mp_pgno u64, mp_pad u16, mp_flags u16, mp_lower u16, mp_upper u16
constexpr std::size_t kNodeHeader = 8;   // mn_lo, mn_hi, mn_flags, mn_ksize (u16 each)
constexpr std::size_t kDbRecord = 48;    // MDB_db
constexpr std::size_t kDbRoot = 40;      // MDB_db::md_root
constexpr std::uint16_t kBranch = 0x01, kLeaf = 0x02, kOverflow = 0x04, kLeaf2 = 0x20, kSubPage = 0x40;
// P_DIRTY, P_LOOSE, P_KEEP: in-memory states, never on a page of the file
// (a sub-page inside a node keeps the P_DIRTY it was made with).
constexpr std::uint16_t kMemoryFlags = 0x10 | 0x4000 | 0x8000;
constexpr std::uint16_t kBigData = 0x01, kSubData = 0x02, kDupData = 0x04;
constexpr std::uint64_t kNoRoot = ~std::uint64_t{0};
constexpr int kMaxDepth = 64;
constexpr std::size_t kMaxProblems = 20;
template <typename T>
T load(const unsigned char* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

std::uint16_t load_u16_at(const unsigned char* p, std::size_t off) { return load<std::uint16_t>(p + off); }

unsigned int major_of(dev_t d) { return major(d); }
unsigned int minor_of(dev_t d) { return minor(d); }

constexpr std::uint16_t kDupSortFlag = 0x04;  // MDB_DUPSORT in an MDB_db's md_flags

// What a tree holds, which decides the node flags LMDB accepts in it: a
// node marked as duplicates in a table without them sends LMDB's cursor
// through a sub-cursor it never made (a crash, found by fuzz/pages_fuzz).
// kDupFixedTable: duplicates of one size (MDB_DUPFIXED), kept packed.
enum class Kind { kTable, kDupTable, kDupFixedTable, kCatalog, kFreeList };
constexpr std::uint16_t kDupFixedFlag = 0x10;  // MDB_DUPFIXED

Kind kind_of_record(const unsigned char* rec) {
  const std::uint16_t flags = load_u16_at(rec, 4);
  if (!(flags & kDupSortFlag)) return Kind::kTable;
  return (flags & kDupFixedFlag) ? Kind::kDupFixedTable : Kind::kDupTable;
}

// A table's record in the catalog names only the flags the engine creates
// tables with (MDB_DUPSORT, MDB_DUPFIXED): LMDB takes its key comparison
// from them, and every check here compares as LMDB's default order does.
bool table_flags_fit(const unsigned char* rec) { return (load_u16_at(rec, 4) & ~(kDupSortFlag | kDupFixedFlag)) == 0; }

// A table found in a catalog walk.
struct FoundTable {
  std::string name;
  std::uint64_t root;
  Kind kind;
};


int compare_keys(std::string_view a, std::string_view b) {  // LMDB's default order (memcmp, then length)
  const int c = std::memcmp(a.data(), b.data(), std::min(a.size(), b.size()));
  if (c != 0) return c;
  return a.size() < b.size() ? -1 : a.size() > b.size() ? 1 : 0;
}

class Walker {
 public:
  // owners: claim every page in a bitmap (not for a lookup's path, which
  // depth bounds, and whose callers would pay the bitmap per key).
  Walker(const unsigned char* map, std::uint64_t page_size, std::uint64_t last_page, PageCheck& out, bool owners = true)
      : map_(map), psize_(page_size), last_(last_page), out_(&out), owners_(owners) {
    if (owners_) used_.assign((last_page + 64) / 64, 0);
  }

  // The tree rooted at `root`, named `what` in problems. ordered_keys:
  // LMDB's default key order holds (every engine table; not the free
  // list's integer keys).
  void tree(std::uint64_t root, const std::string& what, bool overflow_headers, Kind kind) {
    if (root == kNoRoot) return;
    kind_ = kind;
    ordered_keys_ = kind != Kind::kFreeList;  // the free list's keys are native integers
    page_lists_ = kind == Kind::kFreeList;    // the free list: each value a count and that many page numbers
    std::string_view last_key;  // into the map, which outlives the walk
    bool have_last = false;
    page(root, what, 0, overflow_headers, last_key, have_last, /*descend=*/true, /*leaf2_width=*/0);
  }
  // One page's header and nodes, its children not visited (a catalog leaf).
  void single_page(std::uint64_t pgno, const std::string& what) {
    kind_ = Kind::kCatalog;
    ordered_keys_ = true;
    page_lists_ = false;
    std::string_view last_key;  // into the map, which outlives the walk
    bool have_last = false;
    page(pgno, what, 0, false, last_key, have_last, /*descend=*/false, /*leaf2_width=*/0);
  }
  bool ok() const { return out_->problems.empty(); }
  bool claimed(std::uint64_t pgno) const {
    return pgno / 64 < used_.size() && (used_[pgno / 64] >> (pgno % 64) & 1) != 0;
  }
  // The tables a catalog walk passes (name, root), from here on.
  void collect_tables(std::vector<FoundTable>* tables) { tables_ = tables; }
  std::vector<std::uint64_t> take_claims() { return std::move(used_); }
  const std::vector<std::uint64_t>& claims() const { return used_; }
  // Problems of ownership alone (see PageCheck::ownership_problems).
  void ownership_problem(const std::string& what, std::uint64_t pgno, const std::string& text) {
    const std::size_t before = out_->problems.size();
    problem(what, pgno, text);
    if (out_->problems.size() > before) ++out_->ownership_problems;
  }
  // The highest page claimed by a tree or a run (free-list entries aside: they are bounded on their own).
  std::uint64_t highest_in_use() const { return highest_; }
  // Problems found from here on go to `out` (the pages claimed so far stay claimed).
  void report_to(PageCheck& out) { out_ = &out; }
  // Pages 2..last not claimed in this walk, and the first of them.
  std::uint64_t unclaimed_up_to(std::uint64_t last, std::uint64_t& first) const {
    std::uint64_t n = 0;
    for (std::uint64_t pgno = 2; pgno <= last; ++pgno)
      if (pgno / 64 >= used_.size() || (used_[pgno / 64] >> (pgno % 64) & 1) == 0) {
        if (n++ == 0) first = pgno;
      }
    return n;
  }
  // The last page a free-list record may name (default: the file's last).
  void listed_pages_up_to(std::uint64_t last) {
    listed_last_ = last;
    if (owners_ && used_.size() < (last + 64) / 64) used_.resize((last + 64) / 64, 0);
  }

  // The pages a lookup of `key` passes from `root` down to its leaf, each
  // checked whole (header and nodes; sub-trees not entered) before the
  // next is chosen as LMDB's search chooses it: the last branch node whose
  // key is <= `key` (node 0 standing for every smaller key).
  void path(std::uint64_t root, std::string_view key, const std::string& what, Kind kind) {
    path_key_ = &key;
    struct Reset {
      const std::string_view*& key;
      ~Reset() { key = nullptr; }
    } reset{path_key_};
    kind_ = kind;
    ordered_keys_ = true;
    page_lists_ = false;
    std::uint64_t pgno = root;
    for (int depth = 0; pgno != kNoRoot; ++depth) {
      const std::size_t before = out_->problems.size();
      std::string_view last_key;  // into the map, which outlives the walk
      bool have_last = false;
      page(pgno, what, depth, false, last_key, have_last, /*descend=*/false, /*leaf2_width=*/0);
      if (out_->problems.size() != before) return;
      const unsigned char* p = map_ + pgno * psize_;
      if ((load<std::uint16_t>(p + 10) & kBranch) == 0) return;  // the leaf: checked
      const std::size_t count = (load<std::uint16_t>(p + 12) - kPageHeader) / 2;
      std::size_t chosen = 0;
      for (std::size_t i = 1; i < count; ++i) {
        const unsigned char* node = p + load<std::uint16_t>(p + kPageHeader + 2 * i);
        const std::string_view k(reinterpret_cast<const char*>(node + kNodeHeader), load<std::uint16_t>(node + 6));
        if (compare_keys(k, key) > 0) break;
        chosen = i;
      }
      const unsigned char* node = p + load<std::uint16_t>(p + kPageHeader + 2 * chosen);
      pgno = load<std::uint16_t>(node) | (std::uint64_t{load<std::uint16_t>(node + 2)} << 16) |
             (std::uint64_t{load<std::uint16_t>(node + 4)} << 32);
    }
  }

 private:
  void problem(const std::string& what, std::uint64_t pgno, const std::string& text) {
    if (out_->problems.size() < kMaxProblems)
      out_->problems.push_back(what + ": page " + std::to_string(pgno) + ": " + text);
  }

  bool page_in_file(std::uint64_t pgno) const { return pgno >= 2 && pgno <= last_; }

  // Every page has one owner: a tree page, a page of one overflow run, or
  // a place in the free list. False when the page was claimed before in
  // this walk (a loop, a pointer to another live page, a run made longer
  // over its neighbour's pages, a live page also listed as free).
  // REQUIRES: pgno <= the last page a free-list record may name.
  bool claim(std::uint64_t pgno) {
    if (!owners_) return true;
    std::uint64_t& word = used_[pgno / 64];
    const std::uint64_t bit = std::uint64_t{1} << (pgno % 64);
    if (word & bit) return false;
    word |= bit;
    return true;
  }
  bool claim_run(std::uint64_t first, std::uint64_t pages, const std::string& what, std::uint64_t named_by) {
    if (pages > 0) highest_ = std::max(highest_, first + pages - 1);
    for (std::uint64_t i = 0; i < pages; ++i)
      if (!claim(first + i)) {
        problem(what, first + i,
                "page " + std::to_string(i) + " of the overflow run at page " + std::to_string(first) +
                    " (named by page " + std::to_string(named_by) + ") is used elsewhere too");
        return false;
      }
    return true;
  }

  // Keys of one page (or sub-page) within [base, base + size): checks the
  // header and every node's bounds; returns false when a node is unusable.
  // leaf2_width: the value size of a DUPFIXED sub-tree (its MDB_db md_pad,
  // which LMDB reads its packed leaves with); 0 elsewhere, where packed
  // leaves have no place.
  void page(std::uint64_t pgno, const std::string& what, int depth, bool overflow_headers, std::string_view& last_key,
            bool& have_last, bool descend, std::size_t leaf2_width) {
    if (depth > kMaxDepth) return problem(what, pgno, "tree deeper than " + std::to_string(kMaxDepth));
    if (!page_in_file(pgno)) return problem(what, pgno, "beyond the file's last page " + std::to_string(last_));
    if (!claim(pgno)) return problem(what, pgno, "reached twice (a loop, a page shared, or a live page listed as free)");
    highest_ = std::max(highest_, pgno);
    ++out_->pages;
    const unsigned char* p = map_ + pgno * psize_;
    if (load<std::uint64_t>(p) != pgno)
      return problem(what, pgno, "its header names page " + std::to_string(load<std::uint64_t>(p)));
    // LMDB clears its in-memory marks before it writes a page; a page of
    // the file marked dirty would be changed in place by a write (in the
    // read-only map: a crash).
    if ((load<std::uint16_t>(p + 10) & kMemoryFlags) && out_->write_hazards.size() < kMaxProblems)
      out_->write_hazards.push_back(what + ": page " + std::to_string(pgno) + ": flags " +
                                   std::to_string(load<std::uint16_t>(p + 10)) +
                                   " mark a page in memory (dirty, loose or kept)");
    const std::uint16_t flags = load<std::uint16_t>(p + 10) & ~kMemoryFlags;
    if (flags != kBranch && flags != kLeaf && flags != (kLeaf | kLeaf2))
      return problem(what, pgno, "page type " + std::to_string(flags) + " is not a tree page");
    if ((flags & kLeaf2) && (leaf2_width == 0 || load<std::uint16_t>(p + 8) != leaf2_width))
      return problem(what, pgno, "a packed leaf outside a fixed-size value tree, or of another value size");
    const unsigned char* end = p + psize_;
    std::vector<std::uint64_t> children;
    if (!nodes(p, end, flags, pgno, what, /*sub=*/false, overflow_headers, last_key, have_last, children, depth,
               descend))
      return;
    if (!descend) return;
    for (std::uint64_t child : children)
      page(child, what, depth + 1, overflow_headers, last_key, have_last, true, leaf2_width);
  }

  bool nodes(const unsigned char* p, const unsigned char* end, std::uint16_t flags, std::uint64_t pgno,
             const std::string& what, bool sub, bool overflow_headers, std::string_view& last_key, bool& have_last,
             std::vector<std::uint64_t>& children, int depth, bool descend) {
    const std::size_t size = static_cast<std::size_t>(end - p);
    const std::uint16_t lower = load<std::uint16_t>(p + 12), upper = load<std::uint16_t>(p + 14);
    const std::string where = sub ? "a sub-page's " : "";
    if (lower < kPageHeader || lower > upper || upper > size || (lower - kPageHeader) % 2 != 0) {
      problem(what, pgno, where + "free-space bounds " + std::to_string(lower) + ".." + std::to_string(upper) +
                              " do not fit a page of " + std::to_string(size) + " bytes");
      return false;
    }
    const std::size_t count = (lower - kPageHeader) / 2;
    // LMDB asserts that a branch page has two children (outside the free list).
    if ((flags & kBranch) && count < 2 && ordered_keys_) {
      problem(what, pgno, "a branch page of " + std::to_string(count) + " children");
      return false;
    }
    if (flags & kLeaf2) {  // DUPFIXED values packed after the header, mp_pad bytes each
      const std::size_t width = load<std::uint16_t>(p + 8);
      if (width == 0 || kPageHeader + count * width > size) {
        problem(what, pgno, where + std::to_string(count) + " packed values of " + std::to_string(width) +
                                " bytes do not fit");
        return false;
      }
      for (std::size_t i = 0; i < count; ++i)
        if (!ordered(std::string_view(reinterpret_cast<const char*>(p + kPageHeader + i * width), width), what,
                     pgno, last_key, have_last))
          return false;
      return true;
    }
    std::string_view branch_last;
    for (std::size_t i = 0; i < count; ++i) {
      const std::uint16_t at = load<std::uint16_t>(p + kPageHeader + 2 * i);
      if (at < upper || at % 2 != 0 || at + kNodeHeader > size) {
        problem(what, pgno, where + "node " + std::to_string(i) + " at offset " + std::to_string(at) +
                                " lies outside the page's node area");
        return false;
      }
      const unsigned char* node = p + at;
      const std::uint16_t lo = load<std::uint16_t>(node), hi = load<std::uint16_t>(node + 2),
                          nflags = load<std::uint16_t>(node + 4), ksize = load<std::uint16_t>(node + 6);
      const unsigned char* key = node + kNodeHeader;
      if (at + kNodeHeader + ksize > size) {
        problem(what, pgno, where + "node " + std::to_string(i) + "'s key of " + std::to_string(ksize) +
                                " bytes runs past the page");
        return false;
      }
      const std::string_view k(reinterpret_cast<const char*>(key), ksize);
      if (flags & kBranch) {
        // A branch's first key is not used (every key below it sorts after
        // the parent's); the others ascend, as LMDB's binary search needs.
        if (i >= 2 && ordered_keys_ && compare_keys(branch_last, k) >= 0) {
          problem(what, pgno, where + "branch keys out of order at node " + std::to_string(i));
          return false;
        }
        branch_last = k;
        const std::uint64_t child = lo | (std::uint64_t{hi} << 16) | (std::uint64_t{nflags} << 32);
        children.push_back(child);
        continue;
      }
      if (!ordered(k, what, pgno, last_key, have_last)) return false;
      if (!node_flags_fit(nflags, sub, what, pgno, i)) return false;
      const std::uint64_t dsize = lo | (std::uint64_t{hi} << 16);
      const unsigned char* data = key + ksize;
      if (nflags & kBigData) {
        if (at + kNodeHeader + ksize + 8 > size) {
          problem(what, pgno, where + "node " + std::to_string(i) + "'s overflow page number runs past the page");
          return false;
        }
        const std::uint64_t first = load<std::uint64_t>(data);
        const std::uint64_t pages = (kPageHeader + dsize + psize_ - 1) / psize_;
        if (!page_in_file(first) || pages > last_ - first + 1) {
          // On a lookup's path only the value looked up is lost: LMDB reads
          // no other value of the leaf (a file cut short through a run).
          if (path_key_ != nullptr && k != *path_key_) continue;
          problem(what, pgno, where + "node " + std::to_string(i) + "'s value of " + std::to_string(dsize) +
                                  " bytes on page " + std::to_string(first) + " runs past the file");
          return false;
        }
        if (overflow_headers || page_lists_) {
          const unsigned char* op = map_ + first * psize_;
          ++out_->pages;
          // A longer run than needed is legitimate (LMDB reuses one in place), past the file is not.
          const std::uint32_t run = load<std::uint32_t>(op + 12);
          if (load<std::uint64_t>(op) != first || load<std::uint16_t>(op + 10) != kOverflow ||
              run < pages || run > last_ - first + 1) {
            problem(what, first, "not the overflow page of " + std::to_string(pages) + " pages that page " +
                                     std::to_string(pgno) + " names");
            return false;
          }
        }
        // The run's own length when its header was read (LMDB frees that many), else the value's.
        const std::uint64_t owned = (overflow_headers || page_lists_) ? load<std::uint32_t>(map_ + first * psize_ + 12) : pages;
        if (owned > pages) out_->longer_runs.emplace_back(first + pages, owned - pages);
        if (!claim_run(first, owned, what, pgno)) return false;
        if (page_lists_ && !page_list(map_ + first * psize_ + kPageHeader, dsize, what, pgno, i)) return false;
        continue;
      }
      if (at + kNodeHeader + ksize + dsize > size) {
        problem(what, pgno, where + "node " + std::to_string(i) + "'s value of " + std::to_string(dsize) +
                                " bytes runs past the page");
        return false;
      }
      if (page_lists_ && !page_list(data, dsize, what, pgno, i)) return false;
      if (nflags & kSubData) {  // a table of the catalog, or a key's values kept as a tree of their own
        if (dsize != kDbRecord) {
          problem(what, pgno, where + "node " + std::to_string(i) + " holds a tree record of " +
                                  std::to_string(dsize) + " bytes");
          return false;
        }
        const std::uint64_t root = load<std::uint64_t>(data + kDbRoot);
        if ((nflags & kDupData) && !values_record_fits(data, what, pgno, i)) return false;
        if (kind_ == Kind::kCatalog && !(nflags & kDupData) && !table_flags_fit(data)) {
          problem(what, pgno, where + "node " + std::to_string(i) + "'s table carries flags " +
                                  std::to_string(load_u16_at(data, 4)) + " (flags it never creates tables with: LMDB would order its keys otherwise)");
          return false;
        }
        if (!(nflags & kDupData) && tables_ != nullptr) tables_->push_back({std::string(k), root, kind_of_record(data)});
        if ((nflags & kDupData) && descend && root != kNoRoot) {
          std::string_view values_last;
          bool values_have = false;
          const std::uint32_t width = load<std::uint32_t>(data);  // md_pad: the values' size, if fixed
          const bool outer = in_values_;
          in_values_ = true;
          page(root, what, depth + 1, overflow_headers, values_last, values_have, true, width);
          in_values_ = outer;
        }
        continue;
      }
      if (nflags & kDupData) {  // a key's values inline, as a sub-page
        const std::uint16_t sflags = load<std::uint16_t>(data + 10) & ~kMemoryFlags;
        // Packed (LEAF2) exactly in a table of fixed-size duplicates: LMDB reads the sub-page by the table's flags.
        const std::uint16_t expected = kind_ == Kind::kDupFixedTable ? (kLeaf | kLeaf2 | kSubPage) : (kLeaf | kSubPage);
        if (dsize < kPageHeader || sflags != expected) {
          problem(what, pgno, where + "node " + std::to_string(i) + " holds no valid sub-page");
          return false;
        }
        std::string_view values_last;
        bool values_have = false;
        std::vector<std::uint64_t> none;
        if (!nodes(data, data + dsize, sflags & ~kSubPage, pgno, what, true, overflow_headers, values_last,
                   values_have, none, depth, descend))
          return false;
      }
    }
    return true;
  }

  // A key's values kept as a tree: LMDB's sub-cursor takes its flags from
  // this record (one marked as duplicates again would need a sub-cursor of
  // its own, which it lacks: a crash found by fuzz/pages_fuzz.cpp). Only key
  // order flags, and packed values exactly when the table's are, of a size.
  bool values_record_fits(const unsigned char* rec, const std::string& what, std::uint64_t pgno, std::size_t i) {
    const std::uint16_t flags = load<std::uint16_t>(rec + 4);
    const bool packed = (flags & kDupFixedFlag) != 0;
    if ((flags & ~(kDupFixedFlag | 0x08 | 0x02)) == 0 && packed == (kind_ == Kind::kDupFixedTable) &&
        (!packed || load<std::uint32_t>(rec) != 0))
      return true;
    problem(what, pgno, "node " + std::to_string(i) + "'s tree of values has flags " + std::to_string(flags) +
                            " and value size " + std::to_string(load<std::uint32_t>(rec)) + ", not its table's kind");
    return false;
  }

  // The flags a node of this tree may carry: none among a key's values
  // (sub-page or sub-tree), a value on overflow pages in a table or the free
  // list, a key's values (inline or as a tree) in a table with duplicates,
  // a table's record in the catalog.
  bool node_flags_fit(std::uint16_t nflags, bool sub, const std::string& what, std::uint64_t pgno, std::size_t i) {
    const std::uint16_t marks = nflags & (kBigData | kSubData | kDupData);
    bool fits = true;
    if (sub || in_values_) fits = marks == 0;
    else if (kind_ == Kind::kTable || kind_ == Kind::kFreeList) fits = (marks & ~kBigData) == 0;
    else if (kind_ == Kind::kDupTable || kind_ == Kind::kDupFixedTable)
      fits = (marks & kBigData) == 0 && (marks == 0 || (marks & kDupData));
    else fits = marks == kSubData;  // the catalog
    if (!fits)
      problem(what, pgno, "node " + std::to_string(i) + "'s flags " + std::to_string(nflags) + " do not belong in " +
                              (sub || in_values_ ? "a key's values"
                               : kind_ == Kind::kDupTable || kind_ == Kind::kDupFixedTable ? "a table with duplicate values"
                               : kind_ == Kind::kCatalog  ? "the table catalog"
                                                          : "a table without duplicate values"));
    return fits;
  }

  // A free-list record: a count, then that many page numbers of the file
  // (LMDB takes pages to reuse from these, and frees none it was not given).
  bool page_list(const unsigned char* value, std::uint64_t size, const std::string& what, std::uint64_t pgno,
                 std::size_t node) {
    const std::uint64_t count = size >= 8 ? load<std::uint64_t>(value) : ~std::uint64_t{0};
    if (count > size / 8 - 1 || size < 8) {
      problem(what, pgno, "node " + std::to_string(node) + " lists " + std::to_string(count) + " pages in " +
                              std::to_string(size) + " bytes");
      return false;
    }
    for (std::uint64_t i = 1; i <= count; ++i) {
      const std::uint64_t listed = load<std::uint64_t>(value + 8 * i);
      if (listed < 2 || listed > listed_last_) {
        problem(what, pgno, "node " + std::to_string(node) + " lists page " + std::to_string(listed) +
                                ", not a page of the file (its last is " + std::to_string(listed_last_) + ")");
        return false;
      }
      if (!claim(listed)) {
        ownership_problem(what, pgno, "node " + std::to_string(node) + " lists page " + std::to_string(listed) +
                                " as free, which a tree, a run or another entry also claims (in use, listed twice, or a damaged tree points there)");
        return false;
      }
    }
    return true;
  }

  bool ordered(std::string_view key, const std::string& what, std::uint64_t pgno, std::string_view& last_key,
               bool& have_last) {
    if (!ordered_keys_) return true;
    if (have_last && compare_keys(last_key, key) >= 0) {
      problem(what, pgno, "keys out of order (a key repeats, or sorts before the one before it)");
      return false;
    }
    last_key = key;
    have_last = true;
    return true;
  }

  const unsigned char* map_;
  std::uint64_t psize_, last_;
  PageCheck* out_;  // where problems go (report_to)
  std::vector<FoundTable>* tables_ = nullptr;
  bool owners_ = true;
  std::vector<std::uint64_t> used_;  // a bit per page: claimed in this walk (owners_)
  std::uint64_t highest_ = 0;
  Kind kind_ = Kind::kTable;
  bool in_values_ = false;  // inside a key's values tree
  bool ordered_keys_ = true;
  bool page_lists_ = false;
  std::uint64_t listed_last_ = last_;
  const std::string_view* path_key_ = nullptr;  // during path(): the key looked up
};

// Where the database file is mapped: LMDB does not say (mdb_env_info's
// me_mapaddr is only a fixed map's), the kernel does, by the file's
// device and inode in /proc/self/maps (the mapping at file offset 0).
std::atomic<bool> g_proc_maps_hidden{false};

Status find_map(MDB_env* env, const unsigned char*& base, std::uint64_t& size) {
  if (g_proc_maps_hidden.load()) return Status::IOError("check pages: /proc/self/maps hidden (test seam)");
  int fd = -1;
  if (int rc = mdb_env_get_fd(env, &fd); rc != 0) return lmdb_status(rc, "check pages: the file");
  struct stat st;
  if (::fstat(fd, &st) != 0) return Status::IOError(std::string("check pages: fstat: ") + std::strerror(errno));
  std::FILE* maps = std::fopen("/proc/self/maps", "r");
  if (maps == nullptr) return Status::IOError("check pages: /proc/self/maps cannot be read");
  char line[4096];
  base = nullptr;
  while (std::fgets(line, sizeof line, maps) != nullptr) {
    unsigned long long start = 0, end = 0, offset = 0, inode = 0;
    unsigned int major = 0, minor = 0;
    char perms[8] = {};
    if (std::sscanf(line, "%llx-%llx %7s %llx %x:%x %llu", &start, &end, perms, &offset, &major, &minor, &inode) != 7)
      continue;
    if (offset != 0 || inode != static_cast<unsigned long long>(st.st_ino) || major != major_of(st.st_dev) ||
        minor != minor_of(st.st_dev))
      continue;
    base = reinterpret_cast<const unsigned char*>(static_cast<std::uintptr_t>(start));
    size = end - start;
    break;
  }
  std::fclose(maps);
  if (base == nullptr) return Status::IOError("check pages: the database file's map is not in /proc/self/maps");
  return Status::OK();
}

// The map, its page size and the pages the file holds. Pages are bounded
// by the file (a later snapshot's pages beyond this one's last page are
// still inside it, so reading them is safe).
struct MapView {
  const unsigned char* map = nullptr;
  std::uint64_t psize = 0, file_pages = 0, map_pages = 0;
};

// `region`: Environment::map_region's result (the map's start and length).
// `readable`: EnvOptions::readable_bytes (0: the whole file).
Status view_map(MDB_env* env, const Result<std::pair<const unsigned char*, std::uint64_t>>& region,
                std::uint64_t readable, MapView& v) {
  if (!region.ok()) return region.status();
  MDB_stat st;
  if (int rc = mdb_env_stat(env, &st); rc != 0) return lmdb_status(rc, "check pages");
  v.map = region->first;
  const std::uint64_t map_size = region->second;
  v.psize = st.ms_psize;
  int fd = -1;
  struct stat fst;
  if (mdb_env_get_fd(env, &fd) != 0 || ::fstat(fd, &fst) != 0) return Status::IOError("check pages: the file's size");
  std::uint64_t bytes = std::min<std::uint64_t>(static_cast<std::uint64_t>(fst.st_size), map_size);
  if (readable != 0) bytes = std::min(bytes, readable);
  v.file_pages = bytes / v.psize;
  v.map_pages = map_size / v.psize;
  return Status::OK();
}

// The map found from a pointer LMDB returned into it (a catalog record),
// where /proc/self/maps does not name the file (btrfs subvolumes report
// another device there): the pointer's page names its own number, so the
// map starts that many pages before it; accepted when both meta pages are
// mapped there and carry LMDB's magic.
bool view_map_from(MDB_env* env, const unsigned char* inside, MapView& v) {
  MDB_stat st;
  if (mdb_env_stat(env, &st) != 0) return false;
  const std::uint64_t psize = st.ms_psize;
  const auto page = reinterpret_cast<std::uintptr_t>(inside) / psize * psize;
  const std::uint64_t pgno = load<std::uint64_t>(reinterpret_cast<const unsigned char*>(page));
  if (pgno > page / psize) return false;
  const std::uintptr_t base = page - pgno * psize;
  unsigned char resident[2];
  if (::mincore(reinterpret_cast<void*>(base), 2 * psize, resident) != 0) return false;  // not mapped there
  const auto* map = reinterpret_cast<const unsigned char*>(base);
  if (load<std::uint32_t>(map + kPageHeader) != 0xBEEFC0DEu || load<std::uint32_t>(map + psize + kPageHeader) != 0xBEEFC0DEu)
    return false;
  int fd = -1;
  struct stat fst;
  MDB_envinfo info;
  if (mdb_env_get_fd(env, &fd) != 0 || ::fstat(fd, &fst) != 0 || mdb_env_info(env, &info) != 0) return false;
  v.map = map;
  v.psize = psize;
  // The file may have grown past this process's map (another writer): the smaller bounds.
  v.file_pages = std::min<std::uint64_t>(static_cast<std::uint64_t>(fst.st_size), info.me_mapsize) / psize;
  v.map_pages = info.me_mapsize / psize;
  return true;
}

// A core tree's root (0: the free list, 1: the table catalog) from this
// snapshot's meta page, if no later commit has rewritten it yet (LMDB
// alternates two meta pages).
// Also the snapshot's last page number (mm_last_pg): the free list may
// name pages up to it that were never written (loose pages, a freed run
// of the same transaction), past the end of the file.
// The record must also match the transaction's own copy of it (LMDB's
// mdb_stat of tree 0 or 1: depth, page counts, entries): a later commit
// rewriting this meta page in place while it is read would pair this
// snapshot's id with another's roots.
bool core_root(const MapView& v, MDB_txn* txn, std::uint64_t snapshot, int which, std::uint64_t& root,
               std::uint64_t& last_pg) {
  MDB_stat st;
  if (mdb_stat(txn, static_cast<MDB_dbi>(which), &st) != 0) return false;
  for (int m = 0; m < 2; ++m) {
    const unsigned char* meta = v.map + m * v.psize + kPageHeader;
    if (load<std::uint32_t>(meta) != 0xBEEFC0DEu || load<std::uint64_t>(meta + 128) != snapshot) continue;
    const unsigned char* rec = meta + 24 + which * kDbRecord;  // mm_dbs[which]
    if (load<std::uint16_t>(rec + 6) != st.ms_depth || load<std::uint64_t>(rec + 8) != st.ms_branch_pages ||
        load<std::uint64_t>(rec + 16) != st.ms_leaf_pages || load<std::uint64_t>(rec + 24) != st.ms_overflow_pages ||
        load<std::uint64_t>(rec + 32) != st.ms_entries)
      return false;
    root = load<std::uint64_t>(rec + kDbRoot);
    last_pg = load<std::uint64_t>(meta + 120);
    return true;
  }
  return false;
}

// Walks core tree `which` with `walk` (whose claims it adds to); false
// when this snapshot's meta page no longer says where the tree is.
bool walk_core_tree(const MapView& v, MDB_txn* txn, std::uint64_t snapshot, int which, Walker& walk) {
  std::uint64_t root = kNoRoot, last_pg = 0;
  if (v.file_pages < 3 || !core_root(v, txn, snapshot, which, root, last_pg)) return false;
  // Pages a free-list record may name: up to the snapshot's last page, within the map.
  walk.listed_pages_up_to(std::min(last_pg, v.map_pages - 1));
  walk.tree(root, which == 0 ? "the free list" : "the table catalog", false,
            which == 0 ? Kind::kFreeList : Kind::kCatalog);
  return true;
}

// The snapshot's last page (mm_last_pg) within the map, or false as core_root.
bool snapshot_last_page(const MapView& v, MDB_txn* txn, std::uint64_t snapshot, std::uint64_t& last) {
  std::uint64_t root = kNoRoot;
  if (!core_root(v, txn, snapshot, 0, root, last)) return false;
  last = std::min(last, v.map_pages - 1);
  return true;
}

// Every page a snapshot's trees use lies at or below its last page (LMDB
// allocates past it): one above means a damaged pointer or meta page, and a
// write would allocate over it.
void check_in_use_bound(const Walker& walk, std::uint64_t last, PageCheck& out) {
  if (walk.highest_in_use() > last && out.problems.size() < kMaxProblems && ++out.ownership_problems)
    out.problems.push_back("the file: page " + std::to_string(walk.highest_in_use()) +
                           " is in use past the snapshot's last page " + std::to_string(last) +
                           " (a damaged pointer or meta page; a write would allocate over it)");
}

// Claims the pages in use in `snapshot` (the catalog and every table it
// names, read from the map; values by their lengths, not their runs'
// headers). Problems go where `walk` reports them.
bool claim_in_use(const MapView& v, MDB_txn* txn, std::uint64_t snapshot, Walker& walk) {
  std::vector<FoundTable> tables;
  walk.collect_tables(&tables);
  const bool catalog = walk_core_tree(v, txn, snapshot, 1, walk) && walk.ok();  // a damaged catalog names no table to trust
  walk.collect_tables(nullptr);
  if (!catalog) return false;
  for (const auto& t : tables) walk.tree(t.root, t.name, /*overflow_headers=*/false, t.kind);
  return true;
}

Status check_core_tree(MDB_env* env, MDB_txn* txn, const Result<std::pair<const unsigned char*, std::uint64_t>>& region,
                       std::uint64_t readable, std::uint64_t snapshot, int which, PageCheck& out, bool& found) {
  found = false;
  MapView v;
  if (!view_map(env, region, readable, v).ok()) return Status::OK();  // the map not located: nothing checked (found stays false)
  if (v.file_pages < 3) return Status::OK();
  Walker walk(v.map, v.psize, v.file_pages - 1, out);
  found = walk_core_tree(v, txn, snapshot, which, walk);
  return Status::OK();
}

// One table's tree record in the catalog (a pointer into the map), or
// null with a problem (not in the catalog, a record of the wrong size).
Result<const unsigned char*> table_record(MDB_txn* txn, MDB_dbi catalog, std::string_view table, PageCheck& out) {
  MDB_val k{table.size(), const_cast<char*>(table.data())}, v;
  const int rc = mdb_get(txn, catalog, &k, &v);
  if (rc == MDB_NOTFOUND) {
    out.problems.push_back(std::string(table) + ": not in the table catalog");
    return static_cast<const unsigned char*>(nullptr);
  }
  if (rc != 0) return lmdb_status(rc, "check pages: the table catalog");
  if (v.mv_size != kDbRecord) {
    out.problems.push_back("the table catalog: " + std::string(table) + "'s tree record is " +
                           std::to_string(v.mv_size) + " bytes");
    return static_cast<const unsigned char*>(nullptr);
  }
  if (!table_flags_fit(static_cast<const unsigned char*>(v.mv_data))) {
    out.problems.push_back("the table catalog: " + std::string(table) + " carries flags " +
                           std::to_string(load_u16_at(static_cast<const unsigned char*>(v.mv_data), 4)) +
                           " (flags it never creates tables with: LMDB would order its keys otherwise)");
    return static_cast<const unsigned char*>(nullptr);
  }
  return static_cast<const unsigned char*>(v.mv_data);
}

}  // namespace

void hide_proc_maps_for_testing(bool hidden) { g_proc_maps_hidden.store(hidden); }

Result<std::pair<const unsigned char*, std::uint64_t>> Environment::map_region() const {
  std::lock_guard<std::mutex> lock(map_region_.mu);
  const std::uint64_t generation = map_generation_.load();
  if (map_region_.generation == generation)
    return std::pair<const unsigned char*, std::uint64_t>{map_region_.base, map_region_.size};
  const unsigned char* base = nullptr;
  std::uint64_t size = 0;
  if (!find_map(env_, base, size).ok()) {
    // Not named in /proc/self/maps (btrfs reports another device): from a
    // catalog record (LMDB's MAIN_DBI, 1) read in a transaction of its own,
    // so the pointer lies in the map and never in a writer's dirty copy
    // (MDB_NOTLS allows it beside this thread's other transaction).
    MDB_txn* txn = nullptr;
    if (mdb_txn_begin(env_, nullptr, MDB_RDONLY, &txn) == 0) {
      MDB_cursor* c = nullptr;
      MDB_val k, v;
      MapView found;
      if (mdb_cursor_open(txn, 1, &c) == 0) {
        if (mdb_cursor_get(c, &k, &v, MDB_FIRST) == 0 &&
            view_map_from(env_, static_cast<const unsigned char*>(v.mv_data), found)) {
          MDB_envinfo info;
          mdb_env_info(env_, &info);
          base = found.map;
          size = info.me_mapsize;
        }
        mdb_cursor_close(c);
      }
      mdb_txn_abort(txn);
    }
  }
  // Only a success is kept (until the next remap): a failure is looked for again.
  if (base == nullptr) return Status::IOError("check pages: the database file's map cannot be located");
  map_region_.generation = generation;
  map_region_.base = base;
  map_region_.size = size;
  return std::pair<const unsigned char*, std::uint64_t>{base, size};
}

Status ReadTxn::check_free_list(PageCheck& out, bool& found) const {
  found = false;
  if (!active()) return Status::FailedPrecondition("check pages: the transaction has ended");
  MapView v;
  if (!view_map(env_->env_, env_->map_region(), env_->readable_bytes(), v).ok() || v.file_pages < 3) return Status::OK();
  // The pages in use first (the catalog and every table it names, read
  // from the map, values by their lengths), so that a free-list entry
  // naming one of them is found: LMDB would hand that page out again and a
  // write would overwrite live data. Their own damage is not this check's
  // (each table's check reports it); it only leaves pages unclaimed.
  PageCheck in_use;
  Walker walk(v.map, v.psize, v.file_pages - 1, in_use);
  const bool claimed = claim_in_use(v, state_->txn, base_snapshot(), walk);
  walk.report_to(out);
  found = walk_core_tree(v, state_->txn, base_snapshot(), 0, walk);
  std::uint64_t last = 0;
  if (found && claimed && snapshot_last_page(v, state_->txn, base_snapshot(), last)) check_in_use_bound(walk, last, out);
  return Status::OK();
}

Status ReadTxn::check_free_list_tree(PageCheck& out, bool& found) const {
  found = false;
  if (!active()) return Status::FailedPrecondition("check pages: the transaction has ended");
  return check_core_tree(env_->env_, state_->txn, env_->map_region(), env_->readable_bytes(), base_snapshot(), 0, out, found);
}

Status ReadTxn::check_longer_runs(const std::vector<std::pair<std::uint64_t, std::uint64_t>>& runs,
                                  std::string_view what, PageCheck& out) const {
  if (runs.empty()) return Status::OK();
  if (!active()) return Status::FailedPrecondition("check pages: the transaction has ended");
  MapView v;
  if (!view_map(env_->env_, env_->map_region(), env_->readable_bytes(), v).ok() || v.file_pages < 3) return Status::OK();
  // The base snapshot's owners, once per transaction (the base does not
  // change under it): its trees' pages (values by length), and those plus
  // the free list's entries.
  detail::TxnState& st = *state_;
  if (!st.base_owners_ready) {
    PageCheck scratch;  // the trees' own damage is their checks' to report
    Walker walk(v.map, v.psize, v.file_pages - 1, scratch);
    if (claim_in_use(v, st.txn, base_snapshot(), walk)) {
      st.base_tree_pages = walk.claims();
      walk_core_tree(v, st.txn, base_snapshot(), 0, walk);
    }
    st.base_owners = walk.take_claims();
    st.base_owners_ready = true;
  }
  const auto bit = [](const std::vector<std::uint64_t>& bits, std::uint64_t pgno) {
    return pgno / 64 < bits.size() && (bits[pgno / 64] >> (pgno % 64) & 1) != 0;
  };
  for (const auto& [from, count] : runs) {
    // A run whose value's last page is no tree's of the base: this
    // transaction's own copy, spilled to the file (perhaps onto pages the
    // base lists as free); LMDB's to manage.
    if (from == 0 || !bit(st.base_tree_pages, from - 1)) continue;
    for (std::uint64_t pgno = from; pgno < from + count; ++pgno)
      if (bit(st.base_owners, pgno)) {
        out.problems.push_back(std::string(what) + ": page " + std::to_string(pgno) +
                               ": past the value of the overflow run before it, but in use or listed as free"
                               " (the run's length is damaged; LMDB would free the page with it)");
        return Status::OK();
      }
  }
  return Status::OK();
}

Status ReadTxn::check_catalog(PageCheck& out, bool& found) const {
  if (!active()) return Status::FailedPrecondition("check pages: the transaction has ended");
  return check_core_tree(env_->env_, state_->txn, env_->map_region(), env_->readable_bytes(), base_snapshot(), 1, out, found);
}


Status ReadTxn::check_pages(std::string_view table, bool overflow_headers, PageCheck& out) const {
  if (!active()) return Status::FailedPrecondition("check pages: the transaction has ended");
  // The tables' tree records, as this snapshot's catalog holds them. The
  // snapshot's meta page may be rewritten by later commits, so the records
  // come from lookups, and the catalog leaf that holds each is checked.
  std::vector<std::pair<std::string, const unsigned char*>> records;
  const auto record = [&](std::string_view name, const MDB_val& v) {  // a catalog entry
    if (v.mv_size != kDbRecord) {
      out.problems.push_back("the table catalog: " + std::string(name) + "'s tree record is " +
                             std::to_string(v.mv_size) + " bytes");
      return;
    }
    records.emplace_back(std::string(name), static_cast<const unsigned char*>(v.mv_data));
  };
  if (!table.empty()) {
    auto rec = table_record(state_->txn, env_->main_dbi_, table, out);
    if (!rec.ok()) return rec.status();
    if (*rec == nullptr) return Status::OK();
    records.emplace_back(std::string(table), *rec);
  } else {
    MDB_cursor* c = nullptr;
    if (int rc = mdb_cursor_open(state_->txn, env_->main_dbi_, &c); rc != 0)
      return lmdb_status(rc, "check pages: the table catalog");
    MDB_val k, v;
    int rc = mdb_cursor_get(c, &k, &v, MDB_FIRST);
    for (; rc == 0; rc = mdb_cursor_get(c, &k, &v, MDB_NEXT))
      record(std::string_view(static_cast<const char*>(k.mv_data), k.mv_size), v);
    mdb_cursor_close(c);
    if (rc != MDB_NOTFOUND) return lmdb_status(rc, "check pages: the table catalog");
  }
  MapView view;
  if (!view_map(env_->env_, env_->map_region(), env_->readable_bytes(), view).ok()) {
    out.skipped = true;  // the map cannot be found: nothing checked (reads go on as LMDB's)
    return Status::OK();
  }
  const unsigned char* map = view.map;
  const std::uint64_t psize = view.psize, file_pages = view.file_pages;
  if (file_pages < 3) return Status::OK();  // meta pages only: nothing stored
  // A write transaction that has changed a table holds the catalog's path
  // to it as a dirty copy outside the map (LMDB touches it then): records
  // read from there are LMDB's own copy and hold the roots it began from.
  const unsigned char* map_end = map + file_pages * psize;
  const auto in_map = [&](const unsigned char* rec) { return rec >= map && rec + kDbRecord <= map_end; };
  Walker walk(map, psize, file_pages - 1, out);
  // The whole file: one walk over the catalog, every table and the free
  // list, each page claimed once (see Walker::claim), when this snapshot's
  // meta page still says where LMDB's own trees are.
  const bool whole = table.empty();
  const bool catalog_walked = whole && walk_core_tree(view, state_->txn, base_snapshot(), 1, walk);
  std::set<std::uint64_t> catalog_leaves;
  for (const auto& [name, rec] : records) {
    if (!in_map(rec) || catalog_walked) continue;
    const std::uint64_t leaf = static_cast<std::uint64_t>(rec - map) / psize;
    if (catalog_leaves.insert(leaf).second) walk.single_page(leaf, "the table catalog");
  }
  if (!walk.ok()) return Status::OK();  // the catalog itself: no table can be trusted
  for (const auto& [name, rec] : records)
    walk.tree(load<std::uint64_t>(rec + kDbRoot), name, overflow_headers, kind_of_record(rec));
  if (!whole || !catalog_walked) return Status::OK();
  const bool free_walked = walk_core_tree(view, state_->txn, base_snapshot(), 0, walk);
  std::uint64_t last_pg = 0;
  if (!free_walked || !snapshot_last_page(view, state_->txn, base_snapshot(), last_pg)) return Status::OK();
  check_in_use_bound(walk, last_pg, out);
  // LMDB accounts for every page up to the snapshot's last: in use, or
  // listed as free. One neither is a subtree or run cut off (a pointer
  // redirected, a run shortened): its records are lost or a stale copy is
  // read instead. Counted with the runs' own lengths (overflow headers).
  // Only over whole walks: a walk stopped by damage leaves pages unreached.
  const bool structural = out.problems.size() > out.ownership_problems;
  if (overflow_headers && !structural) {
    std::uint64_t first = 0;
    out.unowned_pages = walk.unclaimed_up_to(last_pg, first);
    out.pages_accounted = true;
    if (out.unowned_pages > 0 && out.problems.size() < kMaxProblems && ++out.ownership_problems)
      out.problems.push_back("the file: " + std::to_string(out.unowned_pages) + " of its pages up to page " +
                             std::to_string(last_pg) + " are neither in use nor listed as free (the first: page " +
                             std::to_string(first) + "; a pointer redirected or a run shortened)");
  }
  // Found by ownership alone (the trees' own pages hold): every record is
  // still readable, so verify goes on to check them.
  out.ownership_only = !out.problems.empty() && out.problems.size() == out.ownership_problems;
  return Status::OK();
}

Status ReadTxn::check_path(std::string_view table, std::string_view key, PageCheck& out) const {
  if (!active()) return Status::FailedPrecondition("check pages: the transaction has ended");
  auto found = table_record(state_->txn, env_->main_dbi_, table, out);
  if (!found.ok()) return found.status();
  const unsigned char* rec = *found;
  if (rec == nullptr) return Status::OK();
  MapView view;
  if (!view_map(env_->env_, env_->map_region(), env_->readable_bytes(), view).ok()) {
    out.skipped = true;
    return Status::OK();
  }
  if (view.file_pages < 3) return Status::OK();
  Walker walk(view.map, view.psize, view.file_pages - 1, out, /*owners=*/false);
  walk.path(load<std::uint64_t>(rec + kDbRoot), key, std::string(table), kind_of_record(rec));
  return Status::OK();
}

}  // namespace mocapdb::storage

namespace mocapdb::storage {

Status WriteTxn::check_replaced_value(Table table, std::string_view key) {
  if (!table.checked() || has_flag(table.flags(), TableFlags::kDupSort) ||
      has_flag(table.flags(), TableFlags::kDupFixed))
    return Status::OK();
  MDB_val k{key.size(), const_cast<char*>(key.data())}, v;
  const int rc = mdb_get(state_->txn, table.dbi(), &k, &v);
  if (rc == MDB_NOTFOUND) return Status::OK();
  if (rc != 0) return lmdb_status(rc, "check pages: table '" + std::string(table.name()) + "'");
  MapView view;
  if (!view_map(env_->env_, env_->map_region(), env_->readable_bytes(), view).ok()) return Status::OK();  // not located: as LMDB reads
  const auto* value = static_cast<const unsigned char*>(v.mv_data);
  // A value on overflow pages starts right after its first page's header;
  // one inside a leaf never does (node header and key come first). Outside
  // the file's pages: this transaction's own copy.
  if (value < view.map || value >= view.map + view.file_pages * view.psize) return Status::OK();
  const auto offset = static_cast<std::uint64_t>(value - view.map);
  if (offset % view.psize != kPageHeader) return Status::OK();
  const std::uint64_t first = offset / view.psize;
  const unsigned char* op = view.map + first * view.psize;
  const std::uint64_t pages = (kPageHeader + v.mv_size + view.psize - 1) / view.psize;
  const std::uint32_t run = load<std::uint32_t>(op + 12);
  if (load<std::uint64_t>(op) == first && load<std::uint16_t>(op + 10) == kOverflow && run >= pages &&
      run <= view.file_pages - first) {
    // A run longer than its value (LMDB rewrote a smaller one in place) owns
    // the rest: unless its length was damaged over pages of others.
    if (run == pages) return Status::OK();
    PageCheck check;
    MOCAPDB_RETURN_IF_ERROR(check_longer_runs({{first + pages, run - pages}}, table.name(), check));
    return check.problems.empty() ? Status::OK() : Status::Corruption(check.problems.front());
  }
  return Status::Corruption(std::string(table.name()) + ": page " + std::to_string(first) +
                            ": not the overflow page of " + std::to_string(pages) + " pages that the value of " +
                            describe_key(key) + " lies on");
}

}  // namespace mocapdb::storage
