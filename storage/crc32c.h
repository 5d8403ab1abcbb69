// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), software
// slicing-by-8. Used for the checksum of bulk blobs.
//
// Thread-safety: pure function (tables are constexpr).
#pragma once

#include <cstddef>
#include <cstdint>

namespace mocapdb::storage {

// Returns the CRC-32C of data[0, n). Chainable:
// crc32c(b, nb, crc32c(a, na)) == crc32c of a followed by b.
// crc32c("123456789", 9) == 0xE3069283.
uint32_t crc32c(const void* data, size_t n, uint32_t seed = 0);

}  // namespace mocapdb::storage
