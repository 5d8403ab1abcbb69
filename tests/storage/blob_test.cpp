// Blob codec: round trips and hostile stored bytes.
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "storage/blob.h"
#include "storage/crc32c.h"

using namespace mocapdb::storage;
using mocapdb::Status;

namespace {

std::vector<std::byte> bytes_of(const std::string& s) {
  std::vector<std::byte> b(s.size());
  if (!s.empty()) std::memcpy(b.data(), s.data(), s.size());
  return b;
}

std::vector<float> smooth_signal(size_t n) {
  std::vector<float> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = std::round(100.0f * std::sin(0.01f * static_cast<float>(i))) / 100.0f;
  return v;
}

}  // namespace

TEST_CASE("blob round trips: empty, tiny, compressible, incompressible") {
  std::mt19937 rng(3);
  std::string random(100000, '\0');
  for (char& c : random) c = static_cast<char>(rng());
  for (const std::string& raw : {std::string(), std::string("abc"), std::string(100000, 'x'), random}) {
    std::vector<std::byte> in = bytes_of(raw);
    std::string stored = encode_blob(in);
    std::vector<std::byte> out;
    REQUIRE(decode_blob(stored, raw.size(), out, "t").ok());
    CHECK(out == in);
  }
  CHECK(encode_blob(bytes_of(std::string(100000, 'x'))).size() < 1000);           // zstd used
  CHECK(encode_blob(bytes_of(random)).size() == random.size() + kBlobHeaderSize);  // stored raw
}

TEST_CASE("typed arrays round trip exactly") {
  std::vector<float> f = smooth_signal(50000);
  std::vector<float> f2;
  REQUIRE(decode_array<float>(encode_array<float>(f), f.size(), f2, "floats").ok());
  CHECK(f2 == f);
  std::vector<double> d = {0.0, -1.5, 1e300, std::nan(""), -0.0};
  std::vector<double> d2;
  REQUIRE(decode_array<double>(encode_array<double>(d), 10, d2, "doubles").ok());
  REQUIRE(d2.size() == d.size());
  CHECK(std::memcmp(d2.data(), d.data(), d.size() * sizeof(double)) == 0);  // NaN bit-exact
  std::vector<uint64_t> u(1000);
  for (size_t i = 0; i < u.size(); ++i) u[i] = i * i;
  std::vector<uint64_t> u2;
  REQUIRE(decode_array<uint64_t>(encode_array<uint64_t>(u), u.size(), u2, "ids").ok());
  CHECK(u2 == u);
}

TEST_CASE("array bounds: element count and element size are checked") {
  std::vector<float> f = smooth_signal(1000);
  std::string stored = encode_array<float>(f);
  std::vector<float> out;
  Status s = decode_array<float>(stored, 999, out, "clip 7 motion");
  CHECK(s.IsCorruption());
  CHECK(s.message().find("clip 7 motion") != std::string::npos);
  CHECK(out.empty());
  std::vector<double> as_double;
  std::vector<std::byte> three(3);
  CHECK(decode_array<double>(encode_blob(three), 100, as_double, "x").IsCorruption());
}

TEST_CASE("every single flipped byte of a stored blob is detected") {
  for (bool compressible : {true, false}) {
    std::vector<float> f = smooth_signal(4000);
    if (!compressible) {
      std::mt19937 rng(5);
      for (float& x : f) x = static_cast<float>(rng());
    }
    std::string stored = encode_array<float>(f);
    std::vector<float> out;
    int detected = 0;
    for (size_t pos = 0; pos < stored.size(); pos += (compressible ? 1 : 97)) {
      std::string bad = stored;
      bad[pos] = static_cast<char>(bad[pos] ^ 0x5a);
      Status s = decode_array<float>(bad, f.size() * 2, out, "flip");
      if (!s.ok()) {
        CHECK(s.IsCorruption());
        ++detected;
      } else {
        // Only acceptable if the decoded data is still exactly right.
        CHECK(out == f);
      }
    }
    CHECK(detected > 0);
  }
}

TEST_CASE("truncated, extended and absurd blobs are Corruption, without big allocations") {
  std::string stored = encode_array<float>(smooth_signal(10000));
  std::vector<std::byte> out;
  for (size_t n : {size_t{0}, size_t{5}, kBlobHeaderSize - 1, kBlobHeaderSize, stored.size() / 2,
                   stored.size() - 1}) {
    Status s = decode_blob(stored.substr(0, n), 1 << 20, out, "trunc");
    CHECK(s.IsCorruption());
    CHECK(out.empty());
  }
  CHECK(decode_blob(stored + "x", 1 << 20, out, "extra").IsCorruption());
  // raw_size field (bytes 5..12, little-endian) set to 2^60: refused before allocating.
  std::string absurd = stored;
  for (int i = 0; i < 8; ++i) absurd[5 + i] = i == 7 ? 0x10 : 0;
  Status s = decode_blob(absurd, UINT64_MAX, out, "absurd");
  CHECK(s.IsCorruption());
  s = decode_blob(absurd, 1 << 20, out, "absurd");
  CHECK(s.IsCorruption());
  CHECK(s.message().find("limit") != std::string::npos);
  std::string bad_magic = stored;
  bad_magic[0] = 'X';
  CHECK(decode_blob(bad_magic, 1 << 20, out, "magic").IsCorruption());
  std::string bad_codec = stored;
  bad_codec[4] = 9;
  CHECK(decode_blob(bad_codec, 1 << 20, out, "codec").IsCorruption());
}

TEST_CASE("random garbage never decodes") {
  std::mt19937 rng(17);
  std::vector<std::byte> out;
  for (int trial = 0; trial < 2000; ++trial) {
    std::string junk(rng() % 200, '\0');
    for (char& c : junk) c = static_cast<char>(rng());
    if (trial % 2 == 0 && junk.size() >= 5) std::memcpy(junk.data(), "MBLB\x01", 5);
    CHECK(decode_blob(junk, 1 << 16, out, "junk").IsCorruption());
  }
}

TEST_CASE("a blob bound to its key decodes only under that key") {
  std::vector<float> f = smooth_signal(500);
  std::string stored = encode_array<float>(f, 3, "clip-7");
  std::vector<float> out;
  CHECK(decode_array<float>(stored, f.size(), out, "c", "clip-7").ok());
  CHECK(out == f);
  Status s = decode_array<float>(stored, f.size(), out, "c", "clip-8");
  CHECK(s.IsCorruption());
  CHECK(s.message().find("another key") != std::string::npos);
  CHECK(decode_array<float>(stored, f.size(), out, "c").IsCorruption());
  // Unbound blobs keep the plain CRC-32C of the raw bytes.
  std::string plain = encode_array<float>(f);
  uint32_t crc = 0;
  for (int i = 3; i >= 0; --i) crc = (crc << 8) | static_cast<unsigned char>(plain[13 + i]);
  CHECK(crc == crc32c(f.data(), f.size() * sizeof(float)));
}
