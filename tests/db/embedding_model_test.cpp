// EmbeddingModel's idle trimming: embed() drops a clip's idle ends, the
// setting survives encode/decode, and a record without it (an older
// database) embeds every frame.
#include <doctest/doctest.h>

#include <random>
#include <vector>

#include "engine/db/embedding_model.h"

using namespace mocapdb;
using features::kFeatureDim;
using features::kVelocityOffset;

namespace {

// n random raw rows (poses and velocities both vary).
std::vector<float> training_rows(std::size_t n) {
  std::mt19937 rng(11);
  std::normal_distribution<float> noise(0, 1);
  std::vector<float> rows(n * kFeatureDim);
  for (auto& v : rows) v = noise(rng);
  return rows;
}

// 15 still frames, 30 moving frames, 15 still frames.
std::vector<float> clip_with_idle_ends() {
  std::mt19937 rng(5);
  std::normal_distribution<float> noise(0, 1);
  std::vector<float> rows(60 * kFeatureDim);
  for (std::size_t t = 0; t < 60; ++t) {
    const bool moving = t >= 15 && t < 45;
    for (int i = 0; i < kFeatureDim; ++i)
      rows[t * kFeatureDim + i] = i >= kVelocityOffset && !moving ? 0.01f * noise(rng) : noise(rng);
  }
  return rows;
}

std::shared_ptr<const db::EmbeddingModel> pca_model(float trim) {
  db::EmbeddingModel::TrainSpec spec;
  spec.method = db::EmbedMethod::kPca;
  spec.dims = 6;
  spec.trim.threshold = trim;
  auto m = db::EmbeddingModel::train(training_rows(400), 400, spec, 1);
  REQUIRE(m.ok());
  return *m;
}

}  // namespace

TEST_CASE("EmbeddingModel: idle trimming embeds only the active frames, as persisted") {
  const auto clip = clip_with_idle_ends();
  const auto plain = pca_model(0);
  const auto trimmed = pca_model(0.5f);
  auto full = plain->embed(clip.data(), 60);
  auto cut = trimmed->embed(clip.data(), 60);
  REQUIRE(full.ok());
  REQUIRE(cut.ok());
  CHECK(full->frames == 60);
  const features::FrameRange r = trimmed->active_range(clip.data(), 60);
  CHECK(r.begin == 12);  // 15 - the 0.3 s margin at 10 fps
  CHECK(r.end == 48);
  REQUIRE(cut->frames == r.size());
  // Same training rows, same reduction: the trimmed embedding is the plain
  // embedding of the active frames.
  for (std::uint32_t t = 0; t < cut->frames; ++t)
    for (std::uint32_t d = 0; d < cut->dims; ++d)
      CHECK(cut->values[t * cut->dims + d] == full->values[(t + r.begin) * full->dims + d]);

  auto decoded = db::EmbeddingModel::decode(trimmed->encode(), "model", 1);
  REQUIRE(decoded.ok());
  CHECK((*decoded)->spec().trim.threshold == 0.5f);
  CHECK((*decoded)->spec().trim.margin_seconds == 0.3);
  CHECK((*decoded)->spec().trim.min_frames == 8);
  auto again = (*decoded)->embed(clip.data(), 60);
  REQUIRE(again.ok());
  CHECK(again->frames == cut->frames);
  CHECK(again->values == cut->values);
}

TEST_CASE("EmbeddingModel: a record without idle-trim fields (older database) embeds every frame") {
  // A trim-off model writes none of the fields, like every record before them.
  auto decoded = db::EmbeddingModel::decode(pca_model(0)->encode(), "model", 1);
  REQUIRE(decoded.ok());
  CHECK((*decoded)->spec().trim.threshold == 0);
  const auto clip = clip_with_idle_ends();
  auto e = (*decoded)->embed(clip.data(), 60);
  REQUIRE(e.ok());
  CHECK(e->frames == 60);
}
