#include "storage/seal.h"

#include <cstring>
#include <string>

#include "storage/crc32c.h"
#include "storage/keys.h"

namespace mocapdb::storage {
namespace {

constexpr char kMagic[4] = {'M', 'S', 'L', '1'};

uint32_t seal_crc(std::string_view key, std::string_view payload) {
  const uint32_t n = static_cast<uint32_t>(key.size());
  const unsigned char size_le[4] = {static_cast<unsigned char>(n), static_cast<unsigned char>(n >> 8),
                                    static_cast<unsigned char>(n >> 16), static_cast<unsigned char>(n >> 24)};
  uint32_t crc = crc32c(size_le, sizeof size_le);
  crc = crc32c(key.data(), key.size(), crc);
  return crc32c(payload.data(), payload.size(), crc);
}

uint32_t load_le32(const char* p) {
  const auto* u = reinterpret_cast<const unsigned char*>(p);
  return uint32_t{u[0]} | uint32_t{u[1]} << 8 | uint32_t{u[2]} << 16 | uint32_t{u[3]} << 24;
}

// "clips/42", "models/1", "meta/state": integers as the engine names them
// (keys.h: stored big-endian), text as text, anything else in hex.
std::string name_of(std::string_view table, std::string_view key) {
  bool printable = !key.empty();
  for (char c : key) printable = printable && c >= 0x20 && c < 0x7f;
  std::string out = std::string(table) + "/";
  if (printable && key.size() <= 64) return out + std::string(key);
  if (key.size() == 8) return out + std::to_string(load_u64_be(key));
  if (key.size() == 4) return out + std::to_string(load_u32_be(key));
  return out + describe_key(key);
}

}  // namespace

void write_sealed(std::string_view key, std::string_view payload, char* dst) {
  const uint32_t crc = seal_crc(key, payload);
  if (dst != payload.data() && !payload.empty()) std::memmove(dst, payload.data(), payload.size());
  char* tail = dst + payload.size();
  std::memcpy(tail, kMagic, 4);
  for (int i = 0; i < 4; ++i) tail[4 + i] = static_cast<char>((crc >> (8 * i)) & 0xFF);
}

Result<Unsealed> unseal(std::string_view key, std::string_view stored, SealMode mode,
                        std::string_view table_name) {
  const auto where = [&] { return name_of(table_name, key); };
  if (mode == SealMode::kNone) return Unsealed{stored, false};
  const bool has_magic =
      stored.size() >= kSealSize && std::memcmp(stored.data() + stored.size() - kSealSize, kMagic, 4) == 0;
  if (!has_magic) {
    if (mode == SealMode::kRequire)
      return Status::Corruption(where() + ": value of " + std::to_string(stored.size()) +
                                " bytes has no seal (every value of this file is sealed)");
    return Unsealed{stored, false};
  }
  const std::string_view payload = stored.substr(0, stored.size() - kSealSize);
  if (load_le32(stored.data() + stored.size() - 4) != seal_crc(key, payload))
    return Status::Corruption(where() + ": value fails its seal checksum (damaged, or under another key)");
  return Unsealed{payload, true};
}

}  // namespace mocapdb::storage
