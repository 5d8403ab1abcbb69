#include "engine/db/embedding_model.h"

#include <cstring>
#include <flatbuffers/flatbuffers.h>

#include <algorithm>
#include <cmath>
#include <ctime>

#include "engine/db/records.h"
#include "schema/mocapdb_generated.h"
#include "storage/blob.h"
#include "storage/flatbuf.h"

namespace mocapdb::db {
namespace fbs = mocapdb::schema;
using features::kFeatureDim;

Result<EmbedMethod> parse_embed_method(const std::string& name) {
  if (name == "isomap") return EmbedMethod::kIsomap;
  if (name == "pca") return EmbedMethod::kPca;
  if (name == "raw") return EmbedMethod::kRaw;
  return Status::InvalidArgument("unknown embedding method '" + name + "' (isomap, pca, raw)");
}

std::string embed_method_name(EmbedMethod m) {
  switch (m) {
    case EmbedMethod::kIsomap: return "isomap";
    case EmbedMethod::kPca: return "pca";
    case EmbedMethod::kRaw: return "raw";
  }
  return "?";
}

std::uint32_t EmbeddingModel::base_dims() const {
  return spec_.method == EmbedMethod::kRaw ? static_cast<std::uint32_t>(kFeatureDim)
                                           : static_cast<std::uint32_t>(spec_.dims);
}

std::uint32_t EmbeddingModel::dims() const {
  return base_dims() + (lda_ ? static_cast<std::uint32_t>(lda_->dims()) : 0u);
}


Result<std::shared_ptr<const EmbeddingModel>> EmbeddingModel::train(std::vector<float> raw_rows, std::size_t n,
                                                                    const TrainSpec& spec, std::uint32_t version,
                                                                    const std::vector<LabelledClip>& labelled) {
  if (n < 2 || raw_rows.size() != n * kFeatureDim)
    return Status::InvalidArgument("embedding: need at least 2 training frames");
  if (!(spec.yaw_smoothing_seconds >= 0 && spec.yaw_smoothing_seconds <= kMaxYawSmoothingSeconds))
    return Status::InvalidArgument("embedding: yaw smoothing must be in [0, 60] seconds");
  auto model = std::make_shared<EmbeddingModel>();
  model->version_ = version;
  model->spec_ = spec;
  model->training_rows_ = n;
  model->stats_ = features::fit_feature_stats(raw_rows.data(), n, spec.features);
  features::standardize(model->stats_, raw_rows.data(), n);
  if (spec.method == EmbedMethod::kIsomap) {
    embed::IsomapParams p;
    p.n_neighbors = spec.neighbors;
    p.dims = spec.dims;
    p.threads = spec.threads;
    auto iso = embed::IsomapModel::train(raw_rows.data(), n, kFeatureDim, p);
    if (!iso.ok()) return iso.status().WithContext("isomap");
    model->isomap_.emplace(std::move(iso).value());
  } else if (spec.method == EmbedMethod::kPca) {
    auto pca = embed::PcaModel::train(raw_rows.data(), n, kFeatureDim, spec.dims);
    if (!pca.ok()) return pca.status().WithContext("pca");
    model->pca_.emplace(std::move(pca).value());
  }
  if (spec.discriminant.dims > 0) {
    // The frames embed() keeps (active ranges), standardised like the
    // training rows; every k-th one beyond kMaxDiscriminantFrames.
    std::size_t total = 0;
    std::vector<features::FrameRange> ranges;
    for (const auto& c : labelled) {
      ranges.push_back(model->active_range(c.raw, c.frames));
      total += ranges.back().size();
    }
    const std::size_t stride = std::max<std::size_t>(1, (total + kMaxDiscriminantFrames - 1) / kMaxDiscriminantFrames);
    embed::LdaAccumulator acc(kFeatureDim);
    constexpr std::size_t kBlock = 4096;  // rows per accumulator update: bounded memory for long clips
    std::vector<float> rows;
    rows.reserve(kBlock * kFeatureDim);
    auto flush = [&](std::uint32_t label) {
      const std::size_t m = rows.size() / kFeatureDim;
      features::standardize(model->stats_, rows.data(), m);
      Status s = acc.add(rows.data(), m, label);
      rows.clear();
      return s;
    };
    const std::uint32_t yaw_window = features::yaw_half_window(spec.features.fps, spec.yaw_smoothing_seconds);
    std::vector<float> yaw;
    std::size_t skip = 0;  // the stride runs across clips (at most kMaxDiscriminantFrames in all)
    for (std::size_t i = 0; i < labelled.size(); ++i) {
      if (yaw_window > 0) {
        yaw.resize(ranges[i].size());
        features::blended_yaw_rates(labelled[i].raw + std::size_t{ranges[i].begin} * kFeatureDim, ranges[i].size(),
                                    yaw_window, yaw.data());
      }
      const double scale = spec.speed_normalize ? features::speed_scale(labelled[i].raw + std::size_t{ranges[i].begin} * kFeatureDim,
                                                                         ranges[i].size())
                                                : 1.0;
      const std::size_t size = ranges[i].size();
      std::size_t t = skip;  // frames past the range's start
      for (; t < size; t += stride) {
        const float* row = labelled[i].raw + (std::size_t{ranges[i].begin} + t) * kFeatureDim;
        rows.insert(rows.end(), row, row + kFeatureDim);
        if (spec.speed_normalize) features::apply_speed_scale(rows.data() + rows.size() - kFeatureDim, 1, scale);
        if (yaw_window > 0) rows[rows.size() - kFeatureDim + features::kVelocityOffset + 1] = yaw[t];
        if (rows.size() == kBlock * kFeatureDim) MOCAPDB_RETURN_IF_ERROR(flush(labelled[i].label).WithContext("discriminant"));
      }
      skip = t - size;
      MOCAPDB_RETURN_IF_ERROR(flush(labelled[i].label).WithContext("discriminant"));
    }
    auto lda = embed::LdaModel::fit(acc, spec.discriminant.dims, spec.discriminant.regularization,
                                    spec.discriminant.weight);
    if (!lda.ok()) return lda.status().WithContext("discriminant");
    model->lda_.emplace(std::move(lda).value());
    model->spec_.discriminant.dims = static_cast<int>(model->lda_->dims());
    model->spec_.discriminant.classes = static_cast<std::uint32_t>(acc.classes());
  } else {
    model->spec_.discriminant = TrainSpec::Discriminant{};
  }
  return std::shared_ptr<const EmbeddingModel>(std::move(model));
}

features::FrameRange EmbeddingModel::active_range(const float* raw, std::uint32_t frames) const {
  return features::active_frames(raw, frames, spec_.features.fps, spec_.trim);
}

Result<Embedded> EmbeddingModel::embed(const float* raw, std::uint32_t all_frames) const {
  const features::FrameRange range = active_range(raw, all_frames);
  raw += static_cast<std::size_t>(range.begin) * kFeatureDim;
  const std::uint32_t frames = range.size();
  Embedded e;
  e.frames = frames;
  e.trim_begin = range.begin;
  e.dims = dims();
  std::vector<float> rows(raw, raw + static_cast<std::size_t>(frames) * kFeatureDim);
  if (spec_.speed_normalize) features::apply_speed_scale(rows.data(), frames, features::speed_scale(rows.data(), frames));
  features::blend_yaw_rate(rows.data(), frames, features::yaw_half_window(spec_.features.fps, spec_.yaw_smoothing_seconds));
  features::standardize(stats_, rows.data(), frames);
  std::vector<float> residual(frames, 0.f);
  if (spec_.method == EmbedMethod::kRaw && !lda_) {
    e.values = std::move(rows);
    return e;
  }
  std::vector<float> base;
  if (spec_.method == EmbedMethod::kRaw) {
    base = rows;
  } else {
    base.assign(static_cast<std::size_t>(frames) * base_dims(), 0.f);
    if (spec_.method == EmbedMethod::kPca)
      MOCAPDB_RETURN_IF_ERROR(pca_->extend(rows.data(), frames, base.data(), residual.data()));
    else
      MOCAPDB_RETURN_IF_ERROR(isomap_->extend(rows.data(), frames, base.data(), residual.data()));
  }
  if (!lda_) {
    e.values = std::move(base);
  } else {
    const std::size_t d = e.dims, bd = base_dims();
    e.values.assign(static_cast<std::size_t>(frames) * d, 0.f);
    for (std::size_t t = 0; t < frames; ++t) std::copy_n(&base[t * bd], bd, &e.values[t * d]);
    MOCAPDB_RETURN_IF_ERROR(lda_->project(rows.data(), frames, e.values.data() + bd, d));
  }
  double sum = 0;
  for (float r : residual) {
    sum += r;
    e.residual_max = std::max(e.residual_max, r);
  }
  e.residual_mean = frames ? static_cast<float>(sum / frames) : 0.f;
  return e;
}

// The largest Isomap record (every array at its bound, stored raw: a blob is
// never larger than its values plus a header) fits one FlatBuffer, so
// encode() cannot pass FlatBuffers' 2 GiB (a larger buffer aborts in its
// builder or writes a record no verifier accepts).
constexpr std::uint64_t kMaxIsomapRecordBytes = [] {
  constexpr std::uint64_t n = embed::IsomapModel::kMaxTrainingRows, d = embed::IsomapModel::kMaxDims;
  return 4 * n * n + 4 * n * kFeatureDim + 8 * n * d + 4 * n * d + 8 * (n + d) + (std::uint64_t{1} << 20);
}();
static_assert(kMaxIsomapRecordBytes < FLATBUFFERS_MAX_BUFFER_SIZE, "an Isomap model at its bounds must fit one record");

std::string EmbeddingModel::encode() const {
  flatbuffers::FlatBufferBuilder fb(1 << 20);
  auto blob = [&](const std::string& bytes) {
    return fb.CreateVector(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size());
  };
  auto mean = fb.CreateVector(stats_.mean.data(), stats_.mean.size());
  auto inv = fb.CreateVector(stats_.inv_scale.data(), stats_.inv_scale.size());
  flatbuffers::Offset<flatbuffers::Vector<std::uint8_t>> training, geodesic, eigvecs, emb, pca_comp, lda_dirs;
  flatbuffers::Offset<flatbuffers::Vector<double>> eigvals, colmean, pca_mean, pca_var, lda_mean, lda_eig;
  flatbuffers::Offset<flatbuffers::String> lda_tag;
  std::uint32_t n = 0;
  double radius = 0;
  if (isomap_) {
    n = static_cast<std::uint32_t>(isomap_->n());
    radius = isomap_->knn_radius();
    training = blob(storage::encode_array<float>(isomap_->training(), 1));
    geodesic = blob(storage::encode_array<float>(isomap_->geodesic(), 1));
    eigvecs = blob(storage::encode_array<double>(isomap_->eigenvectors(), 1));
    emb = blob(storage::encode_array<float>(isomap_->training_embedding(), 1));
    eigvals = fb.CreateVector(isomap_->eigenvalues().data(), isomap_->eigenvalues().size());
    colmean = fb.CreateVector(isomap_->column_mean_sq().data(), isomap_->column_mean_sq().size());
  }
  if (pca_) {
    pca_mean = fb.CreateVector(pca_->mean().data(), pca_->mean().size());
    pca_var = fb.CreateVector(pca_->variances().data(), pca_->variances().size());
    pca_comp = blob(storage::encode_array<double>(pca_->components(), 3));
  }
  if (lda_) {
    lda_mean = fb.CreateVector(lda_->mean().data(), lda_->mean().size());
    lda_eig = fb.CreateVector(lda_->eigenvalues().data(), lda_->eigenvalues().size());
    lda_dirs = blob(storage::encode_array<double>(lda_->directions(), 3));
    lda_tag = fb.CreateString(spec_.discriminant.tag);
  }
  fbs::ModelRecordBuilder b(fb);
  b.add_version(version_);
  b.add_kind(static_cast<std::uint8_t>(spec_.method));
  b.add_n(n);
  b.add_input_dims(kFeatureDim);
  b.add_dims(base_dims());
  b.add_n_neighbors(spec_.neighbors);
  b.add_knn_radius(radius);
  b.add_feature_fps(spec_.features.fps);
  b.add_position_weight(spec_.features.position_weight);
  b.add_angle_weight(spec_.features.angle_weight);
  b.add_velocity_weight(spec_.features.velocity_weight);
  b.add_feature_mean(mean);
  b.add_feature_inv_scale(inv);
  if (isomap_) {
    b.add_training_blob(training);
    b.add_geodesic_blob(geodesic);
    b.add_eigenvalues(eigvals);
    b.add_eigenvectors_blob(eigvecs);
    b.add_column_mean_sq(colmean);
    b.add_training_embedding_blob(emb);
  }
  b.add_seed(spec_.seed);
  b.add_created_unix(static_cast<std::int64_t>(std::time(nullptr)));
  if (pca_) {
    b.add_pca_mean64(pca_mean);
    b.add_pca_components64_blob(pca_comp);
    b.add_pca_variances(pca_var);
    b.add_pca_residual_rms(pca_->residual_rms());
  }
  if (spec_.speed_normalize) b.add_speed_normalize(true);
  b.add_training_frames(training_rows_);
  if (spec_.yaw_smoothing_seconds > 0) b.add_yaw_smoothing_seconds(spec_.yaw_smoothing_seconds);
  if (spec_.trim.threshold > 0) {
    b.add_idle_trim_threshold(spec_.trim.threshold);
    b.add_idle_trim_margin_seconds(spec_.trim.margin_seconds);
    b.add_idle_trim_min_frames(spec_.trim.min_frames);
  }
  if (lda_) {
    b.add_lda_dims(static_cast<std::uint32_t>(lda_->dims()));
    b.add_lda_weight(lda_->weight());
    b.add_lda_regularization(spec_.discriminant.regularization);
    b.add_lda_mean64(lda_mean);
    b.add_lda_directions64_blob(lda_dirs);
    b.add_lda_eigenvalues(lda_eig);
    b.add_lda_tag(lda_tag);
    b.add_lda_classes(spec_.discriminant.classes);
  }
  fb.Finish(b.Finish());
  return std::string(reinterpret_cast<const char*>(fb.GetBufferPointer()), fb.GetSize());
}

namespace {

std::string_view view(const flatbuffers::Vector<std::uint8_t>* v) {
  return v ? std::string_view(reinterpret_cast<const char*>(v->data()), v->size()) : std::string_view();
}

// memcpy, not typed loads: FlatBuffers 2.0's verifier checks a vector's
// alignment only to 4 bytes, so a damaged offset can leave a verified
// [double] misaligned (UBSan; fuzz_records finding). Little-endian host.
template <typename T>
std::vector<T> copy_vec(const flatbuffers::Vector<T>* v) {
  std::vector<T> out(v ? v->size() : 0);
  if (!out.empty()) std::memcpy(out.data(), v->Data(), out.size() * sizeof(T));
  return out;
}

}  // namespace

Result<std::shared_ptr<const EmbeddingModel>> EmbeddingModel::decode(std::string_view raw_bytes,
                                                                     std::string_view context, int threads) {
  AlignedBytes aligned(raw_bytes);
  std::string_view bytes = aligned.view();
  auto bad = [&](const std::string& what) { return Status::Corruption(std::string(context) + ": " + what); };
  auto root = storage::verified_root<fbs::ModelRecord>(bytes, context);  // refuses 2 GiB and more too
  if (!root.ok()) return root.status();
  const auto* r = root->get();
  auto model = std::make_shared<EmbeddingModel>();
  model->version_ = r->version();
  if (r->kind() > 2) return bad("unknown model kind");
  model->spec_.method = static_cast<EmbedMethod>(r->kind());
  model->spec_.neighbors = r->n_neighbors();
  model->spec_.dims = static_cast<int>(r->dims());
  model->spec_.threads = threads;
  model->spec_.seed = r->seed();
  model->training_rows_ = r->training_frames();  // 0 in a record written before the field
  model->spec_.features.fps = r->feature_fps();
  model->spec_.features.position_weight = r->position_weight();
  model->spec_.features.angle_weight = r->angle_weight();
  model->spec_.features.velocity_weight = r->velocity_weight();
  model->spec_.speed_normalize = r->speed_normalize();
  model->spec_.yaw_smoothing_seconds = r->yaw_smoothing_seconds();
  if (!(model->spec_.yaw_smoothing_seconds >= 0 && model->spec_.yaw_smoothing_seconds <= kMaxYawSmoothingSeconds))
    return bad("yaw smoothing " + std::to_string(model->spec_.yaw_smoothing_seconds));
  model->spec_.trim.threshold = r->idle_trim_threshold();
  model->spec_.trim.margin_seconds = r->idle_trim_margin_seconds();
  model->spec_.trim.min_frames = r->idle_trim_min_frames();
  if (!(model->spec_.trim.threshold >= 0 && model->spec_.trim.threshold <= 1) ||
      !(model->spec_.trim.margin_seconds >= 0 && model->spec_.trim.margin_seconds <= 3600) ||
      model->spec_.trim.min_frames < 1)
    return bad("idle trim parameters");
  if (r->input_dims() != kFeatureDim) return bad("input dims " + std::to_string(r->input_dims()));
  if (!(model->spec_.features.fps > 0 && model->spec_.features.fps <= 1000)) return bad("feature fps");
  auto mean = copy_vec(r->feature_mean()), inv = copy_vec(r->feature_inv_scale());
  if (mean.size() != kFeatureDim || inv.size() != kFeatureDim) return bad("feature statistics size");
  for (int j = 0; j < kFeatureDim; ++j) {
    if (!std::isfinite(mean[j]) || !std::isfinite(inv[j])) return bad("non-finite feature statistics");
    model->stats_.mean[j] = mean[j];
    model->stats_.inv_scale[j] = inv[j];
  }
  if (model->spec_.method == EmbedMethod::kIsomap) {
    std::size_t n = r->n();
    if (n < 2 || n > embed::IsomapModel::kMaxTrainingRows) return bad("training rows " + std::to_string(n));
    std::size_t d = r->dims();
    if (d < 1 || d >= n || d > embed::IsomapModel::kMaxDims) return bad("dims");
    std::vector<float> training, geodesic, emb;
    std::vector<double> eigvecs;
    MOCAPDB_RETURN_IF_ERROR(storage::decode_array<float>(view(r->training_blob()), n * kFeatureDim, training, context));
    MOCAPDB_RETURN_IF_ERROR(storage::decode_array<float>(view(r->geodesic_blob()), n * n, geodesic, context));
    MOCAPDB_RETURN_IF_ERROR(storage::decode_array<double>(view(r->eigenvectors_blob()), n * d, eigvecs, context));
    MOCAPDB_RETURN_IF_ERROR(storage::decode_array<float>(view(r->training_embedding_blob()), n * d, emb, context));
    auto eigvals = copy_vec(r->eigenvalues()), colmean = copy_vec(r->column_mean_sq());
    embed::IsomapParams p;
    p.n_neighbors = r->n_neighbors();
    p.dims = static_cast<int>(d);
    p.threads = threads;
    auto iso = embed::IsomapModel::from_arrays(p, n, kFeatureDim, training, geodesic, eigvals, eigvecs, colmean,
                                               r->knn_radius(), emb);
    if (!iso.ok()) return iso.status().WithContext(context);
    if (model->training_rows_ == 0) model->training_rows_ = n;  // an older record: its distinct rows
    model->isomap_.emplace(std::move(iso).value());
  } else if (model->spec_.method == EmbedMethod::kPca) {
    std::size_t d = r->dims();
    if (d < 1 || d > kFeatureDim) return bad("pca dims");
    std::vector<double> components;
    MOCAPDB_RETURN_IF_ERROR(
        storage::decode_array<double>(view(r->pca_components64_blob()), d * kFeatureDim, components, context));
    auto pca_mean = copy_vec(r->pca_mean64()), variances = copy_vec(r->pca_variances());
    auto pca = embed::PcaModel::from_arrays(kFeatureDim, static_cast<int>(d), pca_mean, components, variances,
                                            r->pca_residual_rms());
    if (!pca.ok()) return pca.status().WithContext(context);
    model->pca_.emplace(std::move(pca).value());
  }
  if (r->lda_dims() > 0) {
    const std::size_t d = r->lda_dims();
    if (d > kFeatureDim) return bad("discriminant dims");
    if (!(r->lda_regularization() >= 0) || !std::isfinite(r->lda_regularization()) || r->lda_classes() < 2)
      return bad("discriminant parameters");
    std::vector<double> directions;
    MOCAPDB_RETURN_IF_ERROR(
        storage::decode_array<double>(view(r->lda_directions64_blob()), d * kFeatureDim, directions, context));
    auto lda_mean = copy_vec(r->lda_mean64()), eigenvalues = copy_vec(r->lda_eigenvalues());
    auto lda = embed::LdaModel::from_arrays(kFeatureDim, static_cast<int>(d), lda_mean, directions, eigenvalues,
                                            r->lda_weight());
    if (!lda.ok()) return lda.status().WithContext(context);
    model->lda_.emplace(std::move(lda).value());
    model->spec_.discriminant.dims = static_cast<int>(d);
    model->spec_.discriminant.weight = r->lda_weight();
    model->spec_.discriminant.regularization = r->lda_regularization();
    model->spec_.discriminant.tag = r->lda_tag() ? r->lda_tag()->str() : "";
    model->spec_.discriminant.classes = r->lda_classes();
  }
  return std::shared_ptr<const EmbeddingModel>(std::move(model));
}

}  // namespace mocapdb::db
