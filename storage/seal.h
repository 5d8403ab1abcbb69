// Sealed values: a record stored with a checksum that binds it to its key.
//
// Stored layout (integers little-endian):
//   [payload][magic "MSL1" 4][crc32c(u32 key size, key, payload) 4]
// The seal is a suffix, so the payload keeps the alignment LMDB gives the
// value. Files whose readers may not know seals are written without them
// (SealMode::kAccept).
//
// Why: storage blobs inside records carry their own checksum, but the
// FlatBuffer scalars around them (counts, heights, reference lists) and the
// key a record sits under did not; a damaged page could change them
// silently. The key is in the checksum because LMDB does not checksum keys:
// a record that turns up under another key fails to unseal.
//
// Thread-safety: pure functions.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

#include "mocapdb/status.h"

namespace mocapdb::storage {

inline constexpr size_t kSealSize = 8;

// How a table's values are sealed (a property of the Table handle, not of
// the file: the caller chooses it from its own format record).
enum class SealMode : uint8_t {
  kNone = 0,     // values are stored and returned as given
  kAccept = 1,   // files of builds before seals: puts store values as given
                 // (what those builds read); reads check a seal when there
                 // is one and take values without one as they are
  kRequire = 2,  // puts seal; reads refuse a value without a valid seal
};

// Writes payload + seal into dst. REQUIRES: dst holds payload.size() +
// kSealSize bytes; dst may equal payload.data() (the payload is not moved).
void write_sealed(std::string_view key, std::string_view payload, char* dst);

struct Unsealed {
  std::string_view payload;
  bool sealed = false;  // false: a value without a seal taken as it is (kAccept)
};

// The payload of a stored value. Corruption (naming table and key) when a
// seal is present but does not match key and payload, or when mode is
// kRequire and the value has no seal. mode kNone returns the value as it is.
// A value written without a seal whose last 8 bytes happen to look like one
// (magic and all, about 2^-32 per value) is refused: it reads as damaged.
Result<Unsealed> unseal(std::string_view key, std::string_view stored, SealMode mode,
                        std::string_view table_name);

}  // namespace mocapdb::storage
