// libFuzzer target: the key codecs (storage/keys.h: big-endian u64/u32 keys
// of the clips, motion, models, refdist, far/near tables; describe_key for
// error messages), the tag key layout "key=value" of the tags table, and
// sealed values (storage/seal.h: the input split into key and stored value
// by its first byte). Decoding must accept exactly the right widths and
// round-trip, a value unseals only to the payload that seals to it; nothing
// may crash on any bytes. Seeds: corpus/keys/.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "engine/db/tag_rules.h"
#include "storage/keys.h"
#include "storage/seal.h"

using namespace mocapdb;

namespace {
void require(bool ok) {
  if (!ok) __builtin_trap();
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string_view key(reinterpret_cast<const char*>(data), size);
  auto u64 = storage::decode_u64(key);
  require(u64.ok() == (size == 8));
  if (u64.ok()) require(storage::encode_u64(*u64) == key && storage::load_u64_be(key) == *u64);
  auto u32 = storage::decode_u32(key);
  require(u32.ok() == (size == 4));
  if (u32.ok()) require(storage::encode_u32(*u32) == key && storage::load_u32_be(key) == *u32);
  // Error text stays short whatever the key.
  require(storage::describe_key(key).size() <= 2 + 2 * 32 + 3);
  // Big-endian order equals numeric order (LMDB's memcmp order).
  if (size == 16) {
    auto a = *storage::decode_u64(key.substr(0, 8)), b = *storage::decode_u64(key.substr(8));
    require((a < b) == (key.substr(0, 8) < key.substr(8)));
  }
  // A tags-table key, as verify and dump split it.
  auto tag = db::parse_tag(key);
  if (tag.ok()) {
    require(!tag->first.empty());
    auto again = db::parse_tag(tag->first + "=" + tag->second);
    require(again.ok() && *again == *tag);
  }
  // Sealed values: first byte = key length, then key, then the stored value.
  if (size > 0) {
    const std::size_t key_len = std::min<std::size_t>(data[0], size - 1);
    const std::string_view seal_key = key.substr(1, key_len), stored = key.substr(1 + key_len);
    require(storage::unseal(seal_key, stored, storage::SealMode::kNone, "t")->payload == stored);
    auto accept = storage::unseal(seal_key, stored, storage::SealMode::kAccept, "t");
    auto strict = storage::unseal(seal_key, stored, storage::SealMode::kRequire, "t");
    if (strict.ok()) require(strict->sealed && accept.ok() && accept->payload == strict->payload);
    if (accept.ok()) {
      require(accept->payload.data() == stored.data());
      if (accept->sealed) {
        std::string again(accept->payload.size() + storage::kSealSize, '\0');
        storage::write_sealed(seal_key, accept->payload, again.data());
        require(again == stored);
      } else {
        require(accept->payload == stored && !strict.ok());
      }
    } else {
      require(!strict.ok() && strict.status().IsCorruption() && accept.status().IsCorruption());
    }
    // Whatever the bytes, sealing them gives a value that unseals to them.
    std::string sealed(stored.size() + storage::kSealSize, '\0');
    storage::write_sealed(seal_key, stored, sealed.data());
    auto back = storage::unseal(seal_key, sealed, storage::SealMode::kRequire, "t");
    require(back.ok() && back->payload == stored);
  }
  return 0;
}
