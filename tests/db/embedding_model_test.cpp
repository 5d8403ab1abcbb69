// EmbeddingModel: idle trimming (embed() drops a clip's idle ends, the
// setting survives encode/decode, a record without it embeds every frame)
// and the tag-supervised discriminant part; speed normalisation and yaw
// smoothing likewise.
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <iterator>
#include <random>
#include <string_view>
#include <vector>

#include "engine/db/embedding_model.h"
#include "engine/embed/lda.h"
#include "engine/features/features.h"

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

TEST_CASE("EmbeddingModel: speed normalisation embeds a clip as its rows with the clip's pose velocities scaled, as persisted") {
  // The same PCA trained on the same rows, with and without the flag: the
  // flag only changes what embed() does to a clip before the reduction.
  // With idle trimming on, the scale is the active range's (its idle ends
  // would pull the median down).
  db::EmbeddingModel::TrainSpec spec;
  spec.method = db::EmbedMethod::kPca;
  spec.dims = 6;
  spec.trim.threshold = 0.5f;
  auto plain = db::EmbeddingModel::train(training_rows(400), 400, spec, 1);
  spec.speed_normalize = true;
  auto scaled = db::EmbeddingModel::train(training_rows(400), 400, spec, 1);
  REQUIRE(plain.ok());
  REQUIRE(scaled.ok());
  const auto clip = clip_with_idle_ends();
  const features::FrameRange r = (*plain)->active_range(clip.data(), 60);
  REQUIRE(r.size() < 60);
  const float* active = clip.data() + std::size_t{r.begin} * kFeatureDim;
  const double scale = features::speed_scale(active, r.size());
  CHECK(scale != features::speed_scale(clip.data(), 60));
  // By hand: the active rows, scaled, through the same reduction untrimmed
  // (the training rows are the same, so are the statistics and the PCA).
  std::vector<float> by_hand(active, active + std::size_t{r.size()} * kFeatureDim);
  features::apply_speed_scale(by_hand.data(), r.size(), scale);
  spec.speed_normalize = false;
  spec.trim.threshold = 0;
  auto untrimmed = db::EmbeddingModel::train(training_rows(400), 400, spec, 1);
  REQUIRE(untrimmed.ok());
  auto want = (*untrimmed)->embed(by_hand.data(), r.size());
  auto got = (*scaled)->embed(clip.data(), 60);
  REQUIRE(want.ok());
  REQUIRE(got.ok());
  CHECK(got->frames == r.size());
  CHECK(got->values == want->values);
  auto unscaled = (*plain)->embed(clip.data(), 60);
  REQUIRE(unscaled.ok());
  CHECK(unscaled->values != got->values);
  // A clip twice as fast in its pose velocities embeds exactly alike.
  std::vector<float> fast = clip;
  for (std::size_t t = 0; t < 60; ++t)
    for (int i = kVelocityOffset + 3; i < kFeatureDim; ++i) fast[t * kFeatureDim + i] *= 2.f;
  auto got_fast = (*scaled)->embed(fast.data(), 60);
  REQUIRE(got_fast.ok());
  CHECK(got_fast->values == got->values);
  // Persisted; a record without the field (older, or flag off) is off.
  auto decoded = db::EmbeddingModel::decode((*scaled)->encode(), "model", 1);
  REQUIRE(decoded.ok());
  CHECK((*decoded)->spec().speed_normalize);
  auto again = (*decoded)->embed(clip.data(), 60);
  REQUIRE(again.ok());
  CHECK(again->values == got->values);
  auto old = db::EmbeddingModel::decode((*plain)->encode(), "model", 1);
  REQUIRE(old.ok());
  CHECK(!(*old)->spec().speed_normalize);
}

TEST_CASE("EmbeddingModel: yaw smoothing embeds a clip as its active rows with the yaw rate blended, as persisted") {
  db::EmbeddingModel::TrainSpec spec;
  spec.method = db::EmbedMethod::kPca;
  spec.dims = 6;
  spec.trim.threshold = 0.5f;
  spec.features.fps = 10;
  auto plain = db::EmbeddingModel::train(training_rows(400), 400, spec, 1);
  spec.yaw_smoothing_seconds = 0.5;  // 5 frames each side at 10 fps
  auto smoothed = db::EmbeddingModel::train(training_rows(400), 400, spec, 1);
  REQUIRE(plain.ok());
  REQUIRE(smoothed.ok());
  // The clip's yaw rate swings every frame: the blend changes it.
  auto clip = clip_with_idle_ends();
  for (std::size_t t = 0; t < 60; ++t) clip[t * kFeatureDim + kVelocityOffset + 1] += (t % 2 ? 0.8f : -0.8f);
  const features::FrameRange r = (*plain)->active_range(clip.data(), 60);
  REQUIRE(r.size() < 60);
  // By hand: the active rows, blended over the active range only, through
  // the same reduction untrimmed (same training rows: same statistics and PCA).
  std::vector<float> by_hand(clip.data() + std::size_t{r.begin} * kFeatureDim,
                             clip.data() + std::size_t{r.end} * kFeatureDim);
  features::blend_yaw_rate(by_hand.data(), r.size(), 5);
  spec.yaw_smoothing_seconds = 0;
  spec.trim.threshold = 0;
  auto untrimmed = db::EmbeddingModel::train(training_rows(400), 400, spec, 1);
  REQUIRE(untrimmed.ok());
  auto want = (*untrimmed)->embed(by_hand.data(), r.size());
  auto got = (*smoothed)->embed(clip.data(), 60);
  REQUIRE(want.ok());
  REQUIRE(got.ok());
  CHECK(got->values == want->values);
  auto unsmoothed = (*plain)->embed(clip.data(), 60);
  REQUIRE(unsmoothed.ok());
  CHECK(unsmoothed->values != got->values);
  // Persisted; a record without the field (older, or off) is off.
  auto decoded = db::EmbeddingModel::decode((*smoothed)->encode(), "model", 1);
  REQUIRE(decoded.ok());
  CHECK((*decoded)->spec().yaw_smoothing_seconds == 0.5);
  auto again = (*decoded)->embed(clip.data(), 60);
  REQUIRE(again.ok());
  CHECK(again->values == got->values);
  auto old = db::EmbeddingModel::decode((*plain)->encode(), "model", 1);
  REQUIRE(old.ok());
  CHECK((*old)->spec().yaw_smoothing_seconds == 0.0);
  // A stored value out of range (a damaged record): Corruption on decode.
  {
    db::EmbeddingModel::TrainSpec odd = spec;
    odd.yaw_smoothing_seconds = 0.4375;  // exact in binary, and no other double of the record
    auto m = db::EmbeddingModel::train(training_rows(400), 400, odd, 1);
    REQUIRE(m.ok());
    const std::string bytes = (*m)->encode();
    char pattern[sizeof(double)];
    std::memcpy(pattern, &odd.yaw_smoothing_seconds, sizeof pattern);
    const std::size_t at = bytes.find(std::string_view(pattern, sizeof pattern));
    REQUIRE(at != std::string::npos);
    REQUIRE(bytes.find(std::string_view(pattern, sizeof pattern), at + 1) == std::string::npos);
    for (const double bad : {-1.0, 61.0, std::nan("")}) {
      std::string damaged = bytes;
      std::memcpy(damaged.data() + at, &bad, sizeof bad);
      auto d = db::EmbeddingModel::decode(damaged, "model", 1);
      CHECK(d.status().code() == Status::Code::kCorruption);
      CHECK(d.status().ToString().find("yaw smoothing") != std::string::npos);
    }
  }
  // Out of range: refused.
  spec.yaw_smoothing_seconds = -1;
  CHECK(db::EmbeddingModel::train(training_rows(400), 400, spec, 1).status().code() == Status::Code::kInvalidArgument);
  spec.yaw_smoothing_seconds = std::nan("");
  CHECK(db::EmbeddingModel::train(training_rows(400), 400, spec, 1).status().code() == Status::Code::kInvalidArgument);
}

namespace {

// Clips of two classes that differ only in a small offset of one position
// slot, while every slot carries larger class-independent noise.
std::vector<std::vector<float>> labelled_clips(std::vector<std::uint32_t>* labels) {
  std::mt19937 rng(17);
  std::normal_distribution<float> noise(0, 1);
  std::vector<std::vector<float>> clips;
  for (std::uint32_t c = 0; c < 6; ++c) {
    std::vector<float> rows(40 * kFeatureDim);
    for (std::size_t t = 0; t < 40; ++t)
      for (int i = 0; i < kFeatureDim; ++i) rows[t * kFeatureDim + i] = noise(rng) + (i == 10 && c % 2 ? 0.8f : 0.f);
    clips.push_back(std::move(rows));
    labels->push_back(c % 2);
  }
  return clips;
}

}  // namespace

TEST_CASE("EmbeddingModel: the discriminant part is appended to each frame and survives encode/decode") {
  std::vector<std::uint32_t> labels;
  const auto clips = labelled_clips(&labels);
  std::vector<db::EmbeddingModel::LabelledClip> labelled;
  for (std::size_t i = 0; i < clips.size(); ++i) labelled.push_back({clips[i].data(), 40, labels[i]});
  db::EmbeddingModel::TrainSpec spec;
  spec.method = db::EmbedMethod::kPca;
  spec.dims = 6;
  spec.discriminant.dims = 4;  // 2 classes: 1 direction
  spec.discriminant.weight = 3;
  spec.discriminant.tag = "content";
  auto m = db::EmbeddingModel::train(training_rows(400), 400, spec, 1, labelled);
  REQUIRE(m.ok());
  REQUIRE((*m)->discriminant() != nullptr);
  CHECK((*m)->base_dims() == 6);
  CHECK((*m)->dims() == 7);
  CHECK((*m)->spec().discriminant.classes == 2);
  CHECK((*m)->spec().discriminant.dims == 1);

  // The first 6 values of a frame are the unsupervised model's; the 7th
  // separates the classes (its class means far apart against the spread).
  spec.discriminant = {};
  auto plain = db::EmbeddingModel::train(training_rows(400), 400, spec, 1);
  REQUIRE(plain.ok());
  CHECK((*plain)->discriminant() == nullptr);
  double mean[2] = {0, 0};
  for (std::size_t i = 0; i < clips.size(); ++i) {
    auto e = (*m)->embed(clips[i].data(), 40);
    auto p = (*plain)->embed(clips[i].data(), 40);
    REQUIRE(e.ok());
    REQUIRE(p.ok());
    REQUIRE(e->dims == 7);
    for (std::uint32_t t = 0; t < 40; ++t) {
      for (std::uint32_t d = 0; d < 6; ++d) CHECK(e->values[t * 7 + d] == p->values[t * 6 + d]);
      mean[labels[i]] += e->values[t * 7 + 6] / 120.0;
    }
  }
  CHECK(std::abs(mean[1] - mean[0]) > 3 * 1.5);  // > 1.5 within-class spreads (weight 3 x ~1)

  auto decoded = db::EmbeddingModel::decode((*m)->encode(), "model", 1);
  REQUIRE(decoded.ok());
  REQUIRE((*decoded)->discriminant() != nullptr);
  CHECK((*decoded)->dims() == 7);
  CHECK((*decoded)->spec().discriminant.tag == "content");
  CHECK((*decoded)->spec().discriminant.classes == 2);
  CHECK((*decoded)->spec().discriminant.weight == 3);
  auto a = (*m)->embed(clips[0].data(), 40), b = (*decoded)->embed(clips[0].data(), 40);
  REQUIRE(a.ok());
  REQUIRE(b.ok());
  CHECK(a->values == b->values);
  // A model without one decodes without one (also every record before the fields).
  auto none = db::EmbeddingModel::decode((*plain)->encode(), "model", 1);
  REQUIRE(none.ok());
  CHECK((*none)->discriminant() == nullptr);
  CHECK((*none)->dims() == 6);
}

TEST_CASE("EmbeddingModel: with speed normalisation the discriminant part trains on the scaled frames") {
  // Model A: the flag on, trained on the clips as they are. Model B: the
  // flag off, trained on the clips scaled by hand. Both must embed alike
  // (A the raw clips, B the scaled ones): the LDA's rows were scaled too.
  std::vector<std::uint32_t> labels;
  const auto clips = labelled_clips(&labels);
  std::vector<std::vector<float>> scaled = clips;
  for (std::size_t i = 0; i < clips.size(); ++i) {
    // Per-clip tempo: every other clip twice as fast in its pose velocities.
    if (i % 2)
      for (std::size_t t = 0; t < 40; ++t)
        for (int j = kVelocityOffset + 3; j < kFeatureDim; ++j) scaled[i][t * kFeatureDim + j] *= 2.f;
  }
  std::vector<std::vector<float>> raw = scaled;  // the clips as given to A
  for (auto& c : scaled) features::apply_speed_scale(c.data(), 40, features::speed_scale(c.data(), 40));
  std::vector<db::EmbeddingModel::LabelledClip> for_a, for_b;
  for (std::size_t i = 0; i < clips.size(); ++i) {
    for_a.push_back({raw[i].data(), 40, labels[i]});
    for_b.push_back({scaled[i].data(), 40, labels[i]});
  }
  db::EmbeddingModel::TrainSpec spec;
  spec.method = db::EmbedMethod::kPca;
  spec.dims = 6;
  spec.discriminant.dims = 4;
  spec.discriminant.tag = "content";
  spec.speed_normalize = true;
  auto a = db::EmbeddingModel::train(training_rows(400), 400, spec, 1, for_a);
  spec.speed_normalize = false;
  auto b = db::EmbeddingModel::train(training_rows(400), 400, spec, 1, for_b);
  REQUIRE(a.ok());
  REQUIRE(b.ok());
  REQUIRE((*a)->discriminant() != nullptr);
  for (std::size_t i = 0; i < clips.size(); ++i) {
    auto ea = (*a)->embed(raw[i].data(), 40), eb = (*b)->embed(scaled[i].data(), 40);
    REQUIRE(ea.ok());
    REQUIRE(eb.ok());
    CHECK(ea->values == eb->values);
  }
}

TEST_CASE("EmbeddingModel: clips longer than the accumulation block give the model of one unblocked pass") {
  // 4096 rows go to the accumulator at a time: lengths below one block, at
  // one (the flush at the clip's end is then empty), across one, at two and
  // one past two; the reference accumulator takes each clip's rows whole.
  // (Beyond kMaxDiscriminantFrames the training strides; not covered here.)
  std::mt19937 rng(29);
  std::normal_distribution<float> noise(0, 1);
  const std::uint32_t lengths[] = {300, 4096, 5000, 8192, 8193};
  std::vector<std::vector<float>> clips;
  std::vector<db::EmbeddingModel::LabelledClip> labelled;
  constexpr std::size_t kClips = std::size(lengths);
  for (std::size_t c = 0; c < kClips; ++c) {
    std::vector<float> rows(std::size_t{lengths[c]} * kFeatureDim);
    for (std::size_t t = 0; t < lengths[c]; ++t)
      for (int i = 0; i < kFeatureDim; ++i)
        rows[t * kFeatureDim + i] = noise(rng) + (i == 7 ? 0.5f * static_cast<float>(c) : 0.f) + (i == 20 && c == 2 ? 1.f : 0.f) + (i == 33 && c == 4 ? 0.7f : 0.f);
    clips.push_back(std::move(rows));
  }
  for (std::size_t c = 0; c < kClips; ++c) labelled.push_back({clips[c].data(), lengths[c], static_cast<std::uint32_t>(c)});
  db::EmbeddingModel::TrainSpec spec;
  spec.method = db::EmbedMethod::kPca;
  spec.dims = 6;
  spec.discriminant.dims = 3;
  spec.discriminant.regularization = 0.01;
  spec.discriminant.weight = 2;
  auto m = db::EmbeddingModel::train(training_rows(400), 400, spec, 1, labelled);
  REQUIRE_MESSAGE(m.ok(), m.status().ToString());
  const embed::LdaModel* lda = (*m)->discriminant();
  REQUIRE(lda != nullptr);
  REQUIRE(lda->dims() == 3);

  embed::LdaAccumulator acc(kFeatureDim);
  for (std::size_t c = 0; c < kClips; ++c) {
    const auto range = (*m)->active_range(clips[c].data(), lengths[c]);
    REQUIRE(range.size() == lengths[c]);  // no idle trimming by default: every length is as listed
    std::vector<float> rows(clips[c].begin() + std::ptrdiff_t{range.begin} * kFeatureDim,
                            clips[c].begin() + std::ptrdiff_t{range.end} * kFeatureDim);
    features::standardize((*m)->stats(), rows.data(), range.size());
    REQUIRE(acc.add(rows.data(), range.size(), static_cast<std::uint32_t>(c)).ok());
  }
  auto ref = embed::LdaModel::fit(acc, 3, 0.01, 2);
  REQUIRE(ref.ok());
  REQUIRE(ref->dims() == 3);
  for (std::size_t i = 0; i < kFeatureDim; ++i) CHECK(lda->mean()[i] == doctest::Approx(ref->mean()[i]).epsilon(1e-9));
  for (std::size_t d = 0; d < 3; ++d) {
    CHECK(lda->eigenvalues()[d] == doctest::Approx(ref->eigenvalues()[d]).epsilon(1e-7));
    double dot = 0, na = 0, nb = 0;
    for (std::size_t i = 0; i < kFeatureDim; ++i) {
      const double a = lda->directions()[d * kFeatureDim + i], b = ref->directions()[d * kFeatureDim + i];
      dot += a * b, na += a * a, nb += b * b;
    }
    CHECK(std::abs(dot) / std::sqrt(na * nb) == doctest::Approx(1.0).epsilon(1e-7));
    CHECK(na == doctest::Approx(nb).epsilon(1e-7));
  }
}

TEST_CASE("EmbeddingModel: a discriminant part needs two classes") {
  std::vector<std::uint32_t> labels;
  const auto clips = labelled_clips(&labels);
  std::vector<db::EmbeddingModel::LabelledClip> one_class;
  for (std::size_t i = 0; i < clips.size(); i += 2) one_class.push_back({clips[i].data(), 40, 0});
  db::EmbeddingModel::TrainSpec spec;
  spec.method = db::EmbedMethod::kPca;
  spec.dims = 6;
  spec.discriminant.dims = 4;
  auto m = db::EmbeddingModel::train(training_rows(400), 400, spec, 1, one_class);
  CHECK(m.status().code() == Status::Code::kFailedPrecondition);
}

TEST_CASE("EmbeddingModel: with the raw method the part follows the 144 standardised values") {
  std::vector<std::uint32_t> labels;
  const auto clips = labelled_clips(&labels);
  std::vector<db::EmbeddingModel::LabelledClip> labelled;
  for (std::size_t i = 0; i < clips.size(); ++i) labelled.push_back({clips[i].data(), 40, labels[i]});
  db::EmbeddingModel::TrainSpec spec;
  spec.method = db::EmbedMethod::kRaw;
  auto plain = db::EmbeddingModel::train(training_rows(400), 400, spec, 1);
  spec.discriminant.dims = 3;
  auto m = db::EmbeddingModel::train(training_rows(400), 400, spec, 1, labelled);
  REQUIRE(plain.ok());
  REQUIRE(m.ok());
  CHECK((*m)->dims() == kFeatureDim + 1);
  auto e = (*m)->embed(clips[1].data(), 40), p = (*plain)->embed(clips[1].data(), 40);
  REQUIRE(e.ok());
  REQUIRE(p.ok());
  for (std::uint32_t t = 0; t < 40; ++t)
    for (int d = 0; d < kFeatureDim; ++d) CHECK(e->values[t * (kFeatureDim + 1) + d] == p->values[t * kFeatureDim + d]);
  auto decoded = db::EmbeddingModel::decode((*m)->encode(), "model", 1);
  REQUIRE(decoded.ok());
  auto again = (*decoded)->embed(clips[1].data(), 40);
  REQUIRE(again.ok());
  CHECK(again->values == e->values);
}

TEST_CASE("EmbeddingModel: training_rows() survives encode/decode (duplicates counted, every kind)") {
  auto pca = pca_model(0);
  CHECK(pca->training_rows() == 400);
  auto pca_back = db::EmbeddingModel::decode(pca->encode(), "model", 1);
  REQUIRE(pca_back.ok());
  CHECK((*pca_back)->training_rows() == 400);

  std::vector<float> rows = training_rows(150);
  rows.insert(rows.end(), rows.begin(), rows.begin() + 50 * kFeatureDim);  // 50 duplicated rows
  db::EmbeddingModel::TrainSpec spec;
  spec.method = db::EmbedMethod::kIsomap;
  spec.dims = 4;
  spec.neighbors = 8;
  spec.threads = 1;
  auto iso = db::EmbeddingModel::train(rows, 200, spec, 1);
  REQUIRE(iso.ok());
  CHECK((*iso)->training_rows() == 200);
  auto iso_back = db::EmbeddingModel::decode((*iso)->encode(), "model", 1);
  REQUIRE(iso_back.ok());
  CHECK((*iso_back)->training_rows() == 200);
}
