// verified_root: FlatBuffers read from disk are verified before use.
// TestRecord is written by hand the way flatc would generate it for
//   table TestRecord { id:ulong; name:string; values:[float]; child:TestRecord; }
#include <doctest/doctest.h>

#include <flatbuffers/flatbuffers.h>

#include <random>
#include <string>
#include <vector>

#include "storage/flatbuf.h"

using namespace mocapdb::storage;
using mocapdb::Status;

namespace {

struct TestRecord : private flatbuffers::Table {
  enum : flatbuffers::voffset_t { VT_ID = 4, VT_NAME = 6, VT_VALUES = 8, VT_CHILD = 10 };
  uint64_t id() const { return GetField<uint64_t>(VT_ID, 0); }
  const flatbuffers::String* name() const { return GetPointer<const flatbuffers::String*>(VT_NAME); }
  const flatbuffers::Vector<float>* values() const {
    return GetPointer<const flatbuffers::Vector<float>*>(VT_VALUES);
  }
  const TestRecord* child() const { return GetPointer<const TestRecord*>(VT_CHILD); }
  bool Verify(flatbuffers::Verifier& v) const {
    return VerifyTableStart(v) && VerifyField<uint64_t>(v, VT_ID, 8) && VerifyOffset(v, VT_NAME) &&
           v.VerifyString(name()) && VerifyOffset(v, VT_VALUES) && v.VerifyVector(values()) &&
           VerifyOffset(v, VT_CHILD) && v.VerifyTable(child()) && v.EndTable();
  }
};

flatbuffers::Offset<TestRecord> add_record(flatbuffers::FlatBufferBuilder& fbb, uint64_t id,
                                           const std::string& name, const std::vector<float>& values,
                                           flatbuffers::Offset<TestRecord> child) {
  auto n = fbb.CreateString(name);
  auto v = fbb.CreateVector(values);
  auto start = fbb.StartTable();
  fbb.AddElement<uint64_t>(TestRecord::VT_ID, id, 0);
  fbb.AddOffset(TestRecord::VT_NAME, n);
  fbb.AddOffset(TestRecord::VT_VALUES, v);
  if (!child.IsNull()) fbb.AddOffset(TestRecord::VT_CHILD, child);
  return flatbuffers::Offset<TestRecord>(fbb.EndTable(start));
}

std::string build(int depth) {
  flatbuffers::FlatBufferBuilder fbb;
  flatbuffers::Offset<TestRecord> child;
  for (int i = depth; i >= 1; --i) child = add_record(fbb, static_cast<uint64_t>(i), "walk", {1.0f, 2.5f, -3.0f}, child);
  fbb.Finish(child);
  return std::string(reinterpret_cast<const char*>(fbb.GetBufferPointer()), fbb.GetSize());
}

}  // namespace

TEST_CASE("a valid FlatBuffer verifies and reads, aligned or not") {
  std::string bytes = build(1);
  // A buffer at an odd address, as LMDB may hand out.
  std::string shifted = "x" + bytes;
  for (std::string_view view : {std::string_view(bytes), std::string_view(shifted).substr(1)}) {
    auto r = verified_root<TestRecord>(view, "clips/1");
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    CHECK((*r)->id() == 1);
    CHECK((*r)->name()->str() == "walk");
    REQUIRE((*r)->values()->size() == 3);
    CHECK((*r)->values()->Get(1) == 2.5f);
    CHECK(reinterpret_cast<uintptr_t>((*r)->values()->data()) % alignof(float) == 0);
  }
  CHECK(verified_root<TestRecord>(std::string_view(shifted).substr(1), "c")->copied());
}

TEST_CASE("truncated or garbage FlatBuffers are Corruption naming the context") {
  std::string bytes = build(1);
  int refused = 0, tried = 0;
  for (size_t n = 0; n < bytes.size(); ++n, ++tried) {
    std::string_view prefix = std::string_view(bytes).substr(0, n);
    auto r = verified_root<TestRecord>(prefix, "clips/42");
    if (r.ok()) {
      // Only trailing padding may be cut: everything read lies in the prefix.
      const char* end = prefix.data() + prefix.size();
      CHECK(reinterpret_cast<const char*>((*r)->values()->data() + 3) <= end);
      continue;
    }
    ++refused;
    CHECK(r.status().IsCorruption());
    CHECK(r.status().message().find("clips/42") != std::string::npos);
  }
  CHECK(refused >= tried - 4);
  std::mt19937 rng(23);
  int rejected = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    std::string junk(8 + rng() % 120, '\0');
    for (char& c : junk) c = static_cast<char>(rng());
    auto r = verified_root<TestRecord>(junk, "junk");
    if (!r.ok()) {
      CHECK(r.status().IsCorruption());
      ++rejected;
    } else if ((*r)->name() != nullptr) {
      CHECK((*r)->name()->size() < junk.size());  // anything accepted stays inside the buffer
    }
  }
  CHECK(rejected > 2900);
}

TEST_CASE("flipping bytes either fails verification or stays in bounds") {
  std::string bytes = build(3);
  for (size_t pos = 0; pos < bytes.size(); ++pos) {
    std::string bad = bytes;
    bad[pos] = static_cast<char>(bad[pos] ^ 0x80);
    auto r = verified_root<TestRecord>(bad, "flip");
    if (r.ok()) {
      for (const TestRecord* t = r->get(); t != nullptr; t = t->child()) {
        if (t->name()) CHECK(t->name()->size() <= bad.size());
        if (t->values()) CHECK(t->values()->size() * sizeof(float) <= bad.size());
      }
    } else {
      CHECK(r.status().IsCorruption());
    }
  }
}

TEST_CASE("nesting deeper than the limit is refused") {
  std::string deep = build(40);
  CHECK(verified_root<TestRecord>(deep, "deep", nullptr, VerifyLimits{64, 1000}).ok());
  auto r = verified_root<TestRecord>(deep, "deep", nullptr, VerifyLimits{16, 1000});
  CHECK(r.status().IsCorruption());
  CHECK(verified_root<TestRecord>(deep, "deep", nullptr, VerifyLimits{64, 10}).status().IsCorruption());
}

TEST_CASE("a file identifier, when asked for, must match") {
  flatbuffers::FlatBufferBuilder fbb;
  fbb.Finish(add_record(fbb, 9, "id", {}, {}), "MCLP");
  std::string bytes(reinterpret_cast<const char*>(fbb.GetBufferPointer()), fbb.GetSize());
  CHECK(verified_root<TestRecord>(bytes, "c", "MCLP").ok());
  CHECK(verified_root<TestRecord>(bytes, "c", "XXXX").status().IsCorruption());
}
