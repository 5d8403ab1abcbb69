// Verified FlatBuffer access: every record read from disk goes through
// verified_root() before any field is touched (STYLE.md rule 9).
//
// LMDB values are only 2-byte aligned, while FlatBuffers reads scalars and
// vectors in place and assumes 8-byte alignment of the buffer; a misaligned
// buffer is therefore copied once into aligned memory owned by the result.
//
// Thread-safety: pure functions; a Verified<T> is a plain value.
#pragma once

#include <flatbuffers/flatbuffers.h>

#include <cstdint>
#include <cstring>
#include <memory>
#include <string>
#include <string_view>

#include "mocapdb/status.h"

namespace mocapdb::storage {

struct VerifyLimits {
  uint32_t max_depth = 32;          // nesting of tables/vectors
  uint32_t max_tables = 1u << 20;   // tables visited while verifying
};

// A verified root table. Points into the bytes given to verified_root (valid
// while they are: an LMDB view lives until its transaction ends) or into an
// aligned copy this object owns (then valid while this object lives).
template <class T>
class Verified {
 public:
  const T* get() const { return root_; }
  const T* operator->() const { return root_; }
  const T& operator*() const { return *root_; }
  bool copied() const { return copy_ != nullptr; }

 private:
  template <class U>
  friend Result<Verified<U>> verified_root(std::string_view, std::string_view, const char*,
                                           const VerifyLimits&);
  const T* root_ = nullptr;
  std::unique_ptr<uint64_t[]> copy_;
};

// Verifies `bytes` as a FlatBuffer whose root is T (optionally with the
// 4-character file identifier) and returns its root. Corruption naming
// `context` when the buffer is too short, too large, or fails verification.
template <class T>
Result<Verified<T>> verified_root(std::string_view bytes, std::string_view context,
                                  const char* identifier = nullptr, const VerifyLimits& limits = {}) {
  auto fail = [&](const char* problem) {
    return Status::Corruption(std::string(context) + ": FlatBuffer " + problem);
  };
  if (bytes.size() < sizeof(flatbuffers::uoffset_t) * 2) return fail("is too short");
  if (bytes.size() >= FLATBUFFERS_MAX_BUFFER_SIZE) return fail("is too large");
  Verified<T> out;
  const auto* data = reinterpret_cast<const uint8_t*>(bytes.data());
  if (reinterpret_cast<uintptr_t>(data) % alignof(uint64_t) != 0) {
    out.copy_.reset(new uint64_t[(bytes.size() + 7) / 8]);
    std::memcpy(out.copy_.get(), bytes.data(), bytes.size());
    data = reinterpret_cast<const uint8_t*>(out.copy_.get());
  }
  flatbuffers::Verifier verifier(data, bytes.size(), limits.max_depth, limits.max_tables);
  if (!verifier.VerifyBuffer<T>(identifier)) return fail("failed verification");
  out.root_ = flatbuffers::GetRoot<T>(data);
  return out;
}

}  // namespace mocapdb::storage
