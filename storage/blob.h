// Bulk blob codec: checksummed, optionally zstd-compressed byte arrays
// (motion channels, embeddings, distance rows).
//
// Stored layout (all integers little-endian; see storage/FORMAT.md):
//   [magic "MBLB" 4][codec 1][raw_size 8][crc32c(bound_key + raw) 4][payload]
//   codec 0 = payload is the raw bytes, codec 1 = payload is one zstd frame
//   (with its content size) that decompresses to exactly raw_size bytes.
//
// Decoding treats stored bytes as hostile: the raw size is checked against
// a caller-given bound before anything is allocated, the zstd frame must
// fill the payload exactly, and the checksum must match. Every failure is
// Corruption with the caller's context string in the message.
//
// Thread-safety: all functions may be called concurrently (zstd contexts
// are per thread).
#pragma once

#include <bit>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "mocapdb/status.h"

namespace mocapdb::storage {

inline constexpr size_t kBlobHeaderSize = 17;

enum class BlobCodec : uint8_t { kRaw = 0, kZstd = 1 };

struct BlobHeader {
  BlobCodec codec = BlobCodec::kRaw;
  uint64_t raw_size = 0;
  uint32_t crc = 0;
};

// Encodes `raw`. zstd_level is clamped to zstd's range; inputs that do not
// shrink (or are tiny) are stored with codec kRaw. A non-empty `bound_key`
// (usually the LMDB key the blob is stored under) is folded into the
// checksum, so a blob that turns up under another key -- LMDB does not
// checksum keys -- fails to decode; decoding must pass the same key.
std::string encode_blob(std::span<const std::byte> raw, int zstd_level = 3,
                        std::string_view bound_key = {});

// Parses and checks the header against the payload without decompressing:
// Corruption if too short, bad magic, unknown codec, raw_size > max_raw, or
// a payload that cannot hold raw_size bytes (so callers may allocate
// raw_size bytes after this succeeds).
Result<BlobHeader> read_blob_header(std::string_view stored, uint64_t max_raw,
                                    std::string_view context);

// Decodes into `dst`. REQUIRES: dst.size() == header.raw_size where header
// came from read_blob_header(stored, ...).
Status decode_blob_into(std::string_view stored, const BlobHeader& header,
                        std::span<std::byte> dst, std::string_view context,
                        std::string_view bound_key = {});

// Decodes into `out` (resized to raw_size; nothing allocated before the
// bound check). On error `out` is left empty.
Status decode_blob(std::string_view stored, uint64_t max_raw, std::vector<std::byte>& out,
                   std::string_view context, std::string_view bound_key = {});

// Typed arrays (float, double, integers) stored in host order; the build
// requires a little-endian host so files are portable between x86/ARM.
template <class T>
concept BlobElement = std::is_arithmetic_v<T> && !std::is_same_v<T, bool>;

template <BlobElement T>
std::string encode_array(std::span<const T> values, int zstd_level = 3, std::string_view bound_key = {}) {
  return encode_blob(std::as_bytes(values), zstd_level, bound_key);
}

// Decodes an array of at most max_count elements. Corruption if the raw size
// is not a multiple of sizeof(T) or exceeds the bound.
template <BlobElement T>
Status decode_array(std::string_view stored, uint64_t max_count, std::vector<T>& out,
                    std::string_view context, std::string_view bound_key = {}) {
  static_assert(std::endian::native == std::endian::little, "blob arrays assume a little-endian host");
  out.clear();
  if (max_count > UINT64_MAX / sizeof(T)) max_count = UINT64_MAX / sizeof(T);
  Result<BlobHeader> header = read_blob_header(stored, max_count * sizeof(T), context);
  if (!header.ok()) return header.status();
  if (header->raw_size % sizeof(T) != 0) {
    return Status::Corruption(std::string(context) + ": blob of " + std::to_string(header->raw_size) +
                              " bytes is not a whole number of " + std::to_string(sizeof(T)) +
                              "-byte elements");
  }
  out.resize(header->raw_size / sizeof(T));
  Status s = decode_blob_into(stored, *header, std::as_writable_bytes(std::span<T>(out)), context, bound_key);
  if (!s.ok()) out.clear();
  return s;
}

}  // namespace mocapdb::storage
