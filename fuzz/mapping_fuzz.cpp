// libFuzzer target: the JSON joint-mapping reader (engine/skeleton,
// parse_mapping_json) on arbitrary bytes: a mapping or InvalidArgument, no
// exception, crash or unbounded allocation. Seeds: corpus/mapping/.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "engine/skeleton/canonical.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string_view text(reinterpret_cast<const char*>(data), size);
  auto m = mocapdb::skeleton::parse_mapping_json(text, "fuzz.json");
  if (m.ok()) {
    for (const auto& name : m->source_names)
      if (name.empty()) __builtin_trap();
  } else if (m.status().code() != mocapdb::Status::Code::kInvalidArgument) {
    __builtin_trap();
  }
  return 0;
}
