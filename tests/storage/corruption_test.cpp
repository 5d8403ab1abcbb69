// Damaged database files: flipped, zeroed and truncated bytes at seeded
// positions. Each damaged copy is read in a child process so that a crash
// is counted rather than fatal; the outcome categories are reported.
#include <doctest/doctest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <random>

#include "storage/blob.h"
#include "storage/keys.h"
#include "storage_test_util.h"

using namespace mocapdb::storage;
using namespace mocapdb::storage::testutil;
using mocapdb::Status;
using mocapdb::testing::TempDir;

namespace {

constexpr uint64_t kRows = 300;

std::vector<float> row_floats(uint64_t k) {
  std::vector<float> v(50 + (k * 7919) % 3000);
  for (size_t i = 0; i < v.size(); ++i) v[i] = static_cast<float>((k + 1) * 0.25 + static_cast<double>(i % 97));
  return v;
}

void build_database(const std::filesystem::path& file) {
  auto env = open_env(file);
  Table rows = open_table(*env, "rows");
  Table sets = open_table(*env, "sets", TableFlags::kDupFixed);
  REQUIRE(env->write([&](WriteTxn& w) {
    for (uint64_t k = 0; k < kRows; ++k) {
      std::string key = encode_u64(k);
      MOCAPDB_RETURN_IF_ERROR(w.put(rows, key, encode_array<float>(row_floats(k), 3, key)));
      MOCAPDB_RETURN_IF_ERROR(w.put(sets, encode_u64(k % 10), encode_u64(k)));
    }
    return Status::OK();
  }).ok());
}

// kValueMoved: an intact value read under a damaged key (blobs bound to
// their key prevent it). kSetDamaged: a damaged member of a set of u64s, or
// a lost row -- LMDB keeps no checksums, so storage/ cannot see those; the
// engine's verify can, by cross-checking sets against records.
enum Outcome { kIntact = 0, kOpenRefused = 1, kReadError = 2, kValueWrong = 3, kSetDamaged = 4, kValueMoved = 5 };
constexpr int kOutcomes = 6;

// The row whose value `values` is, if any (row_floats(j)[0] == (j + 1) / 4).
bool is_some_rows_value(const std::vector<float>& values) {
  if (values.empty()) return false;
  double j = static_cast<double>(values[0]) * 4.0 - 1.0;
  return j >= 0 && j < kRows && values == row_floats(static_cast<uint64_t>(j));
}

// Child side: read everything; the exit code is the Outcome.
[[noreturn]] void read_all(const std::filesystem::path& file) {
  // Die quietly: no doctest signal handlers, no LMDB assertion text.
  for (int sig : {SIGABRT, SIGSEGV, SIGBUS, SIGFPE, SIGILL}) ::signal(sig, SIG_DFL);
  if (FILE* null = std::freopen("/dev/null", "w", stderr); null == nullptr) ::_exit(99);
  bool set_damaged = false;
  EnvOptions o;
  o.read_only = true;
  auto env = Environment::open(file, o);
  if (!env.ok()) ::_exit(kOpenRefused);
  auto rows = (*env)->table("rows");
  auto sets = (*env)->table("sets", TableFlags::kDupFixed);
  if (!rows.ok() || !sets.ok()) ::_exit(kReadError);
  auto txn = (*env)->begin_read();
  if (!txn.ok()) ::_exit(kReadError);
  bool error = false;
  uint64_t seen = 0;
  Cursor c = txn->cursor(*rows);
  std::vector<float> values;
  for (bool ok = c.first(); ok; ok = c.next(), ++seen) {
    auto k = decode_u64(c.key());
    if (!k.ok()) { error = true; continue; }
    Status s = decode_array<float>(c.value(), 1 << 20, values, "rows", c.key());
    if (!s.ok()) { error = true; continue; }
    // Bound to its key, a blob decodes only under that key.
    if (values != row_floats(*k)) ::_exit(is_some_rows_value(values) ? kValueMoved : kValueWrong);
  }
  if (!c.status().ok()) error = true;
  uint64_t members = 0;
  Cursor d = txn->cursor(*sets);
  for (bool ok = d.first(); ok; ok = d.next()) {
    auto k = decode_u64(d.key());
    auto v = decode_u64(d.value());
    if (!k.ok() || !v.ok()) { error = true; continue; }
    if (*v % 10 != *k || *v >= kRows) set_damaged = true;
    ++members;
  }
  if (!d.status().ok()) error = true;
  if (!error && (seen != kRows || members != kRows)) set_damaged = true;
  ::_exit(error ? kReadError : set_damaged ? kSetDamaged : kIntact);
}

// Waits up to 20 s for the child; kills it and returns false if it hangs.
bool wait_with_deadline(pid_t child, int& status) {
  for (int i = 0; i < 20000; ++i) {
    if (::waitpid(child, &status, WNOHANG) == child) return true;
    ::usleep(1000);
  }
  ::kill(child, SIGKILL);
  ::waitpid(child, &status, 0);
  return false;
}

}  // namespace

TEST_CASE("damaged files: truncation is refused at open (or cut only free pages); a damaged value is never returned as good") {
  const char* env_trials = std::getenv("MOCAPDB_CORRUPTION_TRIALS");
  const int trials = env_trials ? std::atoi(env_trials) : 100;
  const unsigned seed = std::random_device{}();
  MESSAGE("corruption trials: " << trials << " per kind, seed " << seed);
  std::mt19937 rng(seed);
  TempDir dir;
  auto pristine = dir / "pristine";
  build_database(pristine);
  std::string bytes;
  {
    std::ifstream in(pristine, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  REQUIRE(bytes.size() > 100000);
  const std::string kinds[] = {"flip", "zero", "truncate"};
  for (int kind = 0; kind < 3; ++kind) {
    int counts[kOutcomes] = {};
    int crashes = 0;
    int hangs = 0;
    for (int trial = 0; trial < trials; ++trial) {
      std::string damaged = bytes;
      size_t pos = rng() % damaged.size();
      if (kind == 0) damaged[pos] = static_cast<char>(damaged[pos] ^ (1 << (rng() % 8)));
      if (kind == 1) for (size_t i = pos; i < std::min(pos + 64, damaged.size()); ++i) damaged[i] = 0;
      if (kind == 2) damaged.resize(pos);
      auto file = dir / "damaged";
      std::filesystem::remove(file);
      std::filesystem::remove(file.string() + "-lock");
      std::ofstream(file, std::ios::binary).write(damaged.data(), static_cast<std::streamsize>(damaged.size()));
      pid_t child = ::fork();
      REQUIRE(child >= 0);
      if (child == 0) read_all(file);
      int status = 0;
      if (!wait_with_deadline(child, status)) {
        ++hangs;
        FAIL_CHECK(kinds[kind] << " at " << pos << ": reader hung (killed after 20 s), seed " << seed);
        continue;
      }
      if (WIFSIGNALED(status)) {
        ++crashes;
        MESSAGE(kinds[kind] << " at " << pos << ": child died of signal " << WTERMSIG(status));
      } else {
        int code = WEXITSTATUS(status);
        REQUIRE(code >= 0);
        REQUIRE(code < kOutcomes);
        ++counts[code];
        CHECK_MESSAGE(code != kValueWrong, kinds[kind] << " at byte " << pos << " read back a wrong value (seed " << seed << ")");
        CHECK_MESSAGE(code != kValueMoved, kinds[kind] << " at byte " << pos << " moved a value to another key (seed " << seed << ")");
      }
    }
    MESSAGE(kinds[kind] << ": intact " << counts[kIntact] << ", refused at open " << counts[kOpenRefused]
                        << ", read error " << counts[kReadError] << ", wrong value " << counts[kValueWrong]
                        << ", moved value " << counts[kValueMoved] << ", set damage unseen " << counts[kSetDamaged]
                        << ", crashed " << crashes << ", hung " << hangs);
    if (kind == 2) {
      // Refused at open, or intact when the cut took only free pages (a healthy
      // file may end before its last page: LMDB frees some runs unwritten).
      CHECK(crashes == 0);
      CHECK(counts[kOpenRefused] + counts[kIntact] == trials);
    }
  }
}
