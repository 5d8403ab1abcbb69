#include "storage/keys.h"

#include <cassert>

namespace mocapdb::storage {

void append_u64(std::string& dst, uint64_t v) {
  for (int shift = 56; shift >= 0; shift -= 8) dst.push_back(static_cast<char>((v >> shift) & 0xff));
}

void append_u32(std::string& dst, uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8) dst.push_back(static_cast<char>((v >> shift) & 0xff));
}

std::string encode_u64(uint64_t v) {
  std::string s;
  s.reserve(8);
  append_u64(s, v);
  return s;
}

std::string encode_u32(uint32_t v) {
  std::string s;
  s.reserve(4);
  append_u32(s, v);
  return s;
}

uint64_t load_u64_be(std::string_view bytes) {
  assert(bytes.size() >= 8);
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v = (v << 8) | static_cast<unsigned char>(bytes[i]);
  return v;
}

uint32_t load_u32_be(std::string_view bytes) {
  assert(bytes.size() >= 4);
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v = (v << 8) | static_cast<unsigned char>(bytes[i]);
  return v;
}

Result<uint64_t> decode_u64(std::string_view bytes) {
  if (bytes.size() != 8) {
    return Status::Corruption("u64 key must be 8 bytes, got " + std::to_string(bytes.size()));
  }
  return load_u64_be(bytes);
}

Result<uint32_t> decode_u32(std::string_view bytes) {
  if (bytes.size() != 4) {
    return Status::Corruption("u32 key must be 4 bytes, got " + std::to_string(bytes.size()));
  }
  return load_u32_be(bytes);
}

std::string describe_key(std::string_view key) {
  bool printable = !key.empty();
  for (char c : key) printable = printable && c >= 0x20 && c < 0x7f;
  if (printable && key.size() <= 64) return "'" + std::string(key) + "'";
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out = "0x";
  for (size_t i = 0; i < key.size() && i < 32; ++i) {
    auto b = static_cast<unsigned char>(key[i]);
    out.push_back(kHex[b >> 4]);
    out.push_back(kHex[b & 15]);
  }
  if (key.size() > 32) out += "...";
  return out;
}

}  // namespace mocapdb::storage
