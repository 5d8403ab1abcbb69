// ReadTxn::check_pages and the read guard built on it: LMDB trusts its page
// headers and node pointers, and a cursor over a damaged one reads out of
// the page or aborts. The oracle for "no crash" is the test process itself:
// every read below runs in it, so a read past a damaged bound fails the
// suite.
#include <doctest/doctest.h>

#include <cstring>
#include <fstream>
#include <iterator>
#include <map>
#include <set>

#include <unistd.h>

#include "storage/keys.h"
#include "storage_test_util.h"

using namespace mocapdb::storage;
using namespace mocapdb::storage::testutil;
using mocapdb::Status;
using mocapdb::testing::TempDir;

namespace {

// LMDB's page size is the system's: every page offset below is in it.
const std::size_t kPage = static_cast<std::size_t>(::sysconf(_SC_PAGESIZE));

struct Page {
  std::uint64_t pgno = 0;
  std::uint16_t flags = 0, lower = 0, upper = 0;
};

std::string read_all(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void write_all(const std::filesystem::path& p, const std::string& bytes) {
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

template <typename T>
T at(const std::string& image, std::size_t off) {
  T v;
  std::memcpy(&v, image.data() + off, sizeof v);
  return v;
}

// A file with every kind of tree page: a table of small values over many
// leaves and branches, one of overflow values, a DUPFIXED set table with
// keys of few values (inline sub-pages) and of many (sub-trees).
void build(const std::filesystem::path& file) {
  auto env = open_env(file);
  Table rows = open_table(*env, "rows");
  Table big = open_table(*env, "big");
  Table sets = open_table(*env, "sets", TableFlags::kDupFixed);
  REQUIRE(env->write([&](WriteTxn& w) {
    for (std::uint64_t k = 0; k < 2000; ++k)
      MOCAPDB_RETURN_IF_ERROR(w.put(rows, encode_u64(k), std::string(40 + k % 50, static_cast<char>('a' + k % 26))));
    for (std::uint64_t k = 0; k < 20; ++k)
      MOCAPDB_RETURN_IF_ERROR(w.put(big, encode_u64(k), std::string(5000 + 100 * k, static_cast<char>(k))));
    for (std::uint64_t k = 0; k < 3000; ++k)
      MOCAPDB_RETURN_IF_ERROR(w.put(sets, encode_u64(k < 2000 ? 0 : k % 40), encode_u64(k)));
    return Status::OK();
  }).ok());
}

// Every page of the image whose header names its own place and a tree type.
std::vector<Page> tree_pages(const std::string& image) {
  std::vector<Page> out;
  for (std::size_t off = 2 * kPage; off + kPage <= image.size(); off += kPage) {
    Page p{at<std::uint64_t>(image, off), at<std::uint16_t>(image, off + 10), at<std::uint16_t>(image, off + 12),
           at<std::uint16_t>(image, off + 14)};
    if (p.pgno == off / kPage && (p.flags & 0x3) != 0) out.push_back(p);
  }
  return out;
}

// Reads every table of the file through the guarded handles, in full: the
// number of values read, or -1 when a read failed (with a Status).
std::map<std::string, long> read_everything(const std::filesystem::path& file, std::string* first_error) {
  std::map<std::string, long> out;
  EnvOptions o = fast_options();
  o.read_only = true;
  auto env = Environment::open(file, o);
  if (!env.ok()) {
    if (first_error && first_error->empty()) *first_error = env.status().ToString();
    return out;
  }
  for (const char* name : {"rows", "big", "sets"}) {
    auto t = (*env)->table(name);
    if (!t.ok()) {
      out[name] = -1;
      continue;
    }
    auto txn = (*env)->begin_read();
    REQUIRE(txn.ok());
    long n = 0;
    auto c = txn->cursor(*t);
    for (bool ok = c.first(); ok; ok = c.next()) n += static_cast<long>(c.value().size() > 0);
    auto g = txn->get(*t, encode_u64(7));
    if (!c.status().ok() || (!g.ok() && !g.status().IsNotFound())) {
      n = -1;
      if (first_error && first_error->empty()) *first_error = (!c.status().ok() ? c.status() : g.status()).ToString();
    }
    out[name] = n;
  }
  return out;
}

}  // namespace

TEST_CASE("check_pages: an intact file has no problem, and every page kind is walked") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  auto env = open_env(file);
  auto txn = env->begin_read();
  REQUIRE(txn.ok());
  PageCheck all;
  REQUIRE(txn->check_pages("", true, all).ok());
  CHECK_MESSAGE(all.problems.empty(), (all.problems.empty() ? "" : all.problems.front()));
  const auto pages = tree_pages(read_all(file));
  CHECK(all.pages >= 20);
  PageCheck one;
  REQUIRE(txn->check_pages("big", false, one).ok());
  CHECK(one.problems.empty());
  CHECK(one.pages < all.pages);
  PageCheck none;
  REQUIRE(txn->check_pages("no-such-table", false, none).ok());
  REQUIRE(none.problems.size() == 1);
  CHECK(none.problems[0].find("not in the table catalog") != std::string::npos);
  // The file has branch pages, leaves, and a DUPFIXED sub-tree's packed leaves.
  std::set<std::uint16_t> kinds;
  for (const auto& p : pages) kinds.insert(p.flags & 0x23);
  CHECK(kinds.count(0x01));
  CHECK(kinds.count(0x02));
  CHECK(kinds.count(0x22));
}

TEST_CASE("check_pages: damaged headers and node pointers are named; reads fail with Corruption, never crash") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  const std::string image = read_all(file);
  std::map<std::string, long> intact;
  {
    std::string err;
    intact = read_everything(file, &err);
    REQUIRE(err.empty());
  }
  const auto pages = tree_pages(image);
  REQUIRE(pages.size() > 20);
  auto damaged = dir / "damaged";
  int trials = 0, refused = 0, changed = 0;
  // Each tree page: its type, free-space bounds, first node pointers and
  // the first node's header, each bit pattern alone.
  for (const auto& p : pages) {
    const std::size_t base = p.pgno * kPage;
    std::vector<std::pair<std::size_t, unsigned char>> flips = {
        {10, 0x03}, {11, 0x80}, {12, 0x02}, {13, 0x01}, {14, 0x02}, {15, 0x80}, {16, 0x80}, {17, 0x01}, {19, 0x10}};
    if (p.upper + 8u <= kPage) flips.push_back({p.upper + 6, 0x40});  // a node's key size
    if (p.upper + 8u <= kPage) flips.push_back({p.upper + 2, 0x10});  // a node's data size or child page
    for (const auto& [off, bits] : flips) {
      std::string copy = image;
      copy[base + off] = static_cast<char>(copy[base + off] ^ bits);
      write_all(damaged, copy);
      std::filesystem::remove(damaged.string() + "-lock");
      std::string err;
      const auto got = read_everything(damaged, &err);
      ++trials;
      bool differs = false;
      for (const auto& [name, n] : got) {
        if (n < 0) continue;
        differs |= n != intact.at(name);
      }
      refused += !err.empty();
      changed += differs;
      if (!err.empty())
        CHECK_MESSAGE(err.find("Corruption") != std::string::npos, "page " << p.pgno << " +" << off << ": " << err);
    }
  }
  MESSAGE("page damage: " << trials << " trials, " << refused << " refused with a named problem, " << changed
                          << " read a different number of values");
  CHECK(refused > trials / 2);
}

TEST_CASE("check_pages: a page copied over another, a repeated key and a bad overflow header are found") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  const std::string image = read_all(file);
  const auto pages = tree_pages(image);
  auto check_copy = [&](const std::string& copy, bool overflow_headers) {
    auto damaged = dir / "damaged";
    write_all(damaged, copy);
    std::filesystem::remove(damaged.string() + "-lock");
    auto env = open_env(damaged);
    auto txn = env->begin_read();
    REQUIRE(txn.ok());
    PageCheck c;
    REQUIRE(txn->check_pages("", overflow_headers, c).ok());
    return c.problems;
  };
  SUBCASE("a page holding another page's bytes") {
    // b: a leaf of many nodes (a live `rows` leaf, not a freed catalog page).
    const Page* a = nullptr;
    const Page* b = nullptr;
    for (const auto& p : pages) {
      if ((p.flags & 0x23) == 0x02 && (p.lower - 16) / 2 > 10 && b == nullptr) b = &p;
      else if (a == nullptr) a = &p;
    }
    REQUIRE(a != nullptr);
    REQUIRE(b != nullptr);
    std::string copy = image;
    std::memcpy(copy.data() + b->pgno * kPage, image.data() + a->pgno * kPage, kPage);
    const auto problems = check_copy(copy, false);
    REQUIRE_FALSE(problems.empty());
    CHECK(problems[0].find("names page " + std::to_string(a->pgno)) != std::string::npos);
  }
  SUBCASE("a leaf whose node count grows by one (a pointer into its header: the key repeats)") {
    std::string copy = image;
    const Page* leaf = nullptr;
    for (const auto& p : pages)
      if ((p.flags & 0x23) == 0x02 && (p.lower - 16) / 2 > 10 && p.upper > p.lower + 2) leaf = &p;
    REQUIRE(leaf != nullptr);
    const std::uint16_t lower = leaf->lower + 2;
    std::memcpy(copy.data() + leaf->pgno * kPage + 12, &lower, 2);
    const auto problems = check_copy(copy, false);
    REQUIRE_FALSE(problems.empty());
    CHECK(problems[0].find("page " + std::to_string(leaf->pgno)) != std::string::npos);
  }
  SUBCASE("a branch page left with one child (LMDB asserts two)") {
    std::string copy = image;
    const Page* branch = nullptr;
    for (const auto& p : pages)
      if ((p.flags & 0x23) == 0x01) branch = &p;
    REQUIRE(branch != nullptr);
    const std::uint16_t lower = 18;  // one node pointer
    std::memcpy(copy.data() + branch->pgno * kPage + 12, &lower, 2);
    const auto problems = check_copy(copy, false);
    REQUIRE_FALSE(problems.empty());
    CHECK(problems[0].find("a branch page of 1 children") != std::string::npos);
  }
  SUBCASE("an overflow run claimed past the end of the file") {
    std::string copy = image;
    std::size_t ov = 0;
    for (std::size_t off = 2 * kPage; off + kPage <= image.size() && ov == 0; off += kPage)
      if (at<std::uint64_t>(image, off) == off / kPage && (at<std::uint16_t>(image, off + 10) & 0x04)) ov = off;
    REQUIRE(ov != 0);
    const std::uint32_t run = 0x800000;
    std::memcpy(copy.data() + ov + 12, &run, 4);
    const auto problems = check_copy(copy, true);
    REQUIRE_FALSE(problems.empty());
    CHECK(problems[0].find("overflow") != std::string::npos);
  }
  SUBCASE("an overflow page's header: found when asked for") {
    std::string copy = image;
    std::size_t ov = 0;
    for (std::size_t off = 2 * kPage; off + kPage <= image.size() && ov == 0; off += kPage)
      if (at<std::uint64_t>(image, off) == off / kPage && (at<std::uint16_t>(image, off + 10) & 0x04)) ov = off;
    REQUIRE(ov != 0);
    copy[ov + 10] = 0;  // no longer an overflow page
    CHECK(check_copy(copy, false).empty());  // the values' bounds alone still hold
    const auto problems = check_copy(copy, true);
    REQUIRE_FALSE(problems.empty());
    CHECK(problems[0].find("overflow") != std::string::npos);
  }
}

TEST_CASE("check_pages: a damaged table catalog is refused at open, before LMDB searches it") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  std::string image = read_all(file);
  // The catalog's leaf: the tree page listing the three tables by name
  // (every copy: a freed older one may remain).
  int damaged_pages = 0;
  for (std::size_t off = 2 * kPage; off + kPage <= image.size(); off += kPage) {
    const std::string_view page(image.data() + off, kPage);
    if (at<std::uint64_t>(image, off) != off / kPage || (at<std::uint16_t>(image, off + 10) & 0x02) == 0) continue;
    if (page.find("rows") == std::string_view::npos || page.find("sets") == std::string_view::npos ||
        page.find("big") == std::string_view::npos)
      continue;
    image[off + 17] = static_cast<char>(image[off + 17] ^ 0x80);  // the first node's pointer
    ++damaged_pages;
  }
  REQUIRE(damaged_pages >= 1);
  auto damaged = dir / "damaged";
  write_all(damaged, image);
  EnvOptions o = fast_options();
  o.read_only = true;
  auto env = Environment::open(damaged, o);
  REQUIRE_FALSE(env.ok());
  CHECK(env.status().code() == Status::Code::kCorruption);
  CHECK(env.status().ToString().find("the table catalog: page") != std::string::npos);
}

TEST_CASE("check_path: only the lookups whose root-to-leaf path crosses a damaged leaf fail") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  std::string image = read_all(file);
  {
    auto env = open_env(file);
    auto txn = env->begin_read();
    REQUIRE(txn.ok());
    for (std::uint64_t k : {0ull, 777ull, 1999ull, 5000ull}) {
      PageCheck c;
      REQUIRE(txn->check_path("rows", encode_u64(k), c).ok());
      CHECK(c.problems.empty());
    }
  }
  // A leaf of `rows` (many nodes; keys are 8-byte big-endian ids) loses its page type.
  std::size_t leaf = 0;
  for (std::size_t off = 2 * kPage; off + kPage <= image.size() && leaf == 0; off += kPage)
    if (at<std::uint64_t>(image, off) == off / kPage && (at<std::uint16_t>(image, off + 10) & 0x23) == 0x02 &&
        (at<std::uint16_t>(image, off + 12) - 16) / 2 > 20)
      leaf = off;
  REQUIRE(leaf != 0);
  image[leaf + 10] = 0;
  auto damaged = dir / "damaged";
  write_all(damaged, image);
  auto env = open_env(damaged);
  auto txn = env->begin_read();
  REQUIRE(txn.ok());
  std::vector<std::uint64_t> failed;
  for (std::uint64_t k = 0; k < 2000; ++k) {
    PageCheck c;
    REQUIRE(txn->check_path("rows", encode_u64(k), c).ok());
    if (!c.problems.empty()) failed.push_back(k);
  }
  if (failed.empty()) {  // the leaf found was another table's: `rows` must still check clean
    PageCheck all;
    REQUIRE(txn->check_pages("rows", false, all).ok());
    CHECK(all.problems.empty());
    return;
  }
  CHECK(failed.size() < 2000);
  CHECK(failed.back() - failed.front() + 1 == failed.size());  // one leaf: a run of keys
  PageCheck all;
  REQUIRE(txn->check_pages("rows", false, all).ok());
  CHECK_FALSE(all.problems.empty());
}

namespace {

// One write touching every table (and, at commit, the free list and the
// catalog): a put into `rows` and `big`, a value added to and one removed
// from `sets`, a delete in `rows`.
Status write_everything(const std::filesystem::path& file) {
  auto env = Environment::open(file, fast_options());
  if (!env.ok()) return env.status();
  Table t[3];
  const char* names[3] = {"rows", "big", "sets"};
  for (int i = 0; i < 3; ++i) {
    auto opened = (*env)->table(names[i], i == 2 ? TableFlags::kDupFixed : TableFlags::kNone);
    if (!opened.ok()) return opened.status();
    t[i] = *opened;
  }
  return (*env)->write([&](WriteTxn& w) {
    MOCAPDB_RETURN_IF_ERROR(w.put(t[0], encode_u64(7), std::string(300, 'w')));
    MOCAPDB_RETURN_IF_ERROR(w.put(t[1], encode_u64(3), std::string(9000, 'b')));
    MOCAPDB_RETURN_IF_ERROR(w.put(t[2], encode_u64(0), encode_u64(99999)));
    Status d = w.del_dup(t[2], encode_u64(0), encode_u64(5));
    if (!d.ok() && !d.IsNotFound()) return d;
    d = w.del(t[0], encode_u64(1500));
    if (!d.ok() && !d.IsNotFound()) return d;
    return Status::OK();
  });
}

}  // namespace

TEST_CASE("write transactions: a damaged page is refused before LMDB writes through it, and nothing is written") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  // A second generation, so the free list holds pages.
  {
    const Status first = write_everything(file);
    REQUIRE_MESSAGE(first.ok(), first.ToString());
  }
  const std::string image = read_all(file);
  const auto pages = tree_pages(image);
  REQUIRE(pages.size() > 20);
  auto damaged = dir / "damaged";
  int trials = 0, refused = 0;
  for (const auto& p : pages) {
    const std::size_t base = p.pgno * kPage;
    // The page type (0x10: marked dirty, which a write would change in place), bounds, a pointer.
    std::vector<std::pair<std::size_t, unsigned char>> flips = {{10, 0x03}, {10, 0x10}, {12, 0x02}, {13, 0x01},
                                                                {14, 0x02}, {15, 0x80}, {17, 0x01}};
    if (p.upper + 8u <= kPage) flips.push_back({p.upper + 6, 0x40});
    if (p.upper + 8u <= kPage) flips.push_back({p.upper + 2, 0x10});
    for (const auto& [off, bits] : flips) {
      std::string copy = image;
      copy[base + off] = static_cast<char>(copy[base + off] ^ bits);
      write_all(damaged, copy);
      std::filesystem::remove(damaged.string() + "-lock");
      const Status s = write_everything(damaged);  // in this process: a crash fails the suite
      ++trials;
      if (s.ok()) continue;
      ++refused;
      CHECK_MESSAGE(s.code() == Status::Code::kCorruption, "page " << p.pgno << " +" << off << ": " << s.ToString());
      // Refused before the commit: the file is byte for byte as it was.
      CHECK_MESSAGE(read_all(damaged) == copy, "page " << p.pgno << " +" << off << " was written: " << s.ToString());
    }
  }
  MESSAGE("write through damage: " << trials << " trials, " << refused << " refused with a named problem");
  CHECK(refused > trials / 2);
  // Overflow pages' headers: the value a put replaces has its run freed (or
  // rewritten in place when LMDB thinks it dirty) by that header.
  int overflow_trials = 0, overflow_refused = 0;
  for (std::size_t off = 2 * kPage; off + kPage <= image.size(); off += kPage) {
    if (at<std::uint64_t>(image, off) != off / kPage || at<std::uint16_t>(image, off + 10) != 0x04) continue;
    for (const auto& [at_byte, bits] : std::vector<std::pair<std::size_t, unsigned char>>{
             {0, 0x01}, {10, 0x10}, {10, 0x02}, {12, 0x80}, {14, 0x10}, {13, 0x01}}) {
      std::string copy = image;
      copy[off + at_byte] = static_cast<char>(copy[off + at_byte] ^ bits);
      write_all(damaged, copy);
      std::filesystem::remove(damaged.string() + "-lock");
      const Status s = write_everything(damaged);
      ++overflow_trials;
      if (s.ok()) continue;
      ++overflow_refused;
      CHECK_MESSAGE(s.code() == Status::Code::kCorruption, "overflow page " << off / kPage << ": " << s.ToString());
      CHECK(read_all(damaged) == copy);
    }
  }
  MESSAGE("overflow headers: " << overflow_trials << " trials, " << overflow_refused << " refused");
  CHECK(overflow_trials >= 20 * 6);
  CHECK(overflow_refused >= 5);  // at least the replaced value's run, each way it can be damaged

}

TEST_CASE("write transactions: the damaged table is named; the intact file still writes") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  REQUIRE(write_everything(file).ok());
  const std::string image = read_all(file);
  auto damaged = dir / "damaged";
  // A live leaf of many nodes (a freed older copy would not be read).
  for (const auto& p : tree_pages(image)) {
    if ((p.flags & 0x23) != 0x02 || (p.lower - 16) / 2 <= 30) continue;
    std::string copy = image;
    copy[p.pgno * kPage + 10] = 0;  // no longer a tree page
    write_all(damaged, copy);
    std::filesystem::remove(damaged.string() + "-lock");
    std::string err;
    read_everything(damaged, &err);
    if (err.empty()) continue;
    std::filesystem::remove(damaged.string() + "-lock");
    const Status s = write_everything(damaged);
    REQUIRE_FALSE(s.ok());
    CHECK(s.code() == Status::Code::kCorruption);
    CHECK_MESSAGE(s.ToString().find("page " + std::to_string(p.pgno) + ": page type 0 is not a tree page") !=
                      std::string::npos,
                  s.ToString());
    CHECK(read_all(damaged) == copy);
    CHECK(write_everything(file).ok());
    return;
  }
  FAIL("no live leaf found");
}

TEST_CASE("write transactions: a free-list record on overflow pages is checked (count, pages, header)") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  {
    // Free ~1000 pages in one commit: the free list's record of them needs overflow pages.
    auto env = open_env(file);
    Table big = open_table(*env, "big");
    Table pad = open_table(*env, "pad");
    REQUIRE(env->write([&](WriteTxn& w) {
      for (std::uint64_t k = 0; k < 1000; ++k) MOCAPDB_RETURN_IF_ERROR(w.put(pad, encode_u64(k), std::string(3000, 'p')));
      return Status::OK();
    }).ok());
    REQUIRE(env->write([&](WriteTxn& w) { return w.clear(pad); }).ok());
    (void)big;
  }
  const std::string image = read_all(file);
  // The free list's overflow run: an overflow page whose first value word is
  // a count followed by that many page numbers of the file, ascending or not.
  std::size_t run = 0;
  for (std::size_t off = 2 * kPage; off + kPage <= image.size() && run == 0; off += kPage) {
    if (at<std::uint64_t>(image, off) != off / kPage || at<std::uint16_t>(image, off + 10) != 0x04) continue;
    const std::uint64_t count = at<std::uint64_t>(image, off + 16);
    if (count < 500 || count > 5000) continue;
    bool pages = true;
    for (std::uint64_t i = 1; i <= 8 && pages; ++i) pages = at<std::uint64_t>(image, off + 16 + 8 * i) < image.size() / kPage;
    if (pages) run = off;
  }
  REQUIRE_MESSAGE(run != 0, "no free-list record on overflow pages");
  auto damaged = dir / "damaged";
  const auto refused = [&](std::size_t off, std::uint64_t value, std::size_t width) {
    std::string copy = image;
    std::memcpy(copy.data() + off, &value, width);
    write_all(damaged, copy);
    std::filesystem::remove(damaged.string() + "-lock");
    std::string err;
    read_everything(damaged, &err);
    CHECK_MESSAGE(err.empty(), err);  // reads do not use the free list
    std::filesystem::remove(damaged.string() + "-lock");
    {
      // A writable open of the existing tables writes nothing: it goes on too.
      auto env = Environment::open(damaged, fast_options());
      REQUIRE_MESSAGE(env.ok(), env.status().ToString());
      for (const char* name : {"rows", "big"}) CHECK_MESSAGE((*env)->table(name).ok(), name);
    }
    const Status s = write_everything(damaged);
    CHECK(read_all(damaged) == copy);
    return s;
  };
  Status s = refused(run + 16, 1u << 30, 8);  // the count: more pages than the record holds
  CHECK(s.code() == Status::Code::kCorruption);
  CHECK_MESSAGE(s.ToString().find("the free list: page") != std::string::npos, s.ToString());
  s = refused(run + 16 + 8 * 3, 1u << 30, 8);  // a listed page far past the file
  CHECK_MESSAGE(s.ToString().find("not a page of the file") != std::string::npos, s.ToString());
  s = refused(run + 10, 0x14, 2);  // the run's header marked dirty
  CHECK_MESSAGE(s.ToString().find("not the overflow page") != std::string::npos, s.ToString());
  CHECK(write_everything(file).ok());
}

TEST_CASE("a page marked dirty in the file: reads go on, writes, verify-style checks and compact refuse") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  const std::string image = read_all(file);
  auto damaged = dir / "damaged";
  for (const auto& p : tree_pages(image)) {
    if ((p.flags & 0x23) != 0x02 || (p.lower - 16) / 2 <= 30) continue;
    std::string copy = image;
    copy[p.pgno * kPage + 10] = static_cast<char>(copy[p.pgno * kPage + 10] | 0x10);  // P_DIRTY
    write_all(damaged, copy);
    std::filesystem::remove(damaged.string() + "-lock");
    {
      auto env = open_env(damaged);
      auto txn = env->begin_read();
      REQUIRE(txn.ok());
      PageCheck c;
      REQUIRE(txn->check_pages("", false, c).ok());
      if (c.write_hazards.empty()) continue;  // a freed copy: not in the tree
      CHECK(c.problems.empty());
      CHECK(c.write_hazards.front().find("page " + std::to_string(p.pgno) + ": flags 18 mark a page in memory") !=
            std::string::npos);
      txn->end();
      CHECK(env->copy_compact(dir / "copy").code() == Status::Code::kCorruption);
    }
    std::string err;
    const auto got = read_everything(damaged, &err);
    CHECK_MESSAGE(err.empty(), err);
    std::filesystem::remove(damaged.string() + "-lock");
    const Status s = write_everything(damaged);
    REQUIRE_FALSE(s.ok());
    CHECK(s.ToString().find("mark a page in memory") != std::string::npos);
    CHECK(read_all(damaged) == copy);
    return;
  }
  FAIL("no live leaf found");
}

TEST_CASE("without /proc/self/maps (btrfs) the map is found from a catalog record: writes and reads still checked") {
  hide_proc_maps_for_testing(true);
  struct Restore {
    ~Restore() { hide_proc_maps_for_testing(false); }
  } restore;
  TempDir dir;
  auto file = dir / "db";
  build(file);  // a fresh file: its free list is empty
  const std::string image = read_all(file);
  auto damaged = dir / "damaged";
  int refused_writes = 0, refused_reads = 0, leaves = 0;
  for (const auto& p : tree_pages(image)) {
    if ((p.flags & 0x23) != 0x02 || (p.lower - 16) / 2 <= 10) continue;
    ++leaves;
    std::string copy = image;
    copy[p.pgno * kPage + 10] = 0;  // no longer a tree page
    write_all(damaged, copy);
    std::filesystem::remove(damaged.string() + "-lock");
    std::string err;
    read_everything(damaged, &err);
    refused_reads += err.find("page type 0") != std::string::npos;
    std::filesystem::remove(damaged.string() + "-lock");
    const Status s = write_everything(damaged);
    if (!s.ok()) {
      ++refused_writes;
      CHECK_MESSAGE(s.ToString().find("page " + std::to_string(p.pgno) + ": page type 0") != std::string::npos,
                    s.ToString());
      CHECK(read_all(damaged) == copy);
    }
  }
  MESSAGE(leaves << " leaves damaged: " << refused_reads << " reads and " << refused_writes << " writes refused");
  CHECK(refused_reads >= 3);
  CHECK(refused_writes >= 3);
  // A fresh file (nothing but the catalog) writes and reads as ever.
  CHECK(write_everything(dir / "fresh").ok());
}

namespace {

// The newest meta page's field at `off` (from the page start): 80 the free
// list's root, 128 the catalog's root, 136 the last page.
std::uint64_t newest_meta(const std::string& image, std::size_t off) {
  const std::size_t m = at<std::uint64_t>(image, 144) >= at<std::uint64_t>(image, kPage + 144) ? 0 : kPage;
  return at<std::uint64_t>(image, m + off);
}

// The whole-file check on a copy of the image (overflow headers read).
PageCheck whole_check(const std::filesystem::path& file) {
  auto env = open_env(file);
  auto txn = env->begin_read();
  REQUIRE(txn.ok());
  PageCheck c;
  REQUIRE(txn->check_pages("", true, c).ok());
  return c;
}

}  // namespace

TEST_CASE("every page has one owner: many transactions, readers held, values growing and shrinking") {
  TempDir dir;
  auto file = dir / "db";
  auto env = open_env(file);
  Table rows = open_table(*env, "rows");
  Table big = open_table(*env, "big");
  Table sets = open_table(*env, "sets", TableFlags::kDupFixed);
  std::uint64_t seed = 12345;
  const auto next = [&] { return seed = seed * 6364136223846793005ULL + 1442695040888963407ULL, seed >> 33; };
  std::vector<ReadTxn> held;  // readers keep freed pages from reuse, as a query beside an import does
  std::uint64_t checked = 0;
  for (int round = 0; round < 120; ++round) {
    REQUIRE(env->write([&](WriteTxn& w) {
      for (int i = 0; i < 40; ++i) {
        const std::uint64_t k = next() % 400, op = next() % 10;
        if (op < 4) MOCAPDB_RETURN_IF_ERROR(w.put(rows, encode_u64(k), std::string(20 + next() % 300, 'r')));
        else if (op < 6) MOCAPDB_RETURN_IF_ERROR(w.put(big, encode_u64(k % 60), std::string(3000 + next() % 30000, 'b')));
        else if (op < 8) MOCAPDB_RETURN_IF_ERROR(w.put(sets, encode_u64(k % 30), encode_u64(next() % 5000)));
        else {
          Status d = w.del(op == 8 ? rows : big, encode_u64(op == 8 ? k : k % 60));
          if (!d.ok() && !d.IsNotFound()) return d;
        }
      }
      if (round % 17 == 16) MOCAPDB_RETURN_IF_ERROR(w.clear(sets));
      return Status::OK();
    }).ok());
    if (round % 5 == 0) {
      auto r = env->begin_read();
      REQUIRE(r.ok());
      held.push_back(std::move(r).value());
    }
    if (held.size() > 3) held.erase(held.begin());
    auto txn = env->begin_read();
    REQUIRE(txn.ok());
    PageCheck all;
    REQUIRE(txn->check_pages("", true, all).ok());
    CHECK_MESSAGE(all.problems.empty(), "round " << round << ": " << (all.problems.empty() ? "" : all.problems[0]));
    CHECK(all.pages_accounted);
    CHECK(all.unowned_pages == 0);
    PageCheck free_list;
    bool found = false;
    REQUIRE(txn->check_free_list(free_list, found).ok());
    CHECK(found);
    CHECK_MESSAGE(free_list.problems.empty(), (free_list.problems.empty() ? "" : free_list.problems[0]));
    checked += all.pages;
  }
  MESSAGE("pages checked over 120 snapshots: " << checked);
}

TEST_CASE("a page of two owners or of none is found: a run lengthened, a live page listed as free, an entry dropped") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  REQUIRE(write_everything(file).ok());  // a second generation: the free list holds pages
  const std::string image = read_all(file);
  REQUIRE(whole_check(file).problems.empty());
  auto damaged = dir / "damaged";
  const auto install = [&](const std::string& copy) {
    write_all(damaged, copy);
    std::filesystem::remove(damaged.string() + "-lock");
  };
  // A write refused before it changes anything; reads go on.
  const auto write_refused = [&](const std::string& copy, const std::string& expect) {
    install(copy);
    std::string err;
    read_everything(damaged, &err);
    CHECK_MESSAGE(err.empty(), err);
    std::filesystem::remove(damaged.string() + "-lock");
    const Status s = write_everything(damaged);
    CHECK(s.code() == Status::Code::kCorruption);
    CHECK_MESSAGE(s.ToString().find(expect) != std::string::npos, s.ToString());
    CHECK(read_all(damaged) == copy);
  };
  SUBCASE("an overflow run made one page longer, over the page after it") {
    // The run of the value write_everything replaces (`big` 3: 9000 bytes of 'b', 3 pages).
    std::size_t off = 0;
    for (std::size_t o = 2 * kPage; o + 4 * kPage <= image.size() && off == 0; o += kPage)
      if (at<std::uint64_t>(image, o) == o / kPage && at<std::uint16_t>(image, o + 10) == 0x04 &&
          at<std::uint32_t>(image, o + 12) == 3 && image.compare(o + 16, 9000, std::string(9000, 'b')) == 0)
        off = o;
    REQUIRE_MESSAGE(off != 0, "the run of big/3 is not followed by a page of the file");
    std::string copy = image;
    const std::uint32_t longer = 4;
    std::memcpy(copy.data() + off + 12, &longer, 4);
    install(copy);
    // The page after it is some tree's, some run's or the free list's: owned twice now.
    const auto problems = whole_check(damaged).problems;
    REQUIRE_FALSE(problems.empty());
    CHECK_MESSAGE((problems[0].find("is used elsewhere too") != std::string::npos ||
                   problems[0].find("reached twice") != std::string::npos ||
                   problems[0].find("as free, which a tree") != std::string::npos),
                  problems[0]);
    // LMDB would free that page with the value it replaces: the write refuses.
    write_refused(copy, "page " + std::to_string(off / kPage + 3) + ": past the value of the overflow run");
  }
  SUBCASE("a free-list entry naming a live page (the catalog's root)") {
    const std::uint64_t free_root = newest_meta(image, 80), catalog_root = newest_meta(image, 128);
    REQUIRE(free_root != ~std::uint64_t{0});
    const std::size_t leaf = free_root * kPage;
    REQUIRE(at<std::uint16_t>(image, leaf + 10) == 0x02);  // one leaf: a few records
    const std::size_t node = leaf + at<std::uint16_t>(image, leaf + 16);
    REQUIRE(at<std::uint16_t>(image, node + 4) == 0);  // the record inline
    const std::size_t record = node + 8 + at<std::uint16_t>(image, node + 6);
    REQUIRE(at<std::uint64_t>(image, record) >= 1);
    std::string copy = image;
    std::memcpy(copy.data() + record + 8, &catalog_root, 8);
    install(copy);
    const auto problems = whole_check(damaged).problems;
    REQUIRE_FALSE(problems.empty());
    CHECK_MESSAGE(problems[0].find("lists page " + std::to_string(catalog_root) + " as free, which a tree") !=
                      std::string::npos,
                  problems[0]);
    // LMDB would hand the catalog's root out as a new page: the write refuses when it begins.
    write_refused(copy, "as free, which a tree");
  }
  SUBCASE("a free-list entry dropped (its count one less): a page nothing owns") {
    const std::uint64_t free_root = newest_meta(image, 80);
    const std::size_t leaf = free_root * kPage;
    REQUIRE(at<std::uint16_t>(image, leaf + 10) == 0x02);
    const std::size_t node = leaf + at<std::uint16_t>(image, leaf + 16);
    REQUIRE(at<std::uint16_t>(image, node + 4) == 0);
    const std::size_t record = node + 8 + at<std::uint16_t>(image, node + 6);
    const std::uint64_t count = at<std::uint64_t>(image, record);
    REQUIRE(count >= 1);
    const std::uint64_t dropped = at<std::uint64_t>(image, record + 8 * count);  // the last listed page
    std::string copy = image;
    const std::uint64_t fewer = count - 1;
    std::memcpy(copy.data() + record, &fewer, 8);
    install(copy);
    const PageCheck c = whole_check(damaged);
    REQUIRE(c.problems.size() == 1);
    CHECK(c.pages_accounted);
    CHECK(c.unowned_pages == 1);
    CHECK_MESSAGE(c.problems[0].find("1 of its pages up to page") != std::string::npos, c.problems[0]);
    CHECK_MESSAGE(c.problems[0].find("the first: page " + std::to_string(dropped)) != std::string::npos, c.problems[0]);
  }
}

TEST_CASE("node flags LMDB would follow into a sub-cursor it never made are refused (found by fuzz_pages)") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  const std::string image = read_all(file);
  auto damaged = dir / "damaged";
  int tried = 0;
  for (const auto& p : tree_pages(image)) {
    if ((p.flags & 0x23) != 0x02 || (p.lower - 16) / 2 <= 30) continue;  // a `rows` leaf: many small values
    std::string copy = image;
    const std::size_t node = p.pgno * kPage + at<std::uint16_t>(image, p.pgno * kPage + 16 + 2 * 3);
    if (at<std::uint16_t>(image, node + 4) != 0) continue;
    copy[node + 4] = 0x04;  // F_DUPDATA: "this key's values are a sub-page"
    write_all(damaged, copy);
    std::filesystem::remove(damaged.string() + "-lock");
    std::string err;
    const auto counts = read_everything(damaged, &err);  // in this process: a crash fails the suite
    ++tried;
    if (err.empty()) continue;  // a freed copy of a leaf: not read
    CHECK_MESSAGE(err.find("do not belong in a table without duplicate values") != std::string::npos, err);
    CHECK(counts.at("rows") == -1);
    return;
  }
  FAIL("no live leaf found among " << tried);
}

TEST_CASE("meta pages are checked before LMDB opens the file: page size, roots, last page, transaction ids") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  // Generations until LMDB reuses freed pages for the roots (below the last page).
  std::string image;
  for (int generation = 0; generation < 8; ++generation) {
    REQUIRE(write_everything(file).ok());
    image = read_all(file);
    const std::size_t m = at<std::uint64_t>(image, 144) >= at<std::uint64_t>(image, kPage + 144) ? 0 : kPage;
    if (std::max(at<std::uint64_t>(image, m + 80), at<std::uint64_t>(image, m + 128)) < at<std::uint64_t>(image, m + 136))
      break;
  }
  REQUIRE(check_meta_pages(file).ok());
  auto damaged = dir / "damaged";
  const std::size_t newest = at<std::uint64_t>(image, 144) >= at<std::uint64_t>(image, kPage + 144) ? 0 : kPage;
  const std::size_t older = kPage - newest;
  const auto open_with = [&](std::size_t off, std::uint64_t value, std::size_t width) {
    std::string copy = image;
    std::memcpy(copy.data() + off, &value, width);
    write_all(damaged, copy);
    std::filesystem::remove(damaged.string() + "-lock");
    auto env = Environment::open(damaged, fast_options());  // in this process: a crash fails the suite
    return env.ok() ? Status::OK() : env.status();
  };
  const auto refused = [&](const Status& s, const std::string& expect) {
    CHECK(s.code() == Status::Code::kCorruption);
    CHECK_MESSAGE(s.ToString().find(expect) != std::string::npos, s.ToString());
  };
  // The newer meta's page size (LMDB maps the file with it: it read past the file, SIGBUS).
  refused(open_with(newest + 40, kPage + (1u << 20), 4), "page size");
  refused(open_with(newest + 40, 8192, 4), "disagree on the page size");
  // A root past the file, or past the snapshot's last page.
  refused(open_with(newest + 128, 1u << 30, 8), "table catalog's root page");
  refused(open_with(newest + 80, at<std::uint64_t>(image, newest + 136) + 1, 8), "free list's root page");
  // A last page whose map would pass 2^46 bytes (LMDB's open failed with ENOMEM).
  refused(open_with(newest + 136, (std::uint64_t{1} << 46) / kPage, 8), "the map would pass 2^46 bytes");
  // The older meta's id made the newest: LMDB would open the snapshot before the last commit.
  refused(open_with(older + 144, at<std::uint64_t>(image, newest + 144) + 2, 8), "transaction ids");
  refused(open_with(newest + 144, at<std::uint64_t>(image, newest + 144) ^ (1u << 20), 8), "transaction ids");
  refused(open_with(newest + 16, 0x12345678, 4), "not an LMDB file");
  // The catalog's or the free list's record marked as a tree of duplicates (LMDB asserts on its cursor).
  refused(open_with(newest + 16 + 24 + 48 + 4, 0x04, 2), "LMDB's own trees carry flags");
  refused(open_with(newest + 16 + 24 + 4, 0x4008 | 0x04, 2), "LMDB's own trees carry flags");
  // Another data version in both pages: NotSupported; in one: that page damaged.
  refused(open_with(older + 20, 2, 4), "version 2 where meta page");
  {
    std::string copy = image;
    const std::uint32_t two = 2;
    std::memcpy(copy.data() + 20, &two, 4);
    std::memcpy(copy.data() + kPage + 20, &two, 4);
    write_all(damaged, copy);
    std::filesystem::remove(damaged.string() + "-lock");
    CHECK(check_meta_pages(damaged).code() == Status::Code::kNotSupported);
  }
  // The newer id lowered by two (one bit when its bit 1 is set): the ids still a pair, LMDB
  // would open the older snapshot; the newer's free list ends at its true id.
  // (Caught when the file grew in the last commit, as here: its last page lies beyond the older's.)
  REQUIRE(at<std::uint64_t>(image, newest + 136) > at<std::uint64_t>(image, older + 136));
  refused(open_with(newest + 144, at<std::uint64_t>(image, newest + 144) - 2, 8), "freed after the newest id");
  // The older id raised by two (T-1 to T+1, one bit when its bit 1 is clear): a pair again, LMDB
  // would open the older snapshot; its last page lies before the true newest's.
  refused(open_with(older + 144, at<std::uint64_t>(image, newest + 144) + 1, 8), "its id is damaged");
  // The same disorder with the newer's free list naming its own commit: the newer is the last
  // commit, one last page damaged. The older's raised (never read): the file opens, writes go on.
  CHECK(open_with(older + 136, at<std::uint64_t>(image, newest + 136) + 5, 8).ok());
  std::filesystem::remove(damaged.string() + "-lock");
  CHECK(write_everything(damaged).ok());
  // Pages cut off the end: refused at open when a tree reaches past the end (a root, a page, a
  // run), else (only free pages cut) read whole; never a read past the file.
  for (std::size_t cut : {1, 3, 8, 20}) {
    write_all(damaged, image.substr(0, image.size() - cut * kPage));
    std::filesystem::remove(damaged.string() + "-lock");
    auto env = Environment::open(damaged, fast_options());
    if (!env.ok()) {
      CHECK(env.status().code() == Status::Code::kCorruption);
      continue;
    }
    env->reset();
    std::string err;
    const auto counts = read_everything(damaged, &err);  // in this process
    CHECK_MESSAGE(err.empty(), err);
  }
  // The newest snapshot's last page lowered under pages it uses (roots still below it, and
  // not below the older's: the meta pages pass): LMDB would allocate the next pages over
  // live ones. LMDB's reads refuse pages past it (MDB_PAGE_NOTFOUND); the write refuses
  // before it allocates, nothing written.
  {
    std::string copy = image;
    std::uint64_t roots = std::max({at<std::uint64_t>(image, newest + 80), at<std::uint64_t>(image, newest + 128),
                                    at<std::uint64_t>(image, older + 136)});
    const std::uint64_t last = at<std::uint64_t>(image, newest + 136);
    REQUIRE(roots < last);
    std::memcpy(copy.data() + newest + 136, &roots, 8);
    write_all(damaged, copy);
    std::filesystem::remove(damaged.string() + "-lock");
    std::string err;
    read_everything(damaged, &err);  // no crash; reads past the last page fail
    std::filesystem::remove(damaged.string() + "-lock");
    const Status s = write_everything(damaged);
    CHECK(s.code() == Status::Code::kCorruption);
    CHECK_MESSAGE((s.ToString().find("in use past the snapshot's last page") != std::string::npos ||
                   s.ToString().find("not a page of the file (its last is " + std::to_string(roots) + ")") !=
                       std::string::npos),
                  s.ToString());
    CHECK(read_all(damaged) == copy);
    // The whole-file check names it.
    {
      auto env = open_env(damaged);
      auto txn = env->begin_read();
      REQUIRE(txn.ok());
      PageCheck c;
      REQUIRE(txn->check_pages("", true, c).ok());
      REQUIRE_FALSE(c.problems.empty());
    }
  }
  // The older meta is never opened: a failed meta write can leave it with the newer's roots
  // over its own last page (LMDB restores it so); it opens, and reads and writes go on.
  {
    CHECK(open_with(older + 128, at<std::uint64_t>(image, older + 136) + 1, 8).ok());
    std::filesystem::remove(damaged.string() + "-lock");
    CHECK(write_everything(damaged).ok());
  }
  // Healthy files of every shape open: fresh, one commit, a compacted copy.
  auto fresh = dir / "fresh";
  { auto env = open_env(fresh); }
  CHECK(check_meta_pages(fresh).ok());
  {
    // A failed first commit's meta write leaves ids 0 and 0 with its roots in meta page 1: LMDB opens it.
    std::string bytes = read_all(fresh);
    if (at<std::uint64_t>(bytes, 144) == 0 && at<std::uint64_t>(bytes, kPage + 144) == 0) {
      const std::uint64_t root = 2;
      std::memcpy(bytes.data() + kPage + 128, &root, 8);
      write_all(damaged, bytes);
      std::filesystem::remove(damaged.string() + "-lock");
      CHECK(check_meta_pages(damaged).ok());
    }
  }
  {
    // A failed meta write (LMDB's mdb_env_write_meta error path): the older page gets the failed
    // commit's roots (its free list ends one past the newest id) under its own id and last page.
    auto later = dir / "later";
    write_all(later, image);
    REQUIRE(write_everything(later).ok());
    const std::string next = read_all(later);
    std::string bytes = image;
    std::memcpy(bytes.data() + older + 16, next.data() + older + 16, 136);  // the failed commit's page...
    std::memcpy(bytes.data() + older + 136, image.data() + older + 136, 16);  // ...under the old last page and id
    write_all(damaged, bytes + next.substr(std::min(bytes.size(), next.size())));
    std::filesystem::remove(damaged.string() + "-lock");
    CHECK_MESSAGE(check_meta_pages(damaged).ok(), check_meta_pages(damaged).ToString());
    std::string err;
    read_everything(damaged, &err);
    CHECK_MESSAGE(err.empty(), err);
  }
  { auto env = open_env(fresh); }
  auto env = open_env(file);
  REQUIRE(env->copy_compact(dir / "compact").ok());
  CHECK(check_meta_pages(dir / "compact").ok());
  EnvOptions ro = fast_options();
  ro.read_only = true;
  CHECK(Environment::open(dir / "compact", ro).ok());
}

TEST_CASE("a key's tree of values marked as holding duplicates itself is refused (found by fuzz_pages)") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  const std::string image = read_all(file);
  auto damaged = dir / "damaged";
  // A `sets` leaf node of F_SUBDATA | F_DUPDATA (key 0: 2 000 values) and its 48-byte tree record;
  // the live one (a page LMDB freed inside the build's transaction is never read).
  int refused = 0;
  for (const auto& p : tree_pages(image)) {
    if ((p.flags & 0x23) != 0x02) continue;
    for (std::size_t i = 0; i < static_cast<std::size_t>(p.lower - 16) / 2; ++i) {
      const std::size_t node = p.pgno * kPage + at<std::uint16_t>(image, p.pgno * kPage + 16 + 2 * i);
      if (at<std::uint16_t>(image, node + 4) != 0x06) continue;
      const std::size_t record = node + 8 + at<std::uint16_t>(image, node + 6);
      for (std::uint16_t flags : {std::uint16_t{0x14}, std::uint16_t{0x00}}) {  // + MDB_DUPSORT; packed values lost
        std::string copy = image;
        std::memcpy(copy.data() + record + 4, &flags, 2);
        write_all(damaged, copy);
        std::filesystem::remove(damaged.string() + "-lock");
        const auto counts = read_everything(damaged, nullptr);  // in this process: a crash fails the suite
        if (counts.at("sets") != -1) continue;
        ++refused;
        std::filesystem::remove(damaged.string() + "-lock");
        auto env = open_env(damaged);
        auto txn = env->begin_read();
        REQUIRE(txn.ok());
        PageCheck c;
        REQUIRE(txn->check_pages("sets", false, c).ok());
        REQUIRE(c.problems.size() == 1);
        CHECK_MESSAGE(c.problems[0].find("tree of values has flags " + std::to_string(flags)) != std::string::npos,
                      c.problems[0]);
      }
    }
  }
  CHECK(refused == 2);
}

namespace {

// The marker the last commit of restore_fixture writes (absent before it).
bool has_marker(const std::filesystem::path& file) {
  EnvOptions o = fast_options();
  o.read_only = true;
  auto env = Environment::open(file, o);
  REQUIRE_MESSAGE(env.ok(), env.status().ToString());
  auto t = (*env)->table("rows");
  REQUIRE(t.ok());
  auto txn = (*env)->begin_read();
  REQUIRE(txn.ok());
  auto g = txn->get(*t, encode_u64(777777));
  return g.ok() && *g == "last";
}

// A file of several generations whose last commit adds the marker.
std::string restore_fixture(const std::filesystem::path& file) {
  build(file);
  for (int generation = 0; generation < 3; ++generation) REQUIRE(write_everything(file).ok());
  auto env = open_env(file);
  auto rows = env->table("rows");
  REQUIRE(rows.ok());
  // The marker, and a value large enough that the file grows (its last page beyond the older's).
  REQUIRE(env->write([&](WriteTxn& w) {
    MOCAPDB_RETURN_IF_ERROR(w.put(*rows, encode_u64(777778), std::string(64 << 10, 'g')));
    return w.put(*rows, encode_u64(777777), "last");
  }).ok());
  return read_all(file);
}

}  // namespace

TEST_CASE("restore_meta_pages: a copy opening the last commit when it can, else the one before; the source untouched") {
  TempDir dir;
  auto file = dir / "db";
  const std::string image = restore_fixture(file);
  const std::size_t newest = at<std::uint64_t>(image, 144) >= at<std::uint64_t>(image, kPage + 144) ? 0 : kPage;
  const std::size_t older = kPage - newest;
  const std::uint64_t last_id = at<std::uint64_t>(image, newest + 144);
  REQUIRE(has_marker(file));
  CHECK(restore_meta_pages(file, dir / "none").status().code() == Status::Code::kFailedPrecondition);
  CHECK_FALSE(std::filesystem::exists(dir / "none"));

  auto damaged = dir / "damaged";
  int n = 0;
  // Restores the damaged image into a new copy: what was kept, and whether the copy holds the marker.
  const auto restore = [&](std::size_t off, std::uint64_t value, std::size_t width) {
    std::string bytes = image;
    std::memcpy(bytes.data() + off, &value, width);
    write_all(damaged, bytes);
    std::filesystem::remove(damaged.string() + "-lock");
    REQUIRE_FALSE(check_meta_pages(damaged).ok());
    const auto copy = dir / ("copy" + std::to_string(n++));
    auto r = restore_meta_pages(damaged, copy);
    CHECK(read_all(damaged) == bytes);  // the source never written
    if (r.ok()) {
      CHECK(check_meta_pages(copy).ok());
      std::string err;
      const auto counts = read_everything(copy, &err);
      CHECK_MESSAGE(err.empty(), err);
      CHECK(counts.at("rows") > 0);
      const PageCheck whole = whole_check(copy);
      CHECK((whole.problems.empty() || (r->free_list_dropped && whole.ownership_only)));
    } else {
      CHECK_FALSE(std::filesystem::exists(copy));
    }
    return std::pair{r, copy};
  };

  SUBCASE("the newer page's mark: mended, the last commit kept") {
    auto [r, copy] = restore(newest + 16, 0x12345678, 4);
    REQUIRE(r.ok());
    CHECK(r->used == static_cast<int>(newest / kPage));
    CHECK(r->mended);
    CHECK(r->whole_file_checks);
    CHECK(r->txnid == last_id);
    CHECK(r->other_txnid + 1 == last_id);
    CHECK(r->damage.find("lacks LMDB's mark") != std::string::npos);
    CHECK(has_marker(copy));
  }
  SUBCASE("meta page 0's page size (meta page 1 found where it lies)") {
    auto [r, copy] = restore(40, 8192, 4);
    REQUIRE(r.ok());
    CHECK(r->txnid == last_id);
    CHECK(r->whole_file_checks);
    CHECK(has_marker(copy));
  }
  SUBCASE("meta page 1's version and mark") {
    auto [r, copy] = restore(kPage + 16, 0, 8);
    REQUIRE(r.ok());
    CHECK(r->txnid == last_id);
    CHECK(has_marker(copy));
  }
  SUBCASE("the newer page's catalog root past the file: the commit before, without the marker") {
    auto [r, copy] = restore(newest + 128, 1u << 30, 8);
    REQUIRE(r.ok());
    CHECK(r->used == static_cast<int>(older / kPage));
    CHECK_FALSE(r->mended);
    CHECK(r->txnid + 1 == last_id);
    CHECK(r->other_txnid == last_id);
    CHECK_FALSE(has_marker(copy));
  }
  SUBCASE("the newer page's free-list root past the file: that snapshot without a free list, the marker kept") {
    auto [r, copy] = restore(newest + 16 + 24 + 40, std::uint64_t{1} << 40, 8);
    REQUIRE(r.ok());
    CHECK(r->used == static_cast<int>(newest / kPage));
    CHECK(r->free_list_dropped);
    CHECK(r->txnid == last_id);
    CHECK(has_marker(copy));
    CHECK(write_everything(copy).ok());  // writable: LMDB allocates past the file's end
    CHECK(has_marker(copy));
  }
  SUBCASE("the newer page's id flipped: the ids no pair, each id its free list's last key") {
    auto [r, copy] = restore(newest + 144, last_id ^ (1u << 20), 8);
    REQUIRE(r.ok());
    CHECK(r->whole_file_checks);
    CHECK(r->used == static_cast<int>(newest / kPage));
    CHECK(r->id_from_free_list);
    CHECK(r->txnid == last_id);
    CHECK(has_marker(copy));
  }
  SUBCASE("the older page's id raised by two (a pair that opens the older snapshot): the later last page first") {
    auto [r, copy] = restore(older + 144, last_id + 1, 8);
    REQUIRE(r.ok());
    CHECK(r->used == static_cast<int>(newest / kPage));
    CHECK(r->txnid == last_id);
    CHECK(has_marker(copy));
  }
  SUBCASE("the newer page's id lowered by two (the ids a pair that opens the older snapshot)") {
    auto [r, copy] = restore(newest + 144, last_id - 2, 8);
    REQUIRE(r.ok());
    CHECK(r->used == static_cast<int>(newest / kPage));
    CHECK(r->id_from_free_list);
    CHECK(r->txnid == last_id);
    CHECK(has_marker(copy));
  }
  SUBCASE("one page's version: mended, the last commit kept") {
    auto [r, copy] = restore(newest + 20, 7, 4);
    REQUIRE(r.ok());
    CHECK(r->damage.find("version 7 where") != std::string::npos);
    CHECK(r->mended);
    CHECK(r->txnid == last_id);
    CHECK(has_marker(copy));
  }
  SUBCASE("a data page of the last commit damaged as well: the last commit still kept (its catalog holds)") {
    std::string bytes = image;
    std::memset(bytes.data() + newest + 16, 0, 4);  // the newer page's mark
    // A leaf of `rows` that only the newer snapshot uses: the marker's (the last page LMDB wrote).
    std::size_t leaf = 0;
    for (const auto& pg : tree_pages(image))
      if ((pg.flags & 0x02) && image.find("last", pg.pgno * kPage) < (pg.pgno + 1) * kPage &&
          image.find(encode_u64(777777), pg.pgno * kPage) < (pg.pgno + 1) * kPage)
        leaf = pg.pgno;
    REQUIRE(leaf > 0);
    bytes[leaf * kPage + 12] = static_cast<char>(0xff);  // its mp_lower: past the page
    write_all(damaged, bytes);
    auto r = restore_meta_pages(damaged, dir / "copy-data");
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    CHECK(r->used == static_cast<int>(newest / kPage));
    CHECK(r->txnid == last_id);
    CHECK_FALSE(r->whole_file_checks);
    std::string err;
    read_everything(dir / "copy-data", &err);  // no crash; the damaged leaf refused
    CHECK_FALSE(err.empty());
  }
  SUBCASE("pages cut off the end: the meta pages hold or the roots are gone; nothing restored reads past the file") {
    write_all(damaged, image.substr(0, image.size() - 3 * kPage));
    auto r = restore_meta_pages(damaged, dir / "copy-cut");
    if (r.ok()) {
      std::string err;
      read_everything(dir / "copy-cut", &err);  // in this process: a read past the file would be SIGBUS
    } else {
      CHECK((r.status().code() == Status::Code::kFailedPrecondition || r.status().IsCorruption()));
    }
    std::filesystem::remove(damaged.string() + "-lock");
    if (auto env = Environment::open(damaged, fast_options()); env.ok()) {
      env->reset();
      std::string err;
      read_everything(damaged, &err);  // no crash
    }
  }
  SUBCASE("the newer page's mark and id: its id from its free list's last key, the last commit kept") {
    std::string bytes = image;
    const std::uint64_t wrong = 55573;  // no pair with the other page's id
    std::memset(bytes.data() + newest + 16, 0, 4);
    std::memcpy(bytes.data() + newest + 144, &wrong, 8);
    write_all(damaged, bytes);
    auto r = restore_meta_pages(damaged, dir / "copy-ids");
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    CHECK(r->mended);
    CHECK(r->id_from_free_list);
    CHECK(r->txnid == last_id);
    CHECK(r->whole_file_checks);
    CHECK(has_marker(dir / "copy-ids"));
  }
  SUBCASE("the newer page's map size past any address space (LMDB's open: ENOMEM), and its last page") {
    const std::uint64_t huge = std::uint64_t{1} << 60;
    {
      auto [r, copy] = restore(newest + 32, huge, 8);
      REQUIRE(r.ok());
      CHECK(r->damage.find("map size") != std::string::npos);
      CHECK(r->mended);
      CHECK(r->txnid == last_id);
      CHECK(has_marker(copy));
    }
    auto [r, copy] = restore(newest + 136, huge, 8);
    REQUIRE(r.ok());
    CHECK(r->mended);
    CHECK(r->txnid == last_id);
    CHECK(has_marker(copy));
  }
  SUBCASE("the older page's mark: the newer kept as it is") {
    auto [r, copy] = restore(older + 16, 0, 4);
    REQUIRE(r.ok());
    CHECK(r->used == static_cast<int>(newest / kPage));
    CHECK_FALSE(r->mended);
    CHECK(r->txnid == last_id);
    CHECK(has_marker(copy));
  }
  SUBCASE("both pages' roots past the file: no copy") {
    std::string bytes = image;
    const std::uint64_t far = 1u << 30;
    std::memcpy(bytes.data() + 128, &far, 8);
    std::memcpy(bytes.data() + kPage + 128, &far, 8);
    write_all(damaged, bytes);
    auto r = restore_meta_pages(damaged, dir / "copy-none");
    CHECK(r.status().code() == Status::Code::kCorruption);
    CHECK_FALSE(std::filesystem::exists(dir / "copy-none"));
  }
  SUBCASE("an existing copy is never overwritten") {
    write_all(dir / "taken", "x");
    std::string bytes = image;
    std::memset(bytes.data() + newest + 16, 0, 4);
    write_all(damaged, bytes);
    CHECK(restore_meta_pages(damaged, dir / "taken").status().code() == Status::Code::kAlreadyExists);
    CHECK(read_all(dir / "taken") == "x");
  }
}

TEST_CASE("a catalog table record with a key order the engine never creates is refused at open") {
  TempDir dir;
  auto file = dir / "db";
  const std::string image = restore_fixture(file);
  const std::size_t newest = at<std::uint64_t>(image, 144) >= at<std::uint64_t>(image, kPage + 144) ? 0 : kPage;
  const std::uint64_t root = at<std::uint64_t>(image, newest + 16 + 24 + 48 + 40);
  // The catalog's leaf: the node of table "rows" (key size 4, then the key, then its 48-byte record).
  std::size_t key_at = std::string::npos;
  for (std::size_t pos = image.find("rows", root * kPage); pos < (root + 1) * kPage; pos = image.find("rows", pos + 1))
    if (at<std::uint16_t>(image, pos - 2) == 4) key_at = pos;
  REQUIRE(key_at != std::string::npos);
  const std::size_t flags_at = key_at + 4 + 4;  // md_pad, then md_flags
  REQUIRE(at<std::uint16_t>(image, flags_at) == 0);
  for (std::uint16_t flag : {std::uint16_t{0x08}, std::uint16_t{0x02}}) {  // MDB_INTEGERKEY, MDB_REVERSEKEY
    CAPTURE(flag);
    std::string bytes = image;
    std::memcpy(bytes.data() + flags_at, &flag, 2);
    write_all(file, bytes);
    std::filesystem::remove(file.string() + "-lock");
    auto env = Environment::open(file, fast_options());
    REQUIRE_FALSE(env.ok());
    CHECK(env.status().IsCorruption());
    CHECK_MESSAGE(env.status().message().find("flags it never creates tables with") != std::string::npos,
                  env.status().message());
  }
  write_all(file, image);  // the record as LMDB wrote it opens
  std::filesystem::remove(file.string() + "-lock");
  CHECK(Environment::open(file, fast_options()).ok());
}

TEST_CASE("restore_snapshot: meta pages whole, the file unreadable as it is: cut short (a copy grown to its last page), a catalog damaged (the commit before)") {
  TempDir dir;
  auto file = dir / "db";
  const std::string image = restore_fixture(file);
  const std::size_t newest = at<std::uint64_t>(image, 144) >= at<std::uint64_t>(image, kPage + 144) ? 0 : kPage;
  const std::uint64_t last_id = at<std::uint64_t>(image, newest + 144);
  const std::uint64_t last_end = (at<std::uint64_t>(image, newest + 16 + 120) + 1) * kPage;
  auto damaged = dir / "damaged";
  SUBCASE("a healthy file: the newest snapshot, the pages as they are") {
    auto r = restore_snapshot(file, dir / "copy");
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    CHECK(r->damage.empty());
    CHECK(r->used == static_cast<int>(newest / kPage));
    CHECK(r->txnid == last_id);
    CHECK(r->grown_to == 0);
    CHECK(r->whole_file_checks);
    CHECK(read_all(dir / "copy").substr(2 * kPage) == image.substr(2 * kPage));
    CHECK(has_marker(dir / "copy"));
  }
  SUBCASE("cut short through a tree: refused at open; the copy grown, read without a fault") {
    int refused = 0, grown = 0, metas_whole = 0, only_its_key = 0;
    for (std::size_t pages = 1; pages <= 24 && pages * kPage + 3 * kPage < image.size(); ++pages) {
      CAPTURE(pages);
      const std::string cut = image.substr(0, image.size() - pages * kPage);
      write_all(damaged, cut);
      std::filesystem::remove(damaged.string() + "-lock");
      if (Environment::open(damaged, fast_options()).ok()) continue;  // only free pages cut
      ++refused;
      if (check_meta_pages(damaged).ok()) ++metas_whole;
      const auto copy = dir / ("copy-cut" + std::to_string(pages));
      auto r = restore_snapshot(damaged, copy);
      REQUIRE_MESSAGE(r.ok(), r.status().ToString());
      CHECK(read_all(damaged) == cut);  // the source never written
      CHECK(r->source_bytes == cut.size());
      CHECK(std::filesystem::file_size(copy) == (r->grown_to != 0 ? r->grown_to : cut.size()));
      if (r->grown_to == 0) {
        // A snapshot whole in the file beats one that lost pages: read in full.
        std::string err;
        read_everything(copy, &err);
        CHECK_MESSAGE(err.empty(), err);
        CHECK(r->whole_file_checks);
        // The fixture's last commit appends a 17-page run: a cut within it leaves the one before whole.
        if (pages <= 16) CHECK(r->txnid + 1 == last_id);
      } else {
        ++grown;
        CHECK(r->grown_to > cut.size());
        CHECK(r->grown_to <= last_end);
        CHECK_FALSE(r->whole_file_checks);
        // The pages past the cut are outside the file to every check: no
        // fault in this process, and what is read is the source's.
        EnvOptions o = fast_options();
        o.read_only = true;
        o.readable_bytes = cut.size();
        auto env = Environment::open(copy, o);
        REQUIRE_MESSAGE(env.ok(), env.status().ToString());
        auto rows = (*env)->table("rows");
        bool blind_check = false;
        if (rows.ok()) {
          auto txn = (*env)->begin_read();
          REQUIRE(txn.ok());
          auto v = txn->get(*rows, encode_u64(777778));
          CHECK((!v.ok() || *v == std::string(64 << 10, 'g')));
          // Salvage's read: a lookup's path checked, then LMDB's get unchecked. What
          // passes is the source's value; the big value's run past the cut is refused
          // on its own key, its leaf's other values still read.
          PageCheck big_path, marker_path;
          REQUIRE(txn->check_path("rows", encode_u64(777778), big_path).ok());
          REQUIRE(txn->check_path("rows", encode_u64(777777), marker_path).ok());
          if (big_path.problems.empty()) {
            auto got = txn->get(rows->unchecked(), encode_u64(777778));
            CHECK((!got.ok() || *got == std::string(64 << 10, 'g')));
          } else if (r->txnid == last_id) {
            CHECK(big_path.problems.front().find("runs past the file") != std::string::npos);
            if (marker_path.problems.empty()) {
              ++only_its_key;
              auto got = txn->get(rows->unchecked(), encode_u64(777777));
              CHECK((got.ok() && *got == "last"));
              blind_check = true;
            }
          }
          if (marker_path.problems.empty()) {
            auto got = txn->get(rows->unchecked(), encode_u64(777777));
            CHECK((!got.ok() || *got == "last"));
          }
        }
        if (blind_check) {
          env->reset();  // one Environment per file and process
          // Without readable_bytes the same lookup passes and LMDB returns the zeros.
          EnvOptions all = fast_options();
          all.read_only = true;
          auto blind = Environment::open(copy, all);
          REQUIRE(blind.ok());
          auto blind_rows = (*blind)->table("rows");
          REQUIRE(blind_rows.ok());
          auto blind_txn = (*blind)->begin_read();
          REQUIRE(blind_txn.ok());
          PageCheck blind_path;
          REQUIRE(blind_txn->check_path("rows", encode_u64(777778), blind_path).ok());
          CHECK(blind_path.problems.empty());
          auto zeros = blind_txn->get(blind_rows->unchecked(), encode_u64(777778));
          REQUIRE(zeros.ok());
          CHECK(zeros->size() == std::size_t{64} << 10);
          CHECK(*zeros != std::string(64 << 10, 'g'));
        }
      }
    }
    CHECK(refused > 0);
    CHECK(grown > 0);
    CHECK(only_its_key > 0);
    MESSAGE("refused " << refused << ", the meta pages whole " << metas_whole << ", grown " << grown
                       << ", a run refused on its own key only " << only_its_key);
  }
  SUBCASE("the newest snapshot's catalog root zeroed: the one before, without the marker") {
    std::string bytes = image;
    const std::uint64_t root = at<std::uint64_t>(image, newest + 16 + 24 + 48 + 40);
    std::memset(bytes.data() + root * kPage, 0, kPage);
    write_all(damaged, bytes);
    REQUIRE(check_meta_pages(damaged).ok());
    REQUIRE_FALSE(Environment::open(damaged, fast_options()).ok());
    std::filesystem::remove(damaged.string() + "-lock");
    auto r = restore_snapshot(damaged, dir / "copy-catalog");
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    CHECK(r->used == static_cast<int>((kPage - newest) / kPage));
    CHECK(r->txnid + 1 == last_id);
    CHECK(r->grown_to == 0);
    std::string err;
    const auto counts = read_everything(dir / "copy-catalog", &err);
    CHECK_MESSAGE(err.empty(), err);
    CHECK(counts.at("rows") > 0);
    CHECK_FALSE(has_marker(dir / "copy-catalog"));
  }
  SUBCASE("both snapshots' catalogs zeroed: Corruption, no copy") {
    std::string bytes = image;
    for (std::size_t meta : {std::size_t{0}, std::size_t{kPage}})
      std::memset(bytes.data() + at<std::uint64_t>(image, meta + 16 + 24 + 48 + 40) * kPage, 0, kPage);
    write_all(damaged, bytes);
    auto r = restore_snapshot(damaged, dir / "copy-none");
    CHECK(r.status().IsCorruption());
    CHECK_FALSE(std::filesystem::exists(dir / "copy-none"));
  }
}

TEST_CASE("a healthy file may end before its last page (LMDB frees a dirty overflow run unwritten): it opens") {
  TempDir dir;
  auto file = dir / "db";
  build(file);
  for (int generation = 0; generation < 4; ++generation) REQUIRE(write_everything(file).ok());
  {
    auto env = open_env(file);
    auto rows = env->table("rows");
    REQUIRE(rows.ok());
    // A run taken from the end and freed in the same transaction: LMDB never writes it.
    REQUIRE(env->write([&](WriteTxn& w) {
      MOCAPDB_RETURN_IF_ERROR(w.put(*rows, encode_u64(900000), std::string(1 << 20, 'r')));
      MOCAPDB_RETURN_IF_ERROR(w.del(*rows, encode_u64(900000)));
      return w.put(*rows, encode_u64(7), "after");
    }).ok());
  }
  const std::string image = read_all(file);
  const std::size_t newest = at<std::uint64_t>(image, 144) >= at<std::uint64_t>(image, kPage + 144) ? 0 : kPage;
  REQUIRE((at<std::uint64_t>(image, newest + 136) + 1) * kPage > image.size());  // the file ends before its last page
  CHECK(check_meta_pages(file).ok());
  std::string err;
  const auto counts = read_everything(file, &err);
  CHECK_MESSAGE(err.empty(), err);
  CHECK(counts.at("rows") > 0);
  CHECK(whole_check(file).problems.empty());
  CHECK(write_everything(file).ok());
}
