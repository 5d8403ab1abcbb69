// Key codecs. Integers are stored big-endian so that LMDB's default
// memcmp order equals numeric order (and files are byte-order portable).
//
// Thread-safety: pure functions.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "mocapdb/status.h"

namespace mocapdb::storage {

std::string encode_u64(uint64_t v);
std::string encode_u32(uint32_t v);

// Appends the 8/4 big-endian bytes to `dst` (for composite keys).
void append_u64(std::string& dst, uint64_t v);
void append_u32(std::string& dst, uint32_t v);

// Returns Corruption unless `bytes` is exactly 8 (4) bytes long.
Result<uint64_t> decode_u64(std::string_view bytes);
Result<uint32_t> decode_u32(std::string_view bytes);

// Reads a big-endian integer at the front of `bytes` without a length check
// beyond the one stated. REQUIRES: bytes.size() >= 8 (4).
uint64_t load_u64_be(std::string_view bytes);
uint32_t load_u32_be(std::string_view bytes);

// A short printable rendering of a key for error messages: the text if it
// is printable ASCII, else "0x" + hex (at most 32 bytes shown).
std::string describe_key(std::string_view key);

}  // namespace mocapdb::storage
