// libFuzzer target: the key codecs (storage/keys.h: big-endian u64/u32 keys
// of the clips, motion, models, refdist, far/near tables; describe_key for
// error messages) and the tag key layout "key=value" of the tags table.
// Decoding must accept exactly the right widths and round-trip; nothing may
// crash on any bytes. Seeds: corpus/keys/.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "engine/db/tag_rules.h"
#include "storage/keys.h"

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
  return 0;
}
