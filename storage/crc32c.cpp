#include "storage/crc32c.h"

#include <array>
#include <cstring>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <nmmintrin.h>
#define MOCAPDB_CRC32C_X86 1
#endif

namespace mocapdb::storage {

namespace {

constexpr uint32_t kPolynomial = 0x82F63B78u;

using Tables = std::array<std::array<uint32_t, 256>, 8>;

constexpr Tables make_tables() {
  Tables t{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ kPolynomial : c >> 1;
    t[0][i] = c;
  }
  for (uint32_t i = 0; i < 256; ++i) {
    for (int s = 1; s < 8; ++s) t[s][i] = (t[s - 1][i] >> 8) ^ t[0][t[s - 1][i] & 0xff];
  }
  return t;
}

constexpr Tables kTables = make_tables();

inline uint32_t load_le32(const unsigned char* p) {
  return uint32_t{p[0]} | uint32_t{p[1]} << 8 | uint32_t{p[2]} << 16 | uint32_t{p[3]} << 24;
}

// Both paths take and return the pre-inverted register (~seed in, ~crc out).
uint32_t portable_update(const unsigned char* p, size_t n, uint32_t crc) {
  // Slicing-by-8: eight table look-ups per 8 input bytes.
  while (n >= 8) {
    uint32_t lo = load_le32(p) ^ crc;
    uint32_t hi = load_le32(p + 4);
    crc = kTables[7][lo & 0xff] ^ kTables[6][(lo >> 8) & 0xff] ^ kTables[5][(lo >> 16) & 0xff] ^
          kTables[4][lo >> 24] ^ kTables[3][hi & 0xff] ^ kTables[2][(hi >> 8) & 0xff] ^
          kTables[1][(hi >> 16) & 0xff] ^ kTables[0][hi >> 24];
    p += 8;
    n -= 8;
  }
  while (n-- > 0) crc = (crc >> 8) ^ kTables[0][(crc ^ *p++) & 0xff];
  return crc;
}

#ifdef MOCAPDB_CRC32C_X86
// Compiled for SSE4.2 whatever the build's -march; only called after the
// CPU check below.
__attribute__((target("sse4.2"))) uint32_t hardware_update(const unsigned char* p, size_t n, uint32_t crc) {
  uint64_t c = crc;
  while (n >= 8) {
    uint64_t v;
    std::memcpy(&v, p, 8);  // unaligned, little-endian as the polynomial expects
    c = _mm_crc32_u64(c, v);
    p += 8;
    n -= 8;
  }
  uint32_t c32 = static_cast<uint32_t>(c);
  while (n-- > 0) c32 = _mm_crc32_u8(c32, *p++);
  return c32;
}

// The CRC32 instruction has a latency of 3 cycles and a throughput of 1 per
// cycle: one dependency chain runs at a third of the rate. Three lanes of a
// chunk go through three independent registers, and their results are
// combined with the linear map "append `kLane` zero bytes" (Z below):
// U(c, A B C) = Z(Z(U(c, A)) ^ U(0, B)) ^ U(0, C), where U is the register
// update over a byte string and U(c, D) = Z_|D|(c) ^ U(0, D).
// Two lane sizes: long for large records (fewer combines), short so that
// the 1-3 KB records a load reads most of also run in three chains.
constexpr size_t kLongLane = 4096, kShortLane = 256;

// Z_len as four byte-indexed tables: Z(c) = XOR over c's bytes of their
// image (Z is linear over GF(2)).
struct ZeroShift {
  std::array<std::array<uint32_t, 256>, 4> t{};
  uint32_t operator()(uint32_t c) const {
    return t[0][c & 0xff] ^ t[1][(c >> 8) & 0xff] ^ t[2][(c >> 16) & 0xff] ^ t[3][c >> 24];
  }
};

ZeroShift make_zero_shift(size_t len) {
  const std::array<unsigned char, kLongLane> zeros{};
  uint32_t basis[32];
  for (int i = 0; i < 32; ++i) basis[i] = portable_update(zeros.data(), len, uint32_t{1} << i);
  ZeroShift z;
  for (int k = 0; k < 4; ++k)
    for (uint32_t b = 0; b < 256; ++b) {
      uint32_t v = 0;
      for (int j = 0; j < 8; ++j)
        if ((b >> j) & 1) v ^= basis[8 * k + j];
      z.t[k][b] = v;
    }
  return z;
}

struct LaneShifts {
  ZeroShift long_lane = make_zero_shift(kLongLane), short_lane = make_zero_shift(kShortLane);
};

const LaneShifts& lane_shifts() {
  static const LaneShifts shifts;
  return shifts;
}

template <size_t kLane>
__attribute__((target("sse4.2"))) inline uint32_t three_lanes(const unsigned char* p, uint32_t crc,
                                                               const ZeroShift& shift) {
  uint64_t a = crc, b = 0, c = 0;
  for (size_t i = 0; i < kLane; i += 8) {
    uint64_t va, vb, vc;
    std::memcpy(&va, p + i, 8);
    std::memcpy(&vb, p + kLane + i, 8);
    std::memcpy(&vc, p + 2 * kLane + i, 8);
    a = _mm_crc32_u64(a, va);
    b = _mm_crc32_u64(b, vb);
    c = _mm_crc32_u64(c, vc);
  }
  return shift(shift(static_cast<uint32_t>(a)) ^ static_cast<uint32_t>(b)) ^ static_cast<uint32_t>(c);
}

__attribute__((target("sse4.2"))) uint32_t hardware_update_lanes(const unsigned char* p, size_t n, uint32_t crc) {
  if (n >= 3 * kShortLane) {
    const LaneShifts& shifts = lane_shifts();
    for (; n >= 3 * kLongLane; p += 3 * kLongLane, n -= 3 * kLongLane)
      crc = three_lanes<kLongLane>(p, crc, shifts.long_lane);
    for (; n >= 3 * kShortLane; p += 3 * kShortLane, n -= 3 * kShortLane)
      crc = three_lanes<kShortLane>(p, crc, shifts.short_lane);
  }
  return hardware_update(p, n, crc);
}
#endif

using UpdateFn = uint32_t (*)(const unsigned char*, size_t, uint32_t);

UpdateFn choose_update() {
#ifdef MOCAPDB_CRC32C_X86
  __builtin_cpu_init();  // safe even if called before the runtime's own constructor
  if (__builtin_cpu_supports("sse4.2")) return hardware_update_lanes;
#endif
  return portable_update;
}

UpdateFn update_fn() {
  static const UpdateFn fn = choose_update();
  return fn;
}

}  // namespace

uint32_t crc32c(const void* data, size_t n, uint32_t seed) {
  return ~update_fn()(static_cast<const unsigned char*>(data), n, ~seed);
}

uint32_t crc32c_portable(const void* data, size_t n, uint32_t seed) {
  return ~portable_update(static_cast<const unsigned char*>(data), n, ~seed);
}

bool crc32c_uses_hardware() { return update_fn() != portable_update; }

}  // namespace mocapdb::storage
