// libFuzzer target: a database file whose bytes are damaged anywhere (meta
// pages, tree pages, overflow runs, the free list), then opened, read
// through every table, checked (check_pages, stats) and written, all through
// storage::Environment. LMDB trusts its pages; the engine's page check must
// turn every damage into a Status before LMDB reads or writes through it:
// any crash, hang or sanitizer report here is a bug. A file whose open is
// refused as damaged (a meta page, a cut through a tree, a catalog) is
// restored (restore_snapshot, what salvage reads) and the copy exercised.
//
// Input layout: byte 0 the mode (bit 0: open read-only, bit 1: also write,
// bit 2: the write clears a table, bit 3: the file cut short by 1 + the
// high 4 bits pages, after the edits), then edits of 4 bytes each: a 3-byte
// little-endian offset into the file (modulo its size) and a byte XORed
// there. The file is built once per process (3 tables: small values over
// several leaves, values on overflow pages, a fixed-size duplicate set with
// an inline sub-page and a sub-tree; two generations, so the free list holds
// pages), ~55 pages of 4 KiB.
#include <unistd.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "storage/env.h"
#include "storage/keys.h"
#include "storage/txn.h"

using namespace mocapdb;
using namespace mocapdb::storage;

namespace {

std::filesystem::path g_dir;
std::string g_image;

const char* const kNames[3] = {"rows", "big", "sets"};
TableFlags flags_of(int i) { return i == 2 ? TableFlags::kDupFixed : TableFlags::kNone; }

std::filesystem::path file() { return g_dir / "db"; }

void write_file(const std::string& bytes) {
  std::filesystem::remove(file().string() + "-lock");
  std::ofstream out(file(), std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// Every write the engine's tables see: puts over small and overflow values,
// deletes, a duplicate added and removed, optionally a clear.
Status write_all(Environment& env, Table* t, bool clear) {
  return env.write([&](WriteTxn& w) {
    MOCAPDB_RETURN_IF_ERROR(w.put(t[0], encode_u64(7), std::string(300, 'w')));
    MOCAPDB_RETURN_IF_ERROR(w.put(t[1], encode_u64(3), std::string(9000, 'b')));
    MOCAPDB_RETURN_IF_ERROR(w.put(t[2], encode_u64(0), encode_u64(99999)));
    Status d = w.del_dup(t[2], encode_u64(0), encode_u64(5));
    if (!d.ok() && !d.IsNotFound()) return d;
    d = w.del(t[0], encode_u64(150));
    if (!d.ok() && !d.IsNotFound()) return d;
    d = w.del(t[1], encode_u64(4));
    if (!d.ok() && !d.IsNotFound()) return d;
    if (clear) MOCAPDB_RETURN_IF_ERROR(w.clear(t[1]));
    return Status::OK();
  });
}

EnvOptions options(bool read_only) {
  EnvOptions o;
  o.no_sync = true;
  o.read_only = read_only;
  o.create_if_missing = !read_only;
  o.initial_map_size = 8ull << 20;
  o.max_map_size = 64ull << 20;
  return o;
}

void build_seed() {
  const char* tmp = std::getenv("TMPDIR");
  std::string dir = std::string(tmp && *tmp ? tmp : "/tmp") + "/mocapdb-pages-fuzz-XXXXXX";
  if (::mkdtemp(dir.data()) == nullptr) std::abort();
  g_dir = dir;
  std::atexit([] {
    std::error_code ec;
    std::filesystem::remove_all(g_dir, ec);
  });
  auto env = Environment::open(file(), options(false));
  if (!env.ok()) std::abort();
  Table t[3];
  for (int i = 0; i < 3; ++i) {
    auto opened = (*env)->table(kNames[i], flags_of(i));
    if (!opened.ok()) std::abort();
    t[i] = *opened;
  }
  Status s = (*env)->write([&](WriteTxn& w) {
    for (std::uint64_t k = 0; k < 400; ++k)
      MOCAPDB_RETURN_IF_ERROR(w.put(t[0], encode_u64(k), std::string(40 + k % 50, static_cast<char>('a' + k % 26))));
    for (std::uint64_t k = 0; k < 8; ++k)
      MOCAPDB_RETURN_IF_ERROR(w.put(t[1], encode_u64(k), std::string(5000 + 900 * k, static_cast<char>(k))));
    for (std::uint64_t k = 0; k < 900; ++k)
      MOCAPDB_RETURN_IF_ERROR(w.put(t[2], encode_u64(k < 700 ? 0 : k % 20), encode_u64(k)));
    return Status::OK();
  });
  if (!s.ok() || !write_all(**env, t, false).ok()) std::abort();
  env->reset();
  std::ifstream in(file(), std::ios::binary);
  g_image.assign(std::istreambuf_iterator<char>(in), {});
  if (g_image.size() < 3 * 4096) std::abort();
}

// The open's status (the rest runs only when it opened). readable_bytes:
// a restored copy grown past its source (opened read-only, as salvage does).
Status exercise(const std::filesystem::path& path, bool read_only, bool write, bool clear,
                std::uint64_t readable_bytes = 0) {
  EnvOptions o = options(read_only || readable_bytes != 0);
  o.readable_bytes = readable_bytes;
  if (readable_bytes != 0) write = false;
  auto env = Environment::open(path, o);
  if (!env.ok()) return env.status();
  Table t[3];
  bool have[3] = {false, false, false};
  for (int i = 0; i < 3; ++i) {
    auto opened = (*env)->table(kNames[i], flags_of(i));
    if (opened.ok()) t[i] = *opened, have[i] = true;
  }
  {
    auto txn = (*env)->begin_read();
    if (!txn.ok()) return Status::OK();
    for (int i = 0; i < 3; ++i) {
      if (!have[i]) continue;
      std::size_t bytes = 0;
      auto c = txn->cursor(t[i]);
      for (bool more = c.first(); more; more = c.next()) bytes += c.key().size() + c.value().size();
      (void)bytes;
      (void)txn->get(t[i], encode_u64(7));
      // Salvage's read of a damaged table: a lookup's own path checked, then LMDB's get unchecked.
      if (i < 2) {
        for (std::uint64_t key : {std::uint64_t{3}, std::uint64_t{7}, std::uint64_t{150}, std::uint64_t{399}}) {
          PageCheck path;
          if (txn->check_path(kNames[i], encode_u64(key), path).ok() && path.problems.empty() && !path.skipped)
            (void)txn->get(t[i].unchecked(), encode_u64(key));
        }
      }
      (void)txn->entries(t[i]);
    }
    PageCheck whole;
    (void)txn->check_pages("", true, whole);
  }
  (void)(*env)->stats();
  if (write && !read_only && have[0] && have[1] && have[2]) (void)write_all(**env, t, clear);
  return Status::OK();
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  build_seed();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 1) return 0;
  const std::uint8_t mode = data[0];
  std::string copy = g_image;
  for (std::size_t i = 1; i + 4 <= size; i += 4) {
    const std::size_t off = (data[i] | data[i + 1] << 8 | std::size_t{data[i + 2]} << 16) % copy.size();
    copy[off] = static_cast<char>(copy[off] ^ data[i + 3]);
  }
  if (mode & 8) copy.resize(copy.size() - std::min(copy.size() - 4096, std::size_t{4096} * (1 + (mode >> 4))));
  write_file(copy);
  if (check_meta_pages(file()).ok() &&
      !exercise(file(), /*read_only=*/mode & 1, /*write=*/mode & 2, /*clear=*/mode & 4).IsCorruption())
    return 0;
  // Refused as damaged: the copy salvage would read (another snapshot, or grown past a cut).
  const std::filesystem::path restored = g_dir / "restored";
  std::error_code ec;
  std::filesystem::remove(restored, ec);
  std::filesystem::remove(restored.string() + "-lock", ec);
  if (auto r = restore_snapshot(file(), restored); r.ok())
    (void)exercise(restored, /*read_only=*/mode & 1, /*write=*/mode & 2, /*clear=*/mode & 4,
                   r->grown_to != 0 ? r->source_bytes : 0);
  std::filesystem::remove(restored, ec);
  std::filesystem::remove(restored.string() + "-lock", ec);
  return 0;
}
