// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78). Used for the
// checksum of bulk blobs and the seal of every record. On x86-64 CPUs with
// SSE4.2 the CRC32 instruction computes it (chosen once, at the first call,
// so a portable build still uses it), in three independent chains for
// inputs of 768 bytes or more (in-cache throughput, this machine: 9 GB/s
// in one chain, 12 GB/s at 1.5 KB, 21 GB/s at 12 KB, 25 GB/s at 200 KB);
// elsewhere software slicing-by-8. All paths give the same values.
//
// Thread-safety: pure functions (the byte tables are constexpr; the choice
// and the lanes' shift tables are function-local statics).
#pragma once

#include <cstddef>
#include <cstdint>

namespace mocapdb::storage {

// Returns the CRC-32C of data[0, n). Chainable:
// crc32c(b, nb, crc32c(a, na)) == crc32c of a followed by b.
// crc32c("123456789", 9) == 0xE3069283.
uint32_t crc32c(const void* data, size_t n, uint32_t seed = 0);

// The software path alone (what crc32c uses without the instruction), and
// whether crc32c uses the instruction on this machine: for tests and benches.
uint32_t crc32c_portable(const void* data, size_t n, uint32_t seed = 0);
bool crc32c_uses_hardware();

}  // namespace mocapdb::storage
