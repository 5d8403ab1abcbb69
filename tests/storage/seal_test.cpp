// Sealed values: the codec alone (every single-bit flip, key binding, values
// written before seals) and through tables (put/get/cursor, a damaged value
// in the file).
#include <doctest/doctest.h>

#include <cstring>
#include <fstream>
#include <random>
#include <string>

#include "storage/keys.h"
#include "storage/seal.h"
#include "storage_test_util.h"

using namespace mocapdb::storage;
using namespace mocapdb::storage::testutil;
using mocapdb::Status;
using mocapdb::testing::TempDir;

namespace {

std::string sealed(std::string_view key, std::string_view payload) {
  std::string out(payload.size() + kSealSize, '\0');
  write_sealed(key, payload, out.data());
  return out;
}

std::string random_bytes(std::mt19937& rng, size_t n) {
  std::string s(n, '\0');
  for (char& c : s) c = static_cast<char>(rng());
  return s;
}

}  // namespace

TEST_CASE("seal: round trip, in place, and the payload keeps its offset") {
  std::mt19937 rng(1);
  for (size_t n : {0u, 1u, 7u, 8u, 9u, 300u, 70000u}) {
    const std::string key = encode_u64(42), payload = random_bytes(rng, n);
    const std::string s = sealed(key, payload);
    REQUIRE(s.size() == n + kSealSize);
    CHECK(s.substr(0, n) == payload);
    for (SealMode mode : {SealMode::kAccept, SealMode::kRequire}) {
      auto u = unseal(key, s, mode, "t");
      REQUIRE_MESSAGE(u.ok(), u.status().ToString());
      CHECK(u->sealed);
      CHECK(u->payload == payload);
      CHECK(u->payload.data() == s.data());
    }
    std::string in_place = payload + std::string(kSealSize, '\0');
    write_sealed(key, std::string_view(in_place.data(), n), in_place.data());
    CHECK(in_place == s);
  }
  // kNone returns the stored bytes as they are, seal and all.
  const std::string s = sealed("k", "abc");
  CHECK(unseal("k", s, SealMode::kNone, "t")->payload == s);
}

TEST_CASE("seal: every single-bit flip is refused or leaves the payload intact") {
  std::mt19937 rng(2);
  for (size_t n : {0u, 5u, 64u, 1000u}) {
    const std::string key = encode_u64(7), payload = random_bytes(rng, n);
    const std::string good = sealed(key, payload);
    int refused = 0, magic_hits = 0;
    for (size_t byte = 0; byte < good.size(); ++byte) {
      for (int bit = 0; bit < 8; ++bit) {
        std::string bad = good;
        bad[byte] = static_cast<char>(bad[byte] ^ (1 << bit));
        auto strict = unseal(key, bad, SealMode::kRequire, "t");
        CHECK_FALSE(strict.ok());  // CRC-32C detects every single-bit error
        if (!strict.ok()) CHECK(strict.status().IsCorruption());
        auto lenient = unseal(key, bad, SealMode::kAccept, "t");
        if (lenient.ok()) {
          // Only a flip in the magic makes the value look unsealed: the
          // payload in front of it is then the undamaged one.
          CHECK(byte >= n);
          CHECK(byte < n + 4);
          CHECK_FALSE(lenient->sealed);
          CHECK(lenient->payload.substr(0, n) == payload);
          ++magic_hits;
        } else {
          ++refused;
        }
      }
    }
    CHECK(magic_hits == 32);
    CHECK(refused == static_cast<int>(good.size()) * 8 - 32);
  }
}

TEST_CASE("seal: bound to its key; values without a seal follow the mode") {
  const std::string payload = "a FlatBuffer record's bytes";
  const std::string s = sealed(encode_u64(1), payload);
  auto moved = unseal(encode_u64(2), s, SealMode::kAccept, "clips");
  REQUIRE_FALSE(moved.ok());
  CHECK(moved.status().IsCorruption());
  CHECK(moved.status().ToString().find("clips/") != std::string::npos);
  // The key's length is in the checksum: bytes moved between key and payload differ.
  CHECK_FALSE(unseal("ab", sealed("a", "b" + payload), SealMode::kAccept, "t").ok());

  // A value written before seals: taken as it is, or refused when required.
  auto old = unseal(encode_u64(1), payload, SealMode::kAccept, "t");
  REQUIRE(old.ok());
  CHECK_FALSE(old->sealed);
  CHECK(old->payload == payload);
  auto refused = unseal(encode_u64(1), payload, SealMode::kRequire, "t");
  REQUIRE_FALSE(refused.ok());
  CHECK(refused.status().ToString().find("no seal") != std::string::npos);
  CHECK_FALSE(unseal("k", "", SealMode::kRequire, "t").ok());
  CHECK(unseal("k", "", SealMode::kAccept, "t")->payload.empty());
}

TEST_CASE("sealed tables: put seals, get and cursors unseal, a damaged value is named and skipped") {
  TempDir dir;
  auto file = dir / "db.mdb";
  const std::string big(100000, 'r');  // overflow pages
  {
    auto env = open_env(file);
    Table raw = open_table(*env, "records");
    Table t = raw.with_seal(SealMode::kRequire);
    Table set = open_table(*env, "set", TableFlags::kDupSort | TableFlags::kDupFixed);
    CHECK(set.with_seal(SealMode::kRequire).seal() == SealMode::kNone);  // sets are never sealed
    REQUIRE(env->write([&](WriteTxn& w) {
      MOCAPDB_RETURN_IF_ERROR(w.put(t, encode_u64(1), "one"));
      MOCAPDB_RETURN_IF_ERROR(w.put(t, encode_u64(2), "marker-two"));
      MOCAPDB_RETURN_IF_ERROR(w.put(t, encode_u64(3), big));
      MOCAPDB_RETURN_IF_ERROR(w.put(raw, encode_u64(4), "unsealed"));
      CHECK(*w.get(t, encode_u64(1)) == "one");  // own writes, unsealed
      CHECK(w.put(t, encode_u64(1), "again", PutFlags::kNoOverwrite).code() == Status::Code::kAlreadyExists);
      return w.put(set, "s", encode_u64(9));
    }).ok());
    auto txn = env->begin_read();
    REQUIRE(txn.ok());
    CHECK(*txn->get(t, encode_u64(1)) == "one");  // the failed kNoOverwrite left it
    CHECK(*txn->get(t, encode_u64(3)) == big);
    CHECK(txn->get(raw, encode_u64(1))->size() == 3 + kSealSize);
    CHECK(txn->get(t, encode_u64(4)).status().IsCorruption());            // required, absent
    CHECK(*txn->get(t.with_seal(SealMode::kAccept), encode_u64(4)) == "unsealed");
    CHECK(*txn->get(t.with_seal(SealMode::kAccept), encode_u64(1)) == "one");  // a seal found is checked, removed
  }

  // Damage one byte of record 2 in the file.
  std::string image;
  {
    std::ifstream in(file, std::ios::binary);
    image.assign(std::istreambuf_iterator<char>(in), {});
  }
  const size_t at = image.find("marker-two");
  REQUIRE(at != std::string::npos);
  REQUIRE(image.find("marker-two", at + 1) == std::string::npos);
  image[at + 3] ^= 0x20;
  {
    std::ofstream out(file, std::ios::binary | std::ios::trunc);
    out.write(image.data(), static_cast<std::streamsize>(image.size()));
  }
  auto env = open_env(file);
  Table t = open_table(*env, "records").with_seal(SealMode::kAccept);
  auto txn = env->begin_read();
  REQUIRE(txn.ok());
  auto damaged = txn->get(t, encode_u64(2));
  REQUIRE_FALSE(damaged.ok());
  CHECK(damaged.status().IsCorruption());
  CHECK(damaged.status().ToString().find("records/") != std::string::npos);
  std::vector<std::string> seen;
  int bad = 0;
  auto c = txn->cursor(t);
  for (bool ok = c.first(); ok; ok = c.next()) {
    if (!c.value_status().ok()) {
      ++bad;
      CHECK(c.value().empty());
      CHECK(*decode_u64(c.key()) == 2);
      continue;
    }
    seen.emplace_back(c.value());
  }
  CHECK(c.status().ok());
  CHECK(bad == 1);
  CHECK(seen == std::vector<std::string>{"one", big, "unsealed"});
  txn->end();
  // kAccept writes what builds before seals wrote: the value as given.
  Table plain = open_table(*env, "plain");
  REQUIRE(env->write([&](WriteTxn& w) { return w.put(plain.with_seal(SealMode::kAccept), encode_u64(5), "plain"); }).ok());
  CHECK(get_or(*env, plain, encode_u64(5)) == "plain");
}
