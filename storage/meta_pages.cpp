// The LMDB meta pages: check_meta_pages and restore_meta_pages (storage/txn.h).
//
// LMDB 0.9 keeps two meta pages (pages 0 and 1), each naming a snapshot's
// roots; a commit rewrites the older in place. It trusts both: a damaged
// page size maps the file wrongly, a damaged root is read unchecked. These
// read them with mdb.c's layout (MDB_meta after the page header, 64-bit
// pgno_t) before LMDB opens the file.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <algorithm>
#include <cstring>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "storage/env.h"
#include "storage/txn.h"

namespace mocapdb::storage {
namespace {

constexpr std::size_t kPageHeader = 16;  // mp_pgno u64, mp_pad u16, mp_flags u16, mp_lower u16, mp_upper u16
constexpr std::size_t kDbRecord = 48;    // MDB_db
constexpr std::size_t kDbRoot = 40;      // MDB_db::md_root
constexpr std::uint64_t kNoRoot = ~std::uint64_t{0};
constexpr std::uint64_t kMaxMapSize = std::uint64_t{1} << 46;

template <typename T>
T load(const unsigned char* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

// One meta page's fields (MDB_meta after the page header).
struct Meta {
  std::uint16_t flags = 0;
  std::uint32_t magic = 0, version = 0, psize = 0;
  std::uint64_t mapsize = 0, free_root = 0, main_root = 0, last_pg = 0, txnid = 0;
  std::uint16_t free_flags = 0, main_flags = 0;
  bool operator==(const Meta&) const = default;
};
constexpr std::size_t kMetaBytes = kPageHeader + 136;
constexpr std::uint16_t kMetaFlag = 0x08;

Meta parse_meta(const unsigned char* p) {
  Meta m;
  m.flags = load<std::uint16_t>(p + 10);
  m.magic = load<std::uint32_t>(p + kPageHeader);
  m.version = load<std::uint32_t>(p + kPageHeader + 4);
  m.mapsize = load<std::uint64_t>(p + kPageHeader + 16);
  m.psize = load<std::uint32_t>(p + kPageHeader + 24);  // mm_dbs[FREE_DBI].md_pad
  m.free_flags = load<std::uint16_t>(p + kPageHeader + 24 + 4);
  m.main_flags = load<std::uint16_t>(p + kPageHeader + 24 + kDbRecord + 4);
  m.free_root = load<std::uint64_t>(p + kPageHeader + 24 + kDbRoot);
  m.main_root = load<std::uint64_t>(p + kPageHeader + 24 + kDbRecord + kDbRoot);
  m.last_pg = load<std::uint64_t>(p + kPageHeader + 120);
  m.txnid = load<std::uint64_t>(p + kPageHeader + 128);
  return m;
}

bool read_exact(int fd, unsigned char* out, std::size_t n, std::uint64_t offset) {
  return ::pread(fd, out, n, static_cast<off_t>(offset)) == static_cast<ssize_t>(n);
}

// The last key of the free list under `root` (a transaction id: commit T
// writes the pages it freed under key T, and every commit frees the pages
// it copied, so snapshot T's free list ends with T); 0 when it is empty or
// any page on the way is not a free-list page.
std::uint64_t free_list_last_key(int fd, std::uint64_t root, std::uint64_t psize, std::uint64_t file_pages) {
  std::vector<unsigned char> page(psize);
  std::uint64_t pgno = root;
  for (int depth = 0; depth < 64 && pgno != kNoRoot; ++depth) {
    if (pgno < 2 || pgno >= file_pages || !read_exact(fd, page.data(), psize, pgno * psize)) return 0;
    const auto flags = load<std::uint16_t>(page.data() + 10);
    const auto lower = load<std::uint16_t>(page.data() + 12);
    if (load<std::uint64_t>(page.data()) != pgno || lower < kPageHeader + 2 || lower > psize) return 0;
    const std::size_t n = (lower - kPageHeader) / 2;
    const auto node = load<std::uint16_t>(page.data() + kPageHeader + 2 * (n - 1));
    if (node < lower || node + 8u + 8u > psize) return 0;
    const unsigned char* nd = page.data() + node;
    if ((flags & 0x03) == 0x01) {  // a branch: its last child
      pgno = load<std::uint16_t>(nd) | std::uint64_t{load<std::uint16_t>(nd + 2)} << 16 |
             std::uint64_t{load<std::uint16_t>(nd + 4)} << 32;
      continue;
    }
    if ((flags & 0x03) != 0x02 || load<std::uint16_t>(nd + 6) != 8) return 0;
    // A free-list record: a page list (a count, then that many page numbers) inline or on overflow pages.
    if (!(load<std::uint16_t>(nd + 4) & 0x01)) {
      const std::uint64_t dsize = load<std::uint16_t>(nd) | std::uint64_t{load<std::uint16_t>(nd + 2)} << 16;
      if (dsize < 8 || dsize % 8 != 0 || node + 16u + 8u > psize ||
          (load<std::uint64_t>(nd + 16) + 1) * 8 != dsize)
        return 0;
    }
    return load<std::uint64_t>(nd + 8);
  }
  return 0;
}

// LMDB's mark and a page size LMDB 0.9 can map: what makes page `slot` an
// LMDB meta page at all (the version is compared across both pages).
std::string mark_problem(const Meta& m, int slot) {
  const std::string which = "meta page " + std::to_string(slot);
  if (!(m.flags & kMetaFlag) || m.magic != 0xBEEFC0DEu) return "not an LMDB file (" + which + " lacks LMDB's mark)";
  const std::uint32_t ps = m.psize;
  if (ps < 512 || ps > 65536 || (ps & (ps - 1)) != 0)
    return which + ": page size " + std::to_string(ps) + " is not a power of two in 512..65536";
  return {};
}

// What LMDB reads and allocates from when it opens meta page `slot`'s
// snapshot: its last page, its two roots within the file's `file_pages`
// and that last page, and its own trees' flags.
std::string snapshot_problem(const Meta& m, int slot, std::uint64_t file_pages) {
  const std::string which = "meta page " + std::to_string(slot);
  // LMDB maps the file with the newer page's map size: past a process's
  // address space its open fails (ENOMEM) without naming the page.
  if (m.mapsize > kMaxMapSize)
    return which + ": map size " + std::to_string(m.mapsize) + " is past any address space (2^46 bytes)";
  // LMDB maps at least up to the last page: past 2^46 bytes its open fails (ENOMEM).
  if (m.psize == 0 || m.last_pg < 1 || m.last_pg >= kMaxMapSize / m.psize)
    return which + ": last page " + std::to_string(m.last_pg) + " is out of range (the map would pass 2^46 bytes)";
  // The last page may lie past the file's end: LMDB frees a dirty overflow
  // run taken from the end without writing it (Environment checks a file
  // shorter than its last page for trees reaching past its end).
  for (const auto& [name, root] : {std::pair<const char*, std::uint64_t>{"free list", m.free_root},
                                   std::pair<const char*, std::uint64_t>{"table catalog", m.main_root}}) {
    if (root == kNoRoot) continue;
    if (root < 2 || root > m.last_pg || root >= file_pages)
      return which + ": the " + name + "'s root page " + std::to_string(root) + " is not a page of the file (" +
             std::to_string(file_pages) + " pages, the snapshot's last " + std::to_string(m.last_pg) +
             (root >= file_pages && root >= 2 && root <= m.last_pg ? ": the file is cut short, or the root damaged)" : ")");
  }
  // Key order and duplicates of LMDB's own trees (MDB_REVERSEKEY, MDB_DUPSORT, MDB_INTEGERKEY on
  // the catalog, MDB_DUPFIXED, MDB_INTEGERDUP, MDB_REVERSEDUP): a cursor on a tree marked as
  // holding duplicates asserts in mdb_cursor_init (found by fuzz/pages_fuzz.cpp).
  if ((m.free_flags & 0x76) != 0 || (m.main_flags & 0x7e) != 0)
    return which + ": LMDB's own trees carry flags " + std::to_string(m.free_flags) + " and " +
           std::to_string(m.main_flags) + " (key order or duplicate values they never have)";
  return {};
}

std::string which_page(int slot) { return "meta page " + std::to_string(slot); }

// Page `other`, whose free list ends at key `k`, holds a commit after
// `newer`'s id: its own id is damaged (see meta_problem).
bool id_lowered(std::uint64_t k, const Meta& other, const Meta& newer) {
  return k > newer.txnid + 1 || (k == newer.txnid + 1 && other.last_pg > newer.last_pg);
}

// The two meta pages as LMDB 0.9 reads them (the second at the first's page
// size). Both: LMDB's mark and version and the page size it maps the file
// with, transaction ids of meta i's parity one apart (a flipped id would
// open the older snapshot and lose the last commit without a word). The
// newer only (LMDB opens that one; a failed meta write can leave the older
// with the newer's roots and its own last page): the roots and last page it
// reads and allocates from, and its own trees' flags. Empty: the metas hold.
// `changed`: meta page 0 read again differs (a commit raced the reads).
std::string meta_problem(int fd, Status& read_error, bool& changed) {
  unsigned char buf[2][kMetaBytes];
  Meta m[2];
  std::uint64_t offset = 0;
  changed = false;
  for (int i = 0; i < 2; ++i) {
    const ssize_t got = ::pread(fd, buf[i], kMetaBytes, static_cast<off_t>(offset));
    if (got < 0) {
      read_error = Status::IOError(std::string("read the meta pages: ") + std::strerror(errno));
      return {};
    }
    if (got != static_cast<ssize_t>(kMetaBytes))
      return "meta page " + std::to_string(i) + " lies past the file's end";
    m[i] = parse_meta(buf[i]);
    if (std::string p = mark_problem(m[i], i); !p.empty()) return p;
    if (i == 0) offset = m[i].psize;
  }
  // The size after the metas: a file only grows, and a commit writes its pages before its meta.
  struct stat st;
  if (::fstat(fd, &st) != 0) {
    read_error = Status::IOError(std::string("stat: ") + std::strerror(errno));
    return {};
  }
  unsigned char again[kMetaBytes];
  if (::pread(fd, again, kMetaBytes, 0) != static_cast<ssize_t>(kMetaBytes) || std::memcmp(again, buf[0], kMetaBytes) != 0) {
    changed = true;
    return "meta page 0 changed while it was read";
  }
  // Another data version in both: NotSupported; in one: that page damaged.
  if (m[0].version != 1 || m[1].version != 1) {
    if (m[0].version == m[1].version)
      return "meta page 0: LMDB data version " + std::to_string(m[0].version) + ", not 1";
    const int bad = m[0].version != 1 ? 0 : 1;
    return "meta page " + std::to_string(bad) + ": version " + std::to_string(m[bad].version) + " where meta page " +
           std::to_string(1 - bad) + " has " + std::to_string(m[1 - bad].version) + " (damaged)";
  }
  const std::uint64_t ps = m[0].psize;
  if (m[1].psize != ps)
    return "the meta pages disagree on the page size (" + std::to_string(ps) + " and " + std::to_string(m[1].psize) + ")";
  const std::uint64_t t0 = m[0].txnid, t1 = m[1].txnid;
  const bool fresh = t0 == 0 && t1 == 0;  // a new file: nothing committed
  if (!fresh && (t0 % 2 != 0 || t1 % 2 != 1 || (t0 > t1 ? t0 - t1 : t1 - t0) != 1))
    return "the meta pages' transaction ids " + std::to_string(t0) + " and " + std::to_string(t1) +
           " are not two consecutive ones, even in meta page 0 (one is damaged: LMDB would open the wrong snapshot)";
  const std::uint64_t file_pages = static_cast<std::uint64_t>(st.st_size) / ps;
  const int i = t1 > t0 ? 1 : 0;  // the one LMDB opens
  if (std::string p = snapshot_problem(m[i], i, file_pages); !p.empty()) return p;
  // Snapshot T's free list ends at T at most (commit T lists what it freed
  // under key T): a later key in the newer page's means its id is damaged.
  // The older page's may end one past the newer's id after a failed meta
  // write (LMDB writes the failed commit's roots back under the old id and
  // last page); further past, or one past with its last page beyond the
  // newer's (the file grew in that commit), the older page holds the newest
  // commit under a damaged id: an id T lowered to T-2 (one bit) still
  // pairs with T-1 and would open the older snapshot.
  const std::uint64_t newest_key = free_list_last_key(fd, m[i].free_root, ps, file_pages);
  if (newest_key > m[i].txnid)
    return which_page(i) + ": transaction id " + std::to_string(m[i].txnid) + " but its free list names pages freed by transaction " +
           std::to_string(newest_key) + " (the id is damaged)";
  if (id_lowered(free_list_last_key(fd, m[1 - i].free_root, ps, file_pages), m[1 - i], m[i]))
    return which_page(1 - i) + ": its free list names pages freed after the newest id " + std::to_string(m[i].txnid) +
           " (its own id is damaged: LMDB would open the older snapshot)";
  // A file's last page never moves back (a commit allocates past the one
  // before; a failed meta write leaves the older page its own). The older
  // page's beyond the newer's, and the newer's free list naming nothing
  // freed under its id (a commit that changed a page freed its old copy,
  // listed under its id): the newer holds the commit before under a raised
  // id (T-1 raised to T+1 still pairs with T). With its own commit's free
  // list the newer is the last commit, and one of the two last pages is
  // damaged: the older's (never read) or the newer's (a write refuses pages
  // in use past it), left to those checks.
  if (!fresh && m[1 - i].last_pg > m[i].last_pg && newest_key != m[i].txnid)
    return which_page(i) + ": transaction id " + std::to_string(m[i].txnid) + " but its last page " +
           std::to_string(m[i].last_pg) + " lies before " + which_page(1 - i) + "'s " +
           std::to_string(m[1 - i].last_pg) + " and its free list ends at " + std::to_string(newest_key) +
           " (its id is damaged: LMDB would open the older snapshot)";
  return {};
}

// A meta page of the file for restore_meta_pages, its LMDB constants mended.
struct Found {
  int slot = 0;
  unsigned char bytes[kMetaBytes] = {};
  Meta meta;
  bool mended = false;   // a constant was wrong: the mark, the version, the meta flag, the page size
  bool free_list_dropped = false;  // its free list's root was damaged: the snapshot without a free list
  std::uint64_t read_txnid = 0;    // the id as the page reads
  std::uint64_t free_key = 0;      // its free list's last key (0: none read)
  bool id_from_free_list = false;  // the id read was not that key: the key taken
  std::string problem;   // snapshot_problem after mending (empty: LMDB could open it)
};


// Meta page 1's offset, the file's page size (meta 0's may be the damage):
// the first power of two whose page is numbered 1 and records it as its
// page size, marked as LMDB's meta page if any is; 0 when none.
std::uint64_t find_meta_1(int fd) {
  std::uint64_t loose = 0;
  for (std::uint64_t ps = 512; ps <= 65536; ps *= 2) {
    unsigned char page[kMetaBytes];
    if (!read_exact(fd, page, kMetaBytes, ps)) break;
    const Meta m = parse_meta(page);
    if (load<std::uint64_t>(page) != 1 || m.psize != ps) continue;
    if ((m.flags & kMetaFlag) && m.magic == 0xBEEFC0DEu) return ps;
    if (loose == 0) loose = ps;
  }
  return loose;
}

// Sets a page's constants to LMDB's, its page size to the file's; a map
// size past any address space, and a last page out of range or below the
// page's roots, to the file's (a file grows only, by whole pages).
void mend(Found& f, std::uint32_t psize, std::uint64_t file_bytes) {
  const Meta before = parse_meta(f.bytes);
  const std::uint16_t flags = static_cast<std::uint16_t>(before.flags | kMetaFlag);
  const std::uint32_t magic = 0xBEEFC0DEu, version = 1;
  std::memcpy(f.bytes + 10, &flags, sizeof flags);
  std::memcpy(f.bytes + kPageHeader, &magic, sizeof magic);
  std::memcpy(f.bytes + kPageHeader + 4, &version, sizeof version);
  std::memcpy(f.bytes + kPageHeader + 24, &psize, sizeof psize);
  if (before.mapsize > kMaxMapSize) std::memcpy(f.bytes + kPageHeader + 16, &file_bytes, sizeof file_bytes);
  // (A last page past the file's end alone is LMDB's own: pages it freed without writing them.)
  const std::uint64_t file_last = file_bytes / psize - 1;
  const auto root_above = [&](std::uint64_t root) { return root != kNoRoot && root > before.last_pg; };
  if (file_bytes / psize >= 3 && (before.last_pg >= kMaxMapSize / psize || before.last_pg < 1 ||
                                  root_above(before.free_root) || root_above(before.main_root)))
    std::memcpy(f.bytes + kPageHeader + 120, &file_last, sizeof file_last);
  f.meta = parse_meta(f.bytes);
  f.mended = !(before == f.meta);
}

Status copy_file_bytes(int from, int to, std::uint64_t size) {
  std::uint64_t done = 0;
  while (done < size) {
    // copy_file_range shares extents where the file system can (a reflink).
    const ssize_t n = ::copy_file_range(from, nullptr, to, nullptr, size - done, 0);
    if (n > 0) {
      done += static_cast<std::uint64_t>(n);
      continue;
    }
    if (n == 0) return Status::IOError("the file shrank while it was copied");
    if (errno == EINTR) continue;
    if (errno != EXDEV && errno != ENOSYS && errno != EOPNOTSUPP && errno != EINVAL)
      return Status::IOError(std::string("copy: ") + std::strerror(errno));
    std::vector<unsigned char> buf(1 << 20);  // no copy_file_range across these files: by reads
    while (done < size) {
      const ssize_t got = ::pread(from, buf.data(), std::min<std::uint64_t>(buf.size(), size - done),
                                  static_cast<off_t>(done));
      if (got <= 0) return Status::IOError(std::string("copy: read: ") + (got == 0 ? "end of file" : std::strerror(errno)));
      for (ssize_t put = 0; put < got;) {
        const ssize_t w = ::pwrite(to, buf.data() + put, static_cast<std::size_t>(got - put),
                                   static_cast<off_t>(done + static_cast<std::uint64_t>(put)));
        if (w < 0 && errno == EINTR) continue;
        if (w <= 0) return Status::IOError(std::string("copy: write: ") + std::strerror(errno));
        put += w;
      }
      done += static_cast<std::uint64_t>(got);
    }
  }
  return Status::OK();
}

// The page's free-list record emptied: its snapshot without a free list.
void drop_free_list(Found& f) {
  const std::uint64_t none = kNoRoot;
  std::memset(f.bytes + kPageHeader + 24 + 6, 0, kDbRecord - 6);  // depth, page counts, entries
  std::memcpy(f.bytes + kPageHeader + 24 + kDbRoot, &none, sizeof none);
  f.meta = parse_meta(f.bytes);
  f.mended = f.free_list_dropped = true;
}

// The page's id replaced by its free list's last key.
void take_free_key(Found& f) {
  std::memcpy(f.bytes + kPageHeader + 128, &f.free_key, sizeof f.free_key);
  f.meta.txnid = f.free_key;
  f.id_from_free_list = true;
}

// The order candidates are tried in when the two ids are not a pair (one
// is damaged): a page needing no mending first, then one whose id has its
// page's parity (meta i holds ids of parity i), then the later last page
// (a file's last page never moves back), then the higher id.
bool better(const Found& a, const Found& b) {
  if (a.mended != b.mended) return !a.mended;
  const bool pa = a.meta.txnid % 2 == static_cast<std::uint64_t>(a.slot), pb = b.meta.txnid % 2 == static_cast<std::uint64_t>(b.slot);
  if (pa != pb) return pa;
  if (a.meta.last_pg != b.meta.last_pg) return a.meta.last_pg > b.meta.last_pg;
  return a.meta.txnid > b.meta.txnid;
}

// Both meta pages of the copy from `kept`, numbered 0 and 1: its id in the
// page of its parity, one less in the other (the ids check_meta_pages
// wants), so LMDB opens the kept snapshot. The older page names the same
// roots, as a failed meta write leaves it; LMDB reads it only after a commit.
Status write_metas(int to, const std::filesystem::path& copy, const Found& kept) {
  const std::uint64_t ps = kept.meta.psize;
  for (std::uint64_t slot = 0; slot < 2; ++slot) {
    unsigned char page[kMetaBytes];
    std::memcpy(page, kept.bytes, kMetaBytes);
    std::uint64_t id = kept.meta.txnid;
    if (id % 2 != slot) id = id == 0 ? 0 : id - 1;
    std::memcpy(page, &slot, sizeof slot);
    std::memcpy(page + kPageHeader + 128, &id, sizeof id);
    if (::pwrite(to, page, kMetaBytes, static_cast<off_t>(slot * ps)) != static_cast<ssize_t>(kMetaBytes))
      return Status::IOError(copy.string() + ": write meta page " + std::to_string(slot) + ": " + std::strerror(errno));
  }
  return Status::OK();
}

// How far a copy's snapshot holds, worst to best: LMDB does not open it;
// it opens; its catalog and free list hold (what every read and write goes
// through); its whole file holds (every tree, overflow run and free-list
// entry, one owner per page; with the free list dropped, nothing but the
// pages it listed, now nothing's, is found).
enum class CopyHolds { kNot, kOpens, kCore, kWholeFile };

CopyHolds check_copy(const std::filesystem::path& copy, bool free_list_dropped, bool& free_tree_holds,
                     std::uint64_t readable_bytes) {
  free_tree_holds = false;
  if (!check_meta_pages(copy).ok()) return CopyHolds::kNot;
  EnvOptions o;
  o.readable_bytes = readable_bytes;
  o.read_only = true;
  o.no_lock = true;
  o.create_if_missing = false;
  auto env = Environment::open(copy, o);
  if (!env.ok()) return CopyHolds::kNot;
  auto txn = (*env)->begin_read();
  if (!txn.ok()) return CopyHolds::kOpens;
  PageCheck tree;
  bool found_tree = false;
  free_tree_holds = txn->check_free_list_tree(tree, found_tree).ok() && tree.problems.empty();
  PageCheck core;
  bool found_catalog = false, found_free = false;
  if (!txn->check_catalog(core, found_catalog).ok() || !txn->check_free_list(core, found_free).ok() ||
      !core.problems.empty())
    return CopyHolds::kOpens;
  PageCheck whole;
  if (!txn->check_pages("", /*overflow_headers=*/true, whole).ok()) return CopyHolds::kCore;
  return whole.problems.empty() || (free_list_dropped && whole.ownership_only) ? CopyHolds::kWholeFile
                                                                                : CopyHolds::kCore;
}

}  // namespace

Status check_meta_pages(const std::filesystem::path& file) {
  struct stat st;
  // Not a regular file (a FIFO would block an open), missing or empty: LMDB creates it or says why.
  if (::stat(file.c_str(), &st) != 0 || !S_ISREG(st.st_mode) || st.st_size == 0) return Status::OK();
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) return Status::OK();
  std::string problem;
  Status read_error;
  // Both meta pages' bytes as they read now (meta page 1 at meta page 0's page size, if it has one).
  const auto metas_now = [&]() {
    std::string bytes(2 * kMetaBytes, '\0');
    auto* p = reinterpret_cast<unsigned char*>(bytes.data());
    if (read_exact(fd, p, kMetaBytes, 0)) {
      const std::uint32_t ps = parse_meta(p).psize;
      if (ps >= 512 && ps <= 65536) (void)read_exact(fd, p + kMetaBytes, kMetaBytes, ps);
    }
    return bytes;
  };
  // A writer of another process commits by rewriting one meta page in place
  // (and, three commits on, reuses pages of the snapshot read): a problem
  // must hold on three reads, 2 ms apart, with the meta pages unchanged
  // around each. A writer racing every read is a live database's: left to LMDB.
  bool changed = false;
  for (int attempt = 0; attempt < 3; ++attempt) {
    if (attempt > 0) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    read_error = Status::OK();
    changed = false;
    const std::string before = metas_now();
    problem = meta_problem(fd, read_error, changed);
    if (problem.empty() || !read_error.ok()) break;
    if (metas_now() != before) changed = true;
  }
  ::close(fd);
  if (!read_error.ok()) return read_error.WithContext(file.string());
  if (problem.empty() || changed) return Status::OK();
  if (problem.find("LMDB data version") != std::string::npos) return Status::NotSupported(file.string() + ": " + problem);
  return Status::Corruption(file.string() + ": " + problem);
}

namespace {

Result<MetaRestore> restore(const std::filesystem::path& source, const std::filesystem::path& copy,
                            bool meta_damage_required, const char* context) {
  MetaRestore out;
  Status damage = check_meta_pages(source);
  if (damage.ok()) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(source, ec)) return Status::NotFound(source.string() + ": no such database file");
    if (meta_damage_required)
      return Status::FailedPrecondition(source.string() + ": both meta pages hold; nothing to restore");
  } else if (!damage.IsCorruption()) {
    return damage;
  } else {
    out.damage = damage.message();
  }
  const int fd = ::open(source.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return Status::IOError(source.string() + ": " + std::strerror(errno));
  struct stat st;
  if (::fstat(fd, &st) != 0) {
    ::close(fd);
    return Status::IOError(source.string() + ": stat: " + std::strerror(errno));
  }
  const auto size = static_cast<std::uint64_t>(st.st_size);
  out.source_bytes = size;
  // The file's page size: where meta page 1 lies, else meta page 0's.
  std::uint64_t psize = find_meta_1(fd);
  Found page[2];
  page[1].slot = 1;
  const bool read0 = read_exact(fd, page[0].bytes, kMetaBytes, 0);
  if (read0 && psize == 0) {
    const std::uint32_t ps0 = parse_meta(page[0].bytes).psize;
    if (ps0 >= 512 && ps0 <= 65536 && (ps0 & (ps0 - 1)) == 0) psize = ps0;
  }
  const bool read1 = psize != 0 && read_exact(fd, page[1].bytes, kMetaBytes, psize);
  if (!read0 || psize == 0) {
    ::close(fd);
    return Status::Corruption(source.string() + ": no meta page found (" + (read0 ? "no page size" : "the file is too short") + ")");
  }
  // Every page read, its constants mended; the roots and last page as they read.
  std::vector<Found*> candidates;
  for (int slot = 0; slot < 2; ++slot) {
    if (slot == 1 && !read1) continue;
    Found& f = page[slot];
    f.read_txnid = parse_meta(f.bytes).txnid;
    mend(f, static_cast<std::uint32_t>(psize), size);
    f.problem = snapshot_problem(f.meta, slot, size / psize);
    if (!f.problem.empty() && f.problem.find("free list's root") != std::string::npos) {
      // Only the free list lost (what a write reuses, never read for the
      // tables): that snapshot without it, its free pages left unused.
      Found dropped = f;
      drop_free_list(dropped);
      if (snapshot_problem(dropped.meta, slot, size / psize).empty()) f = dropped;
    }
    if (f.problem.empty() || f.free_list_dropped) candidates.push_back(&f);
  }
  if (candidates.empty()) {
    ::close(fd);
    std::string why = page[0].problem;
    if (read1) why += "; " + page[1].problem;
    return Status::Corruption(source.string() + ": neither meta page names a snapshot in the file (" + why + ")");
  }
  // Each page's id against its free list's last key K (commit T lists what
  // it freed under T, so snapshot T's free list ends at T, or below when
  // commit T freed nothing): K above the id means the id is damaged, K is it.
  // (As check_meta_pages: one past the other's id is a failed meta write's
  // page unless its last page lies beyond the other's; that id is kept.)
  for (Found* c : candidates) {
    c->free_key = free_list_last_key(fd, c->meta.free_root, psize, size / psize);
    const bool other_read = c->slot == 0 ? read1 : true;
    if (c->free_key > c->meta.txnid && other_read && id_lowered(c->free_key, c->meta, page[1 - c->slot].meta))
      take_free_key(*c);
  }
  // Ids a pair (each of its page's parity, one apart): the newer first, the
  // last commit, unless the older's last page lies beyond the newer's and the
  // newer's free list names nothing freed under its id (a raised id, as
  // check_meta_pages finds it): then the older.
  // Else one is damaged: each page's id is its free list's last key where it
  // has one, the later first, then in the order of `better`.
  const std::uint64_t t0 = page[0].meta.txnid, t1 = page[1].meta.txnid;
  const bool pair = read1 && t0 % 2 == 0 && t1 % 2 == 1 && (t0 > t1 ? t0 - t1 : t1 - t0) == 1;
  if (!pair)
    for (Found* c : candidates)
      if (c->free_key != 0 && c->free_key != c->meta.txnid) take_free_key(*c);
  std::sort(candidates.begin(), candidates.end(), [&](const Found* a, const Found* b) {
    if (pair) {
      if (a == b) return false;  // a strict weak order
      const Found* newer = a->meta.txnid > b->meta.txnid ? a : b;
      const Found* other = newer == a ? b : a;
      if (other->meta.last_pg > newer->meta.last_pg && newer->free_key != newer->meta.txnid) return a == other;
      return a == newer;
    }
    if (a->free_key != 0 && b->free_key != 0 && a->free_key != b->free_key) return a->free_key > b->free_key;
    return better(*a, *b);
  });
  out.other_read = read1;
  // Each followed by itself without its free list: a free list damaged
  // inside the file costs only the free list, not the snapshot.
  Found dropped[2];
  std::vector<Found*> tried;
  for (Found* c : candidates) {
    tried.push_back(c);
    if (c->free_list_dropped || c->meta.free_root == kNoRoot) continue;
    dropped[c->slot] = *c;
    drop_free_list(dropped[c->slot]);
    tried.push_back(&dropped[c->slot]);
  }

  const int to = ::open(copy.c_str(), O_RDWR | O_CREAT | O_EXCL | O_CLOEXEC, 0664);
  if (to < 0) {
    ::close(fd);
    const int e = errno;
    if (e == EEXIST) return Status::AlreadyExists(copy.string() + ": already exists");
    return Status::IOError(copy.string() + ": " + std::strerror(e));
  }
  Status s = copy_file_bytes(fd, to, size);
  ::close(fd);
  // Each candidate in turn, in order: the first whose catalog and free list
  // hold (a damaged page elsewhere costs salvage only what lies under it,
  // not the commit), else the first LMDB opens. First the file as it is;
  // only when no snapshot holds so, again with the copy grown to each
  // candidate's last page: a file cut short through a tree (LMDB would
  // read past the map; the open refuses it) is read with the missing
  // pages as zeros, taken as outside the file by every page check
  // (EnvOptions::readable_bytes = the source's size), so reads lose only
  // what lay on them. A snapshot whole in the file beats one that lost pages.
  const Found* kept = nullptr;
  const Found* written = nullptr;
  CopyHolds best = CopyHolds::kNot;
  std::uint64_t copy_bytes = size;
  bool kept_grown = false;
  std::string grow_error;
  const int passes = meta_damage_required ? 1 : 2;  // restore_meta_pages: the file's bytes only
  for (int pass = 0; pass < passes && s.ok() && best < CopyHolds::kCore; ++pass) {
    bool free_tree_held = false;
    for (const Found* c : tried) {
      if (!s.ok()) break;  // the copy itself failed
      // Without its free list only when the free list's own pages are damaged:
      // one that holds but names a page in use (a stale catalog root, say)
      // is evidence against the snapshot, not to be dropped.
      if (c == &dropped[c->slot] && free_tree_held) continue;
      const std::uint64_t last_end = (c->meta.last_pg + 1) * psize;
      if (pass == 1) {
        if (last_end <= size) continue;  // tried as it is already
        if (last_end > copy_bytes) {
          if (::ftruncate(to, static_cast<off_t>(last_end)) != 0) {
            grow_error = "grow the copy to " + std::to_string(last_end) + " bytes: " + std::strerror(errno);
            continue;
          }
          copy_bytes = last_end;
        }
      }
      s = write_metas(to, copy, *c);
      if (!s.ok()) break;
      written = c;
      const CopyHolds holds = check_copy(copy, c->free_list_dropped, free_tree_held, pass == 1 ? size : 0);
      if (holds > best) {
        best = holds;
        kept = c;
        kept_grown = pass == 1;
      }
      if (best >= CopyHolds::kCore) break;
    }
  }
  // The copy as long as the kept snapshot needs: the source's size, or its last page when grown for it.
  const std::uint64_t final_bytes = kept != nullptr && kept_grown ? std::max(size, (kept->meta.last_pg + 1) * psize) : size;
  if (s.ok() && kept != nullptr && final_bytes != copy_bytes && ::ftruncate(to, static_cast<off_t>(final_bytes)) != 0)
    s = Status::IOError(copy.string() + ": truncate: " + std::strerror(errno));
  out.whole_file_checks = best == CopyHolds::kWholeFile;
  if (s.ok() && kept == nullptr)
    s = Status::Corruption(source.string() + ": no meta page restored opens" + (grow_error.empty() ? "" : " (" + grow_error + ")"));
  if (s.ok() && kept != written) s = write_metas(to, copy, *kept);
  if (s.ok() && ::fsync(to) != 0) s = Status::IOError(copy.string() + ": fsync: " + std::strerror(errno));
  ::close(to);
  if (s.ok()) s = check_meta_pages(copy);
  if (!s.ok()) {
    std::error_code ec;
    std::filesystem::remove(copy, ec);
    return s.WithContext(context);
  }
  out.used = kept->slot;
  out.txnid = kept->meta.txnid;
  out.mended = kept->mended;
  out.free_list_dropped = kept->free_list_dropped;
  out.id_from_free_list = kept->id_from_free_list;
  out.other_txnid = page[1 - kept->slot].read_txnid;
  if (read1 || kept->slot == 1) {
    const Meta& o = page[1 - kept->slot].meta;
    const int from = ::open(copy.c_str(), O_RDONLY | O_CLOEXEC);  // the source's bytes, the metas aside
    if (from >= 0) {
      out.other_free_key = free_list_last_key(from, o.free_root, psize, size / psize);
      ::close(from);
    }
  }
  out.other_read = kept->slot == 1 || read1;
  if (final_bytes > size) out.grown_to = final_bytes;
  return out;
}

}  // namespace

Result<MetaRestore> restore_meta_pages(const std::filesystem::path& source, const std::filesystem::path& copy) {
  return restore(source, copy, /*meta_damage_required=*/true, "restore the meta pages");
}

Result<MetaRestore> restore_snapshot(const std::filesystem::path& source, const std::filesystem::path& copy) {
  return restore(source, copy, /*meta_damage_required=*/false, "restore a snapshot");
}

}  // namespace mocapdb::storage
