#include "storage/blob.h"

#include <zstd.h>

#include <algorithm>
#include <cstring>
#include <memory>

#include "storage/crc32c.h"

namespace mocapdb::storage {

namespace {

constexpr char kMagic[4] = {'M', 'B', 'L', 'B'};
// Below this, compression rarely pays for the frame header.
constexpr size_t kMinCompressSize = 64;
// Refuse frames that ask for windows beyond 128 MiB (bounded decoder memory).
constexpr int kMaxWindowLog = 27;
constexpr uint64_t kZstdMaxBlock = 128 << 10;

struct CCtxDeleter { void operator()(ZSTD_CCtx* c) const { ZSTD_freeCCtx(c); } };
struct DCtxDeleter { void operator()(ZSTD_DCtx* d) const { ZSTD_freeDCtx(d); } };

ZSTD_CCtx* thread_cctx() {
  thread_local std::unique_ptr<ZSTD_CCtx, CCtxDeleter> ctx(ZSTD_createCCtx());
  return ctx.get();
}

ZSTD_DCtx* thread_dctx() {
  thread_local std::unique_ptr<ZSTD_DCtx, DCtxDeleter> ctx = [] {
    std::unique_ptr<ZSTD_DCtx, DCtxDeleter> d(ZSTD_createDCtx());
    if (d) ZSTD_DCtx_setParameter(d.get(), ZSTD_d_windowLogMax, kMaxWindowLog);
    return d;
  }();
  return ctx.get();
}

void put_le(char* dst, uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) dst[i] = static_cast<char>((v >> (8 * i)) & 0xff);
}

uint64_t get_le(const char* src, int bytes) {
  uint64_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(src[i]);
  return v;
}

void write_header(std::string& out, BlobCodec codec, uint64_t raw_size, uint32_t crc) {
  std::memcpy(out.data(), kMagic, 4);
  out[4] = static_cast<char>(codec);
  put_le(out.data() + 5, raw_size, 8);
  put_le(out.data() + 13, crc, 4);
}

std::string encode_raw(std::span<const std::byte> raw, uint32_t crc) {
  std::string out(kBlobHeaderSize + raw.size(), '\0');
  write_header(out, BlobCodec::kRaw, raw.size(), crc);
  if (!raw.empty()) std::memcpy(out.data() + kBlobHeaderSize, raw.data(), raw.size());
  return out;
}

Status corrupt(std::string_view context, const std::string& problem) {
  std::string msg(context);
  msg += ": blob ";
  msg += problem;
  return Status::Corruption(std::move(msg));
}

// Checks the zstd frame against the header before anything is allocated.
Status check_zstd_frame(std::string_view payload, uint64_t raw_size, std::string_view context) {
  unsigned long long content = ZSTD_getFrameContentSize(payload.data(), payload.size());
  if (content == ZSTD_CONTENTSIZE_ERROR || content == ZSTD_CONTENTSIZE_UNKNOWN) {
    return corrupt(context, "has no valid zstd frame header");
  }
  if (content != raw_size) {
    return corrupt(context, "zstd frame holds " + std::to_string(content) + " bytes, header says " +
                                std::to_string(raw_size));
  }
  size_t frame = ZSTD_findFrameCompressedSize(payload.data(), payload.size());
  if (ZSTD_isError(frame) || frame != payload.size()) {
    return corrupt(context, "zstd frame is truncated or followed by extra bytes");
  }
  // Each zstd block yields at most 128 KiB and costs at least 4 bytes, so a
  // larger claim cannot be honest; refusing it bounds the allocation.
  if (raw_size / kZstdMaxBlock > payload.size() / 4 + 1) {
    return corrupt(context, "claims more bytes than its zstd frame can hold");
  }
  return Status::OK();
}

Status decode_zstd(std::string_view payload, std::span<std::byte> dst, std::string_view context) {
  ZSTD_DCtx* dctx = thread_dctx();
  if (dctx == nullptr) return Status::ResourceExhausted(std::string(context) + ": no memory for zstd");
  size_t n = ZSTD_decompressDCtx(dctx, dst.data(), dst.size(), payload.data(), payload.size());
  if (ZSTD_isError(n)) return corrupt(context, std::string("zstd error: ") + ZSTD_getErrorName(n));
  if (n != dst.size()) return corrupt(context, "decompressed to the wrong size");
  return Status::OK();
}

}  // namespace

static uint32_t blob_crc(std::span<const std::byte> raw, std::string_view bound_key) {
  return crc32c(raw.data(), raw.size(), crc32c(bound_key.data(), bound_key.size()));
}

std::string encode_blob(std::span<const std::byte> raw, int zstd_level, std::string_view bound_key) {
  uint32_t crc = blob_crc(raw, bound_key);
  ZSTD_CCtx* cctx = thread_cctx();
  if (raw.size() < kMinCompressSize || cctx == nullptr) return encode_raw(raw, crc);
  zstd_level = std::clamp(zstd_level, ZSTD_minCLevel(), ZSTD_maxCLevel());
  std::string out(kBlobHeaderSize + ZSTD_compressBound(raw.size()), '\0');
  size_t n = ZSTD_compressCCtx(cctx, out.data() + kBlobHeaderSize, out.size() - kBlobHeaderSize,
                               raw.data(), raw.size(), zstd_level);
  if (ZSTD_isError(n) || n >= raw.size()) return encode_raw(raw, crc);
  out.resize(kBlobHeaderSize + n);
  write_header(out, BlobCodec::kZstd, raw.size(), crc);
  return out;
}

Result<BlobHeader> read_blob_header(std::string_view stored, uint64_t max_raw,
                                    std::string_view context) {
  if (stored.size() < kBlobHeaderSize) {
    return corrupt(context, "is " + std::to_string(stored.size()) + " bytes, shorter than its header");
  }
  if (std::memcmp(stored.data(), kMagic, 4) != 0) return corrupt(context, "has a bad magic number");
  BlobHeader h;
  auto codec = static_cast<unsigned char>(stored[4]);
  if (codec > static_cast<unsigned char>(BlobCodec::kZstd)) {
    return corrupt(context, "has unknown codec " + std::to_string(codec));
  }
  h.codec = static_cast<BlobCodec>(codec);
  h.raw_size = get_le(stored.data() + 5, 8);
  h.crc = static_cast<uint32_t>(get_le(stored.data() + 13, 4));
  if (h.raw_size > max_raw) {
    return corrupt(context, "claims " + std::to_string(h.raw_size) + " bytes, more than the limit of " +
                                std::to_string(max_raw));
  }
  std::string_view payload = stored.substr(kBlobHeaderSize);
  if (h.codec == BlobCodec::kRaw && payload.size() != h.raw_size) {
    return corrupt(context, "payload is " + std::to_string(payload.size()) + " bytes, header says " +
                                std::to_string(h.raw_size));
  }
  if (h.codec == BlobCodec::kZstd) MOCAPDB_RETURN_IF_ERROR(check_zstd_frame(payload, h.raw_size, context));
  return h;
}

Status decode_blob_into(std::string_view stored, const BlobHeader& header,
                        std::span<std::byte> dst, std::string_view context, std::string_view bound_key) {
  if (dst.size() != header.raw_size) {
    return Status::InvalidArgument(std::string(context) + ": destination size differs from raw_size");
  }
  std::string_view payload = stored.substr(kBlobHeaderSize);
  if (header.codec == BlobCodec::kRaw) {
    if (payload.size() != dst.size()) return corrupt(context, "payload size changed");
    if (!dst.empty()) std::memcpy(dst.data(), payload.data(), dst.size());
  } else {
    MOCAPDB_RETURN_IF_ERROR(decode_zstd(payload, dst, context));
  }
  if (blob_crc(dst, bound_key) != header.crc) {
    return corrupt(context, bound_key.empty() ? "checksum mismatch" : "checksum mismatch (or stored under another key)");
  }
  return Status::OK();
}

Status decode_blob(std::string_view stored, uint64_t max_raw, std::vector<std::byte>& out,
                   std::string_view context, std::string_view bound_key) {
  out.clear();
  Result<BlobHeader> header = read_blob_header(stored, max_raw, context);
  if (!header.ok()) return header.status();
  out.resize(header->raw_size);
  Status s = decode_blob_into(stored, *header, out, context, bound_key);
  if (!s.ok()) out.clear();
  return s;
}

}  // namespace mocapdb::storage
