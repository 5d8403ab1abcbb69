// libFuzzer target: parse_bvh on arbitrary bytes must return a Motion or a
// Status, never crash, hang or allocate without bound; whatever parses is
// mapped onto the canonical skeleton (name tables, then the structural
// fallback), and a mapping it returns must pass check_mapping. Seeds: corpus/bvh/.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "engine/io/bvh_reader.h"
#include "engine/io/bvh_writer.h"
#include "engine/skeleton/joint_mapping.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  mocapdb::io::ReaderLimits limits;
  limits.max_values = 1 << 22;  // keep single inputs small for the fuzzer
  std::string_view text(reinterpret_cast<const char*>(data), size);
  auto motion = mocapdb::io::parse_bvh(text, "fuzz.bvh", limits);
  if (motion.ok()) {
    // Whatever parses must also write (and re-parse) without trouble.
    auto written = mocapdb::io::write_bvh(*motion);
    if (!written.ok()) __builtin_trap();
    if (!mocapdb::io::parse_bvh(*written, "fuzz-written.bvh", limits).ok()) __builtin_trap();
    auto mapping = mocapdb::skeleton::map_to_canonical(*motion, "fuzz.bvh");
    if (mapping.ok() ? !mocapdb::skeleton::check_mapping(*motion, *mapping, "fuzz.bvh").ok()
                     : mapping.status().code() != mocapdb::Status::Code::kInvalidArgument) {
      __builtin_trap();
    }
  }
  return 0;
}
