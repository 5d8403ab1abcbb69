// Key codecs and CRC-32C.
#include <doctest/doctest.h>

#include <algorithm>
#include <random>
#include <string>
#include <vector>

#include "storage/crc32c.h"
#include "storage/keys.h"

using namespace mocapdb::storage;
using mocapdb::Status;

TEST_CASE("u64/u32 keys round trip and sort numerically") {
  std::mt19937_64 rng(7);
  std::vector<uint64_t> values = {0, 1, 255, 256, 65535, 1ull << 32, UINT64_MAX - 1, UINT64_MAX};
  for (int i = 0; i < 200; ++i) values.push_back(rng());
  for (uint64_t v : values) {
    auto d = decode_u64(encode_u64(v));
    REQUIRE(d.ok());
    CHECK(*d == v);
  }
  std::vector<std::string> encoded;
  for (uint64_t v : values) encoded.push_back(encode_u64(v));
  std::sort(values.begin(), values.end());
  std::sort(encoded.begin(), encoded.end());  // byte order
  for (size_t i = 0; i < values.size(); ++i) CHECK(*decode_u64(encoded[i]) == values[i]);

  for (uint32_t v : {0u, 1u, 0x01020304u, UINT32_MAX}) CHECK(*decode_u32(encode_u32(v)) == v);
  CHECK(encode_u32(0x01020304u) == std::string("\x01\x02\x03\x04", 4));
}

TEST_CASE("decoding keys of the wrong length is Corruption") {
  CHECK(decode_u64("1234567").status().IsCorruption());
  CHECK(decode_u64("123456789").status().IsCorruption());
  CHECK(decode_u64("").status().IsCorruption());
  CHECK(decode_u32("12345").status().IsCorruption());
}

TEST_CASE("composite keys: append keeps prefix order") {
  std::string a = encode_u64(5);
  append_u32(a, 9);
  std::string b = encode_u64(5);
  append_u32(b, 10);
  std::string c = encode_u64(6);
  append_u32(c, 0);
  CHECK(a < b);
  CHECK(b < c);
  CHECK(load_u64_be(a) == 5);
  CHECK(load_u32_be(std::string_view(a).substr(8)) == 9);
}

TEST_CASE("describe_key renders text or hex") {
  CHECK(describe_key("tags") == "'tags'");
  CHECK(describe_key(encode_u32(0xdeadbeef)) == "0xdeadbeef");
  CHECK(describe_key(std::string(40, '\0')).ends_with("..."));
}

TEST_CASE("crc32c matches the standard check values") {
  CHECK(crc32c("123456789", 9) == 0xE3069283u);
  CHECK(crc32c("", 0) == 0u);
  std::string zeros(32, '\0');
  CHECK(crc32c(zeros.data(), zeros.size()) == 0x8A9136AAu);  // RFC 3720 B.4
  std::string ff(32, '\xff');
  CHECK(crc32c(ff.data(), ff.size()) == 0x62A8AB43u);
}

TEST_CASE("crc32c chains and agrees with a bytewise reference at every length") {
  auto bytewise = [](const std::string& s) {
    uint32_t crc = ~0u;
    for (unsigned char ch : s) {
      crc ^= ch;
      for (int k = 0; k < 8; ++k) crc = (crc & 1) ? (crc >> 1) ^ 0x82F63B78u : crc >> 1;
    }
    return ~crc;
  };
  std::mt19937 rng(11);
  std::string data(300, '\0');
  for (char& c : data) c = static_cast<char>(rng());
  for (size_t n = 0; n <= data.size(); n += 7) {
    std::string prefix = data.substr(0, n);
    CHECK(crc32c(prefix.data(), n) == bytewise(prefix));
    size_t cut = n / 3;
    CHECK(crc32c(prefix.data() + cut, n - cut, crc32c(prefix.data(), cut)) == bytewise(prefix));
  }
}

TEST_CASE("crc32c's three-lane instruction path agrees with the software path across its lane boundaries") {
  // Lanes of 4096 and 256 bytes, three per chunk, the rest in one chain:
  // lengths just below, at and above each chunk size and their sums.
  if (!crc32c_uses_hardware()) MESSAGE("no CRC32 instruction here: both sides are the software path");
  std::mt19937 rng(13);
  std::string data(40000, '\0');
  for (char& c : data) c = static_cast<char>(rng());
  std::vector<size_t> lengths;
  for (size_t chunk : {size_t{768}, size_t{12288}})
    for (size_t times : {size_t{1}, size_t{2}, size_t{3}})
      for (long delta : {-9L, -8L, -1L, 0L, 1L, 7L, 8L, 255L, 769L})
        lengths.push_back(static_cast<size_t>(static_cast<long>(chunk * times) + delta));
  lengths.push_back(12288 + 768 * 3 + 5);
  lengths.push_back(data.size() - 9);
  for (size_t offset : {size_t{0}, size_t{1}, size_t{5}, size_t{8}})
    for (size_t n : lengths) {
      const uint32_t seed = rng();
      CHECK(crc32c(data.data() + offset, n, seed) == crc32c_portable(data.data() + offset, n, seed));
      const size_t cut = n / 2 + 3;  // chaining across a split that is no lane boundary
      CHECK(crc32c(data.data() + offset + cut, n - cut, crc32c(data.data() + offset, cut)) ==
            crc32c_portable(data.data() + offset, n));
    }
}

TEST_CASE("crc32c's instruction path and its software path agree at every length, offset and seed") {
  MESSAGE("crc32c uses the CRC32 instruction: " << std::string(crc32c_uses_hardware() ? "yes" : "no"));
  std::mt19937 rng(12);
  std::string data(600, '\0');
  for (char& c : data) c = static_cast<char>(rng());
  for (size_t offset = 0; offset < 9; ++offset) {
    for (size_t n = 0; offset + n <= data.size(); n += (n < 40 ? 1 : 13)) {
      const uint32_t seed = rng();
      CHECK(crc32c(data.data() + offset, n) == crc32c_portable(data.data() + offset, n));
      CHECK(crc32c(data.data() + offset, n, seed) == crc32c_portable(data.data() + offset, n, seed));
    }
  }
}
