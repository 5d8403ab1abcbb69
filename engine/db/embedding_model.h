// EmbeddingModel: the stored model that turns a clip's raw features into its
// embedded sequence — feature standardisation + Isomap (or PCA, or none),
// optionally followed by a tag-supervised discriminant part (embed::LdaModel
// on the standardised rows, appended to each frame), versioned, with its
// (de)serialisation to a ModelRecord.
//
// Thread-safety: immutable after construction; embed() may run concurrently.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "engine/embed/isomap.h"
#include "engine/embed/lda.h"
#include "engine/embed/pca.h"
#include "engine/features/features.h"
#include "engine/features/idle_trim.h"
#include "engine/features/speed_norm.h"
#include "engine/features/yaw_smoothing.h"
#include "mocapdb/status.h"

namespace mocapdb::db {

enum class EmbedMethod : std::uint8_t { kIsomap = 0, kPca = 1, kRaw = 2 };
Result<EmbedMethod> parse_embed_method(const std::string& name);
std::string embed_method_name(EmbedMethod);

struct Embedded {
  std::vector<float> values;  // frames x dims
  std::uint32_t frames = 0, dims = 0;
  float residual_mean = 0, residual_max = 0;
  std::uint32_t trim_begin = 0;  // first frame of the embedded (idle-trimmed) range
};

class EmbeddingModel {
 public:
  struct TrainSpec {
    EmbedMethod method = EmbedMethod::kIsomap;
    features::FeatureOptions features;
    // Applied by embed() to every clip (stored or query) before the
    // reduction; the training rows given to train() should come from the
    // same active ranges (build's train_model samples them so).
    features::IdleTrimOptions trim;
    // Applied by embed() to every clip after trimming: its pose velocities
    // divided by their median norm over the active range (features/speed_norm.h);
    // train()'s rows should be scaled alike (build's train_model does).
    bool speed_normalize = false;
    // Applied by embed() after speed normalisation: the root's yaw-rate slot
    // blended with its mean over +- this many seconds (features/yaw_smoothing.h);
    // 0 = off. train()'s rows should be blended alike (build's train_model does).
    double yaw_smoothing_seconds = 0;
    int neighbors = 10, dims = 8, threads = 0;
    std::uint64_t seed = 1;
    // Discriminant part: dims 0 = none. Fitted by train() on the labelled
    // clips' active frames; each embedded frame gets min(dims, classes - 1)
    // more values, weight x the LDA projection (embed/lda.h).
    struct Discriminant {
      int dims = 0;
      float weight = 2.0f;
      double regularization = 0.01;
      std::string tag;            // the tag key(s) the classes came from (stored for reports)
      std::uint32_t classes = 0;  // set by train()
    } discriminant;
  };
  // A clip whose frames train the discriminant part: raw features (frames x
  // kFeatureDim, not owned, alive during train()) and its class id.
  struct LabelledClip {
    const float* raw = nullptr;
    std::uint32_t frames = 0;
    std::uint32_t label = 0;
  };
  // At most this many labelled frames train the discriminant part (every
  // k-th active frame beyond it): its cost is O(frames x kFeatureDim^2).
  static constexpr std::size_t kMaxDiscriminantFrames = 400000;
  // The largest yaw_smoothing_seconds train() and decode() accept.
  static constexpr double kMaxYawSmoothingSeconds = 60;
  // Trains on the given RAW feature rows (n x kFeatureDim): fits the
  // standardisation, then the reduction, then (spec.discriminant.dims > 0)
  // the discriminant part on `labelled` (FailedPrecondition when they hold
  // fewer than 2 classes). `version` is stored with the model.
  static Result<std::shared_ptr<const EmbeddingModel>> train(std::vector<float> raw_rows, std::size_t n,
                                                             const TrainSpec& spec, std::uint32_t version,
                                                             const std::vector<LabelledClip>& labelled = {});
  static Result<std::shared_ptr<const EmbeddingModel>> decode(std::string_view bytes, std::string_view context,
                                                              int threads);
  std::string encode() const;

  // Raw features (frames x kFeatureDim) -> embedded sequence of the clip's
  // active frames (features::active_frames with spec().trim; every frame
  // when trimming is off), so Embedded::frames may be < frames.
  Result<Embedded> embed(const float* raw, std::uint32_t frames) const;
  features::FrameRange active_range(const float* raw, std::uint32_t frames) const;

  std::uint32_t version() const { return version_; }
  std::uint32_t dims() const;       // of an embedded frame: the reduction's + the discriminant's
  std::uint32_t base_dims() const;  // the reduction's alone
  const embed::LdaModel* discriminant() const { return lda_ ? &*lda_ : nullptr; }
  EmbedMethod method() const { return spec_.method; }
  const TrainSpec& spec() const { return spec_; }
  const features::FeatureStats& stats() const { return stats_; }
  const embed::IsomapModel* isomap() const { return isomap_ ? &*isomap_ : nullptr; }
  std::size_t training_rows() const { return training_rows_; }

 private:
  std::uint32_t version_ = 0;
  TrainSpec spec_;
  features::FeatureStats stats_{};
  std::optional<embed::IsomapModel> isomap_;
  std::optional<embed::PcaModel> pca_;
  std::optional<embed::LdaModel> lda_;
  std::size_t training_rows_ = 0;
};

}  // namespace mocapdb::db
