// The embedding record decoders: decode_embedding_into (the load path's,
// with reused buffers) must give decode_embedding's record for every value,
// at every alignment LMDB may hand out, and fail on the same damage. The
// clip record's joint map.
#include <doctest/doctest.h>

#include <algorithm>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "engine/db/records.h"

using namespace mocapdb;

namespace {

db::FramesRec random_record(std::mt19937_64& rng, std::uint32_t frames, std::uint32_t dims) {
  std::normal_distribution<float> value(0.0f, 3.0f);
  db::FramesRec f;
  f.frames = frames;
  f.dims = dims;
  f.model_version = 3;
  f.residual_mean = 0.75f;
  f.residual_max = 2.5f;
  f.values.resize(std::size_t{frames} * dims);
  for (float& v : f.values) v = value(rng);
  return f;
}

// `bytes` placed at `offset` bytes past an 8-byte boundary.
struct Placed {
  std::vector<std::uint64_t> storage;
  std::string_view view;
  Placed(const std::string& bytes, std::size_t offset) : storage((bytes.size() + offset + 7) / 8 + 1) {
    char* at = reinterpret_cast<char*>(storage.data()) + offset;
    std::memcpy(at, bytes.data(), bytes.size());
    view = std::string_view(at, bytes.size());
  }
};

}  // namespace

TEST_CASE("decode_embedding_into equals decode_embedding at every alignment, reusing its buffers") {
  std::mt19937_64 rng(11);
  db::FramesRec out;
  std::vector<std::uint64_t> scratch;
  std::size_t largest = 0;
  for (std::uint32_t frames : {1u, 50u, 3u, 200u, 7u}) {
    const db::FramesRec given = random_record(rng, frames, 12);
    const std::string bytes = db::encode_embedding(given);
    largest = std::max(largest, given.values.size());
    for (std::size_t offset = 0; offset < 8; ++offset) {
      const Placed placed(bytes, offset);
      auto plain = db::decode_embedding(placed.view, "embeddings/1");
      REQUIRE(plain.ok());
      REQUIRE(db::decode_embedding_into(placed.view, "embeddings/1", out, scratch).ok());
      CHECK(out.frames == plain->frames);
      CHECK(out.dims == plain->dims);
      CHECK(out.model_version == given.model_version);
      CHECK(out.residual_mean == given.residual_mean);
      CHECK(out.residual_max == given.residual_max);
      CHECK(out.values == plain->values);
      CHECK(out.values == given.values);
      CHECK(out.values.capacity() >= largest);  // kept from the largest record so far
    }
  }
  // Damage in the values blob: both decoders refuse it, naming the record,
  // and the reused record holds no stale values.
  const std::string bytes = db::encode_embedding(random_record(rng, 40, 12));
  std::string damaged = bytes;
  damaged[damaged.size() / 2] = static_cast<char>(damaged[damaged.size() / 2] ^ 0x5a);
  for (std::size_t offset : {0u, 3u}) {
    const Placed placed(damaged, offset);
    auto plain = db::decode_embedding(placed.view, "embeddings/9");
    const Status into = db::decode_embedding_into(placed.view, "embeddings/9", out, scratch);
    CHECK_FALSE(plain.ok());
    CHECK_FALSE(into.ok());
    CHECK(into.message().find("embeddings/9") != std::string::npos);
    CHECK(out.values.empty());
  }
  // Bytes that fail the FlatBuffers verification (truncated) and a record
  // of 0 dims, each after a good decode: refused, no stale values.
  for (const std::string& bad : {bytes.substr(0, bytes.size() / 3),
                                 db::encode_embedding(db::FramesRec{5, 0, 0, 3, 0, 0, {}})}) {
    REQUIRE(db::decode_embedding_into(db::encode_embedding(random_record(rng, 30, 12)), "embeddings/2", out, scratch).ok());
    const Placed placed(bad, 1);
    const Status refused = db::decode_embedding_into(placed.view, "embeddings/2", out, scratch);
    CHECK(refused.IsCorruption());
    CHECK(out.values.empty());
    CHECK_FALSE(db::decode_embedding(placed.view, "embeddings/2").ok());
  }
  // A blob that decodes to another count than frames x dims (found by the
  // records fuzz target): refused, and no values left behind either.
  REQUIRE(db::decode_embedding_into(db::encode_embedding(random_record(rng, 30, 12)), "embeddings/3", out, scratch).ok());
  db::FramesRec short_values = random_record(rng, 10, 12);
  short_values.values.resize(100);
  const Status mismatch = db::decode_embedding_into(db::encode_embedding(short_values), "embeddings/4", out, scratch);
  CHECK(mismatch.IsCorruption());
  CHECK(mismatch.message().find("frames x dims") != std::string::npos);
  CHECK(out.values.empty());
  CHECK(db::decode_embedding(db::encode_embedding(short_values), "embeddings/4").status().IsCorruption());
}

TEST_CASE("clip records: the joint map round-trips, is absent when empty, and a wrong length or joint is Corruption") {
  ClipInfo c;
  c.id = 7;
  c.name = "walk";
  c.joints = 20;
  c.convention = "user";
  for (std::uint32_t j = 0; j < 16; ++j) c.joint_map.push_back(19 - j);
  auto back = db::decode_clip(db::encode_clip(c, 0), "clips/7");
  REQUIRE(back.ok());
  CHECK(back->joint_map == c.joint_map);
  ClipInfo old = c;
  old.joint_map.clear();
  const std::string without = db::encode_clip(old, 0);
  CHECK(without.size() < db::encode_clip(c, 0).size());  // no empty vector written
  auto old_back = db::decode_clip(without, "clips/7");
  REQUIRE(old_back.ok());
  CHECK(old_back->joint_map.empty());
  ClipInfo short_map = c;
  short_map.joint_map.pop_back();
  auto s = db::decode_clip(db::encode_clip(short_map, 0), "clips/7");
  REQUIRE_FALSE(s.ok());
  CHECK(s.status().code() == Status::Code::kCorruption);
  CHECK(s.status().ToString().find("clips/7: joint map has 15 entries") != std::string::npos);
  ClipInfo out_of_range = c;
  out_of_range.joint_map[4] = 20;
  auto r = db::decode_clip(db::encode_clip(out_of_range, 0), "clips/7");
  REQUIRE_FALSE(r.ok());
  CHECK(r.status().ToString().find("names joint 20 of 20") != std::string::npos);
}
