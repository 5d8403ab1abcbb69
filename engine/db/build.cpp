// build: train the embedding model, embed every clip, build the reference
// index. Everything is computed from one read snapshot outside any write
// transaction, then written in ONE write transaction (readers see the old
// model and index until it commits, then the new ones).
#include <algorithm>
#include <atomic>
#include <cmath>
#include <chrono>
#include <map>
#include <thread>

#include "engine/core/worker_threads.h"
#include "engine/db/database_impl.h"
#include "engine/db/format.h"
#include "engine/db/records.h"
#include "engine/db/tag_rules.h"
#include "engine/distance/cascade.h"
#include "engine/distance/lower_bounds.h"
#include "engine/distance/metric_distances.h"
#include "engine/embed/sampling.h"
#include "engine/index/slack_calibration.h"
#include "engine/skeleton/joint_mapping.h"
#include "storage/keys.h"

namespace mocapdb::db {
// The joints a clip's features are computed from: the mapping stored at
// import, or for a clip imported before it was stored, the mapping
// recomputed as import maps (tables, then the structural fallback), accepted
// only when the convention that mapped the clip at import results again (a
// mapping file's choice, or another table's, could pick other joints).
Result<skeleton::JointMapping> stored_mapping(const ClipInfo& info, const io::Motion& motion, double features_fps) {
  const std::string context = "clip " + std::to_string(info.id) + " (" + info.name + ")";
  auto stored = stored_joint_mapping(info, motion, context);
  if (!stored.ok()) return stored.status();
  if (*stored) return std::move(**stored);
  auto mapping = skeleton::map_to_canonical(motion, context);
  if (!mapping.ok()) return mapping.status();
  if (mapping->convention != info.convention)
    return Status::FailedPrecondition(
        context + " was imported with the '" + info.convention + "' joint mapping" +
        (info.convention == "user" ? " (a mapping file)" : "") +
        " by a build that did not store it, and a build at another frame rate cannot recompute it (it finds '" +
        mapping->convention + "'): remove and re-import it, or build at " +
        std::to_string(features_fps) + " fps");
  return mapping;
}

Result<FramesRec> features_from_motion(const ClipInfo& info, const io::Motion& motion,
                                       const features::FeatureOptions& fo, double stored_fps) {
  auto mapping = stored_mapping(info, motion, stored_fps);
  if (!mapping.ok()) return mapping.status();
  auto cf = features::compute_features(motion, *mapping, fo);
  if (!cf.ok()) return cf.status().WithContext("clip " + std::to_string(info.id));
  FramesRec out;
  out.frames = cf->frames;
  out.dims = features::kFeatureDim;
  out.fps = fo.fps;
  out.values = std::move(cf->values);
  return out;
}

std::uint32_t format_needed(const EmbeddingModel& model, const ParamsRec& params) {
  const bool speed = model.spec().speed_normalize, erp = params.erp_weight > 0,
             yaw = model.spec().yaw_smoothing_seconds > 0;
  if (yaw) return kFormatYawSmoothed;
  if (erp) return kFormatErpTerm;
  if (speed) return kFormatSpeedNormalized;
  return model.discriminant() ? kFormatDiscriminant : 0;
}

namespace {

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

struct ClipData {
  ClipId id = 0;
  FramesRec features;
  bool features_recomputed = false;
  Embedded embedded;
  std::string klass;  // its discriminant class ("" = none, or the discriminant is off)
};

Status validate(const BuildOptions& o) {
  if (o.sample_frames < 2) return Status::InvalidArgument("--sample-frames must be at least 2");
  if (o.neighbors < 1) return Status::InvalidArgument("--neighbors must be at least 1");
  if (o.dims < 1 || static_cast<std::size_t>(o.dims) > embed::IsomapModel::kMaxDims)
    return Status::InvalidArgument("--dims must be in [1, " + std::to_string(embed::IsomapModel::kMaxDims) + "]");
  if (o.method == "isomap" && o.sample_frames > embed::IsomapModel::kMaxTrainingRows)
    return Status::InvalidArgument("--sample-frames must be at most " +
                                   std::to_string(embed::IsomapModel::kMaxTrainingRows) +
                                   " with isomap (the model keeps their n x n geodesic distances)");
  if (!(o.fps > 0 && o.fps <= 1000)) return Status::InvalidArgument("--fps must be in (0, 1000]");
  if (!(o.band >= 0 && o.band <= 1)) return Status::InvalidArgument("--band must be in [0, 1]");
  if (!(o.erp_weight >= 0 && o.erp_weight <= 1e6)) return Status::InvalidArgument("--erp-weight must be in [0, 1e6]");
  if (!(o.idle_trim >= 0 && o.idle_trim <= 1)) return Status::InvalidArgument("--idle-trim must be in [0, 1]");
  if (!(o.yaw_smoothing >= 0 && o.yaw_smoothing <= EmbeddingModel::kMaxYawSmoothingSeconds))
    return Status::InvalidArgument("--yaw-smoothing must be in [0, 60] seconds");
  if (o.references < 1) return Status::InvalidArgument("--references must be at least 1");
  if (o.per_clip_refs < 1) return Status::InvalidArgument("--per-clip-refs must be at least 1");
  if (!(o.recall_target > 0 && o.recall_target <= 1)) return Status::InvalidArgument("--recall-target in (0, 1]");
  if (!(o.hub_weight >= 0 && o.hub_weight < 1)) return Status::InvalidArgument("--hub-weight must be in [0, 1)");
  if (o.hub_neighbors > 1000) return Status::InvalidArgument("--hub-neighbors must be at most 1000");
  if (o.discriminant_dims < 0 || o.discriminant_dims > 64)
    return Status::InvalidArgument("--discriminant-dims must be in [0, 64]");
  if (!(o.discriminant_weight > 0) || !std::isfinite(o.discriminant_weight))
    return Status::InvalidArgument("--discriminant-weight must be > 0");
  if (!(o.discriminant_regularization >= 1e-6 && o.discriminant_regularization <= 1e6))
    return Status::InvalidArgument("--discriminant-regularization must be in [1e-6, 1e6]");
  if (!(o.discriminant_weight <= 1e6)) return Status::InvalidArgument("--discriminant-weight must be at most 1e6");
  return Status::OK();
}

// Each clip's class under the discriminant tag keys (ClipData::klass).
Status load_classes(const storage::ReadTxn& txn, const Tables& t, const std::vector<std::string>& keys,
                    std::vector<ClipData>& clips) {
  for (auto& c : clips) {
    const std::string key = storage::encode_u64(c.id);
    auto bytes = txn.get(t.clips, key);
    if (!bytes.ok()) return bytes.status().WithContext("clips/" + std::to_string(c.id));
    auto info = decode_clip(*bytes, "clips/" + std::to_string(c.id));
    if (!info.ok()) return info.status();
    c.klass = tag_class(info->tags, keys);
  }
  return Status::OK();
}

// True when a clip's new embedding differs from the one stored (or none
// is stored): a kept index's distances were measured between the stored ones.
Result<bool> embeddings_differ(const storage::ReadTxn& txn, const Tables& t, const std::vector<ClipData>& clips) {
  FramesRec stored;
  std::vector<std::uint64_t> scratch;
  for (const auto& c : clips) {
    auto bytes = txn.get(t.embeddings, storage::encode_u64(c.id));
    if (bytes.status().IsNotFound()) return true;
    if (!bytes.ok()) return bytes.status();
    // A record that does not decode counts as different (the rewrite replaces it).
    if (!decode_embedding_into(*bytes, "embeddings/" + std::to_string(c.id), stored, scratch).ok()) return true;
    if (stored.frames != c.embedded.frames || stored.dims != c.embedded.dims ||
        stored.trim_begin != c.embedded.trim_begin || stored.values != c.embedded.values)
      return true;
  }
  return false;
}

// Reads every clip's features, recomputing them from the stored motion when
// they were made at another frame rate than `fps`.
Status load_features(const storage::ReadTxn& txn, const Tables& t, double fps, std::vector<ClipData>& out) {
  auto c = txn.cursor(t.features);
  for (bool ok = c.first(); ok; ok = c.next()) {
    auto id = storage::decode_u64(c.key());
    if (!id.ok()) return Status::Corruption("features: bad key");
    MOCAPDB_RETURN_IF_ERROR(c.value_status());
    std::string context = "features/" + std::to_string(*id);
    auto f = decode_features(c.value(), context);
    if (!f.ok()) return f.status();
    ClipData d;
    d.id = *id;
    d.features = std::move(f).value();
    if (d.features.fps != fps) {
      auto mb = txn.get(t.motion, storage::encode_u64(*id));
      if (!mb.ok()) return mb.status().WithContext("motion/" + std::to_string(*id));
      auto m = decode_motion(*mb, "motion/" + std::to_string(*id));
      if (!m.ok()) return m.status();
      auto cb = txn.get(t.clips, storage::encode_u64(*id));
      if (!cb.ok()) return cb.status().WithContext("clips/" + std::to_string(*id));
      auto info = decode_clip(*cb, "clips/" + std::to_string(*id));
      if (!info.ok()) return info.status();
      features::FeatureOptions fo;
      fo.fps = fps;
      auto recomputed = features_from_motion(*info, *m, fo, d.features.fps);
      if (!recomputed.ok()) return recomputed.status();
      d.features = std::move(recomputed).value();
      d.features_recomputed = true;
    }
    out.push_back(std::move(d));
  }
  return c.status();
}

Result<std::shared_ptr<const EmbeddingModel>> train_model(const std::vector<ClipData>& clips, const BuildOptions& o,
                                                          EmbedMethod method, std::uint32_t version, int threads,
                                                          BuildReport& report) {
  EmbeddingModel::TrainSpec spec;
  spec.method = method;
  spec.features.fps = o.fps;
  spec.features.position_weight = o.position_weight;
  spec.features.angle_weight = o.angle_weight;
  spec.features.velocity_weight = o.velocity_weight;
  spec.trim.threshold = o.idle_trim;
  spec.speed_normalize = o.speed_normalize;
  spec.yaw_smoothing_seconds = o.yaw_smoothing;
  spec.neighbors = o.neighbors;
  spec.dims = o.dims;
  spec.threads = threads;
  spec.seed = o.seed;
  // The training sample comes from the frames embed() keeps (active ranges).
  // Speed normalisation: each clip's scale over that active range, as embed() computes it.
  // Yaw smoothing: each clip's blended yaw rates over that range (embed() blends them alike).
  std::vector<std::uint32_t> frames, first;
  std::vector<double> scale;
  std::vector<std::vector<float>> yaw(clips.size());
  const std::uint32_t yaw_window = features::yaw_half_window(o.fps, spec.yaw_smoothing_seconds);
  std::size_t total = 0;
  for (const auto& c : clips) {
    const auto range = features::active_frames(c.features.values.data(), c.features.frames, o.fps, spec.trim);
    if (yaw_window > 0) {
      std::vector<float>& y = yaw[frames.size()];
      y.resize(range.size());
      features::blended_yaw_rates(c.features.values.data() + std::size_t{range.begin} * features::kFeatureDim,
                                  range.size(), yaw_window, y.data());
    }
    first.push_back(range.begin);
    frames.push_back(range.size());
    scale.push_back(spec.speed_normalize ? features::speed_scale(c.features.values.data() +
                                                                     std::size_t{range.begin} * features::kFeatureDim,
                                                                 range.size())
                                         : 1.0);
    total += range.size();
  }
  // A database with fewer frames than the sample trains on all of them.
  const std::size_t n = std::min<std::size_t>(o.sample_frames, total);
  const auto too_few = [&](int needed, const std::string& what, const std::string& option) {
    // The limit is --sample-frames when the clips hold more frames than it.
    if (n < total)
      return Status::FailedPrecondition("--sample-frames " + std::to_string(n) + " is too few training frames for " +
                                        std::to_string(needed) + " " + what + ": raise --sample-frames or lower " +
                                        option);
    return Status::FailedPrecondition("the clips hold " + std::to_string(n) + " training frames at " +
                                      std::to_string(o.fps).substr(0, 6) + " fps, too few for " + std::to_string(needed) +
                                      " " + what + ": import more clips, raise --fps or lower " + option);
  };
  if (method != EmbedMethod::kRaw && n <= static_cast<std::size_t>(o.dims)) return too_few(o.dims, "dims", "--dims");
  if (method == EmbedMethod::kIsomap && n <= static_cast<std::size_t>(o.neighbors))
    return too_few(o.neighbors, "Isomap neighbours", "--neighbors");
  auto sample = embed::sample_frames(frames, n, o.seed);
  if (!sample.ok()) return sample.status();
  std::vector<float> rows;
  rows.reserve(sample->size() * features::kFeatureDim);
  for (const auto& ref : *sample) {
    const std::size_t frame = std::size_t{first[ref.clip]} + ref.frame;
    const float* row = clips[ref.clip].features.values.data() + frame * features::kFeatureDim;
    rows.insert(rows.end(), row, row + features::kFeatureDim);
    if (spec.speed_normalize)
      features::apply_speed_scale(rows.data() + rows.size() - features::kFeatureDim, 1, scale[ref.clip]);
    if (yaw_window > 0) rows[rows.size() - features::kFeatureDim + features::kVelocityOffset + 1] = yaw[ref.clip][ref.frame];
  }
  // The discriminant part's classes: tag values held by at least 2 clips.
  std::map<std::string, std::uint32_t> class_size, label;
  for (const auto& c : clips)
    if (!c.klass.empty()) ++class_size[c.klass];
  for (const auto& [k, size] : class_size)
    if (size >= 2) label.emplace(k, static_cast<std::uint32_t>(label.size()));
  std::vector<EmbeddingModel::LabelledClip> labelled;
  if (o.discriminant_dims > 0 && label.size() >= 2) {
    for (const auto& c : clips) {
      auto it = label.find(c.klass);
      if (it != label.end()) labelled.push_back({c.features.values.data(), c.features.frames, it->second});
    }
    spec.discriminant.dims = o.discriminant_dims;
    spec.discriminant.weight = o.discriminant_weight;
    spec.discriminant.regularization = o.discriminant_regularization;
    spec.discriminant.tag = o.discriminant_tag;
  }
  auto model = EmbeddingModel::train(std::move(rows), sample->size(), spec, version, labelled);
  if (model.ok()) report.discriminant_clips = (*model)->discriminant() ? labelled.size() : 0;
  return model;
}

constexpr const char* kBuildCancelled = "build cancelled (the database is unchanged)";

Status embed_all(const EmbeddingModel& model, std::vector<ClipData>& clips, int threads,
                 const std::atomic<bool>* cancel) {
  std::atomic<std::size_t> next{0};
  std::vector<Status> errors(static_cast<std::size_t>(threads));
  auto worker = [&](int w) {
    for (std::size_t i; !cancel_requested(cancel) && (i = next.fetch_add(1)) < clips.size();) {
      auto e = model.embed(clips[i].features.values.data(), clips[i].features.frames);
      if (!e.ok()) {
        errors[static_cast<std::size_t>(w)] = e.status().WithContext("clip " + std::to_string(clips[i].id));
        return;
      }
      clips[i].embedded = std::move(e).value();
    }
  };
  run_worker_threads(threads, worker);  // the workers share one counter
  for (auto& s : errors) MOCAPDB_RETURN_IF_ERROR(s);
  if (cancel_requested(cancel)) return Status::Cancelled(kBuildCancelled);
  return Status::OK();
}

// Hub radii (BuildOptions::hub_neighbors): for every row, one index k-NN
// (the query path's bounds and cascade, LB_Kim from an endpoint table for
// DTW as in DatabaseImpl::run_query; the clip itself excluded), radius = the
// mean of its neighbours' distances. On `threads` threads; the rows are
// written in place, the fill is their median.
Status measure_hub_radii(const std::vector<ClipData>& clips, const distance::DistanceParams& dp,
                         std::uint32_t neighbors, int threads, const std::atomic<bool>* cancel,
                         index::DriIndex& dri) {
  if (neighbors == 0 || dri.rows.empty() || clips.empty()) return Status::OK();
  distance::SequenceSet set(clips.front().embedded.dims);
  std::unordered_map<ClipId, std::uint32_t> seq_of;
  for (const ClipData& c : clips) {
    const distance::SeqView v{c.embedded.values.data(), c.embedded.frames, c.embedded.dims};
    seq_of[c.id] = static_cast<std::uint32_t>(set.size());
    MOCAPDB_RETURN_IF_ERROR(set.checked_add(c.id, v, distance::summarize(v, dp)).WithContext("clip " + std::to_string(c.id)));
  }
  const index::RefColumns columns = index::make_ref_columns(dri);
  const bool endpoints_usable = dp.kind == distance::DistanceKind::kDtw;
  distance::EndpointTable endpoints(set.dims());
  std::vector<std::uint32_t> seq_of_row;  // row -> position in set
  for (const index::ClipRow& row : dri.rows) seq_of_row.push_back(seq_of.at(row.clip));
  if (endpoints_usable)
    for (const std::uint32_t pos : seq_of_row) endpoints.append(set.view(pos));
  std::vector<float> radius(dri.rows.size(), 0.0f);
  std::atomic<std::size_t> next{0};
  std::vector<Status> errors(static_cast<std::size_t>(std::max(threads, 1)));
  auto worker = [&](int w) {
    distance::Workspace ws;
    distance::CascadeCounters counters;
    for (std::size_t i; !cancel_requested(cancel) && (i = next.fetch_add(1)) < dri.rows.size();) {
      const index::ClipRow& row = dri.rows[i];
      const distance::SeqView q = set.view(seq_of.at(row.clip));
      const distance::Cascade cascade(set, q, dp,
                                      endpoints_usable ? distance::BoundCascade::kKeogh : distance::BoundCascade::kKimKeogh);
      const index::QueryDistance dist = [&](ClipId c, double abandon) {
        return cascade.evaluate(seq_of.at(c), abandon, ws, counters);
      };
      index::QueryOptions qo;
      qo.exclude = row.clip;
      qo.columns = &columns;
      if (endpoints_usable)  // as in run_query
        qo.row_lower_bound = [&](std::size_t r) { return cascade.endpoint_bound(endpoints, r, seq_of_row[r]); };
      // The row's d(r_j, clip) stand for the query's d(clip, r_j) (DTW's band
      // rule is symmetric, ERP and TWED are metrics).
      auto hits = index::knn_query(dri, row.ref_dist, neighbors, dist, qo, nullptr);
      if (!hits.ok()) {
        errors[static_cast<std::size_t>(w)] = hits.status();
        return;
      }
      double sum = 0;
      for (const index::Hit& h : *hits) sum += h.distance;
      radius[i] = hits->empty() ? 0.0f : static_cast<float>(sum / static_cast<double>(hits->size()));
    }
  };
  run_worker_threads(threads, worker);  // the workers share one counter
  for (auto& e : errors) MOCAPDB_RETURN_IF_ERROR(e.WithContext("hub radii"));
  if (cancel_requested(cancel)) return Status::Cancelled(kBuildCancelled);
  for (std::size_t i = 0; i < dri.rows.size(); ++i) dri.rows[i].hub_radius = radius[i];
  std::nth_element(radius.begin(), radius.begin() + static_cast<std::ptrdiff_t>(radius.size() / 2), radius.end());
  dri.hub_fill = radius[radius.size() / 2];
  dri.hub_neighbors = neighbors;
  return Status::OK();
}

Result<IndexState> build_index(const std::vector<ClipData>& clips, const BuildOptions& o,
                               const distance::DistanceParams& dp, std::uint32_t version, std::uint32_t model_version,
                               int threads, BuildReport& report) {
  IndexState s;
  s.version = version;
  s.model_version = model_version;
  s.kind = dp.kind;
  s.dparams = dp;
  std::unordered_map<ClipId, std::size_t> pos;
  std::vector<ClipId> ids;
  for (std::size_t i = 0; i < clips.size(); ++i) {
    pos[clips[i].id] = i;
    ids.push_back(clips[i].id);
  }
  auto view = [&](ClipId id) {
    const auto& e = clips[pos.at(id)].embedded;
    return distance::SeqView{e.values.data(), e.frames, e.dims};
  };
  // A cancel stops the index build at its next distance: the index code
  // (one thread, no resources but its own containers) is unwound by this
  // private exception, caught below.
  struct IndexBuildCancelled {};
  index::PairDistance pair = [&](ClipId a, ClipId b, double abandon) {
    if (cancel_requested(o.cancel)) throw IndexBuildCancelled{};
    thread_local distance::Workspace ws;
    return distance::compute(view(a), view(b), dp, abandon, ws);
  };
  index::DriParams p;
  p.references = std::min<std::uint32_t>(o.references, static_cast<std::uint32_t>(clips.size()));
  p.per_clip_refs = std::min(o.per_clip_refs, p.references);
  if (o.omega >= 0) p.omega = o.omega;
  p.seed = o.seed;
  try {
    auto dri = index::build_dri(ids, pair, p);
    if (!dri.ok()) return dri.status();
    s.dri = std::move(dri).value();
    report.slack = 0;
    if (!distance::is_metric(dp.kind)) {
      auto cal = index::calibrate_slack(s.dri, pair, o.recall_target);
      if (!cal.ok()) return cal.status();
      s.dri.params.slack = cal->slack;
      report.slack = cal->slack;
    }
  } catch (const IndexBuildCancelled&) {
    return Status::Cancelled(kBuildCancelled);
  }
  if (o.hub_neighbors > 0) {
    const double t_hubs = now();
    MOCAPDB_RETURN_IF_ERROR(measure_hub_radii(clips, dp, o.hub_neighbors, threads, o.cancel, s.dri));
    report.seconds_hubs = now() - t_hubs;
  }
  s.dri.hub_weight = o.hub_neighbors > 0 ? o.hub_weight : 0;
  for (const auto& r : s.dri.references) {
    RefSeq rs;
    rs.clip = r.clip;
    const auto& e = clips[pos.at(r.clip)].embedded;
    rs.frames = e.frames;
    rs.dims = e.dims;
    rs.values = e.values;
    s.refs.push_back(std::move(rs));
  }
  s.build_clip_count = clips.size();
  s.built_unix = static_cast<std::int64_t>(std::time(nullptr));
  return s;
}

}  // namespace

namespace {
// What a build reads from its snapshot and rewrites: the clip set (ids are
// never reused, so next_clip_id and clip_count name it), the model, the
// index and the embeddings. A commit that changed none of it (a tag, an
// empty write) lets the build land after it (a discriminant model learnt
// the snapshot's tags).
bool same_build_inputs(const StateRec& a, const StateRec& b) {
  return a.next_clip_id == b.next_clip_id && a.clip_count == b.clip_count && a.model_version == b.model_version &&
         a.index_version == b.index_version && a.embedding_epoch == b.embedding_epoch;
}
constexpr const char* kBuildInputsChanged = "clips were imported or removed, or another build landed, while building";
constexpr int kBuildAttempts = 3;
}  // namespace

Result<BuildReport> DatabaseImpl::build(const BuildOptions& o) {
  return out_of_memory_is_status("build", [&]() -> Result<BuildReport> {
    for (int attempt = 1;; ++attempt) {
      auto r = build_once(o);
      if (r.ok()) r->attempts = static_cast<std::uint32_t>(attempt);
      if (r.ok() || attempt == kBuildAttempts || r.status().code() != Status::Code::kAborted ||
          r.status().message().find(kBuildInputsChanged) == std::string::npos)
        return r;
    }
  });
}

Result<BuildReport> DatabaseImpl::build_once(const BuildOptions& o) {
  if (options_.read_only) return Status::FailedPrecondition("database opened read-only");
  MOCAPDB_RETURN_IF_ERROR(validate(o));
  auto method = parse_embed_method(o.method);
  if (!method.ok()) return method.status();
  auto kind = distance::parse_distance_name(o.distance);
  if (!kind.ok()) return kind.status();
  BuildReport report;
  StateRec state;
  std::vector<ClipData> clips;
  std::shared_ptr<const EmbeddingModel> mdl;
  bool new_model = false;
  bool distance_changed = false;
  bool index_damaged = false;  // the kept index's records fail to load (Corruption): rebuilt
  // The ERP term is measured with each new index; a kept index keeps its scale.
  const double erp_weight = *kind == distance::DistanceKind::kDtw ? o.erp_weight : 0.0;
  double kept_erp_scale = 0;
  {
    auto txn = env_->begin_read();
    if (!txn.ok()) return txn.status();
    auto sb = txn->get(t(*txn).meta, kMetaState);
    if (!sb.ok()) return sb.status();
    auto st = decode_state(*sb);
    if (!st.ok()) return st.status();
    state = *st;
    if (state.clip_count == 0) return Status::FailedPrecondition("the database holds no clips: import first");
    new_model = state.model_version == 0 || o.retrain;
    if (o.index_only && state.model_version == 0)
      return Status::FailedPrecondition("--index-only needs a model: run build first");
    if (!new_model) {
      auto m = model(*txn, state.model_version);
      if (!m.ok()) return m.status();
      mdl = *m;
    }
    // An index measured under another distance or band than this build's
    // would not serve the database's queries (they fall back to the exact
    // scan): rebuild it with the model. A header that does not load is
    // rebuilt too (as --reindex would: write_index replaces every record).
    if (!new_model && state.index_version != 0 && !o.skip_index && !o.reindex && !o.index_only) {
      IndexState header;
      const Status header_loaded = load_index_header(*txn, t(*txn), header);
      // The state names an index: a header missing is damage as much as one failing to decode.
      index_damaged = header_loaded.IsCorruption() || header_loaded.IsNotFound();
      if (!header_loaded.ok() && !index_damaged) return header_loaded;
      distance_changed = !header_loaded.ok() || header.kind != *kind ||
                         (*kind == distance::DistanceKind::kDtw &&
                          (header.dparams.band != o.band || header.dparams.erp_weight != erp_weight ||
                           (erp_weight > 0 && !(header.dparams.erp_scale > 0))));
      if (!distance_changed) kept_erp_scale = header.dparams.erp_scale;
    }
    // Damage a build cannot mend is refused rather than built around (queries
    // would still fail on it); a damaged kept index is rebuilt below.
    if (auto listed = clips_in(*txn, {}); !listed.ok())
      return listed.status().WithContext(
          "build (verify lists every damaged record; salvage writes the intact clips into a new file)");
    if (!new_model && state.index_version != 0 && !o.skip_index && !o.reindex && !o.index_only && !distance_changed) {
      IndexState full;
      Status loaded = load_index_full(*txn, t(*txn), full);
      if (loaded.IsCorruption()) {
        index_damaged = true;
      } else if (!loaded.ok()) {
        return loaded;
      }
    }
    double fps = new_model ? o.fps : mdl->spec().features.fps;
    MOCAPDB_RETURN_IF_ERROR(load_features(*txn, t(*txn), fps, clips));
    const auto keys = o.discriminant_tag == "none" ? std::vector<std::string>{} : split_tag_keys(o.discriminant_tag);
    if (new_model && o.discriminant_dims > 0 && !keys.empty())
      MOCAPDB_RETURN_IF_ERROR(load_classes(*txn, t(*txn), keys, clips));
  }
  if (cancel_requested(o.cancel)) return Status::Cancelled(kBuildCancelled);
  const double t0 = now();
  if (new_model) {
    auto m = train_model(clips, o, *method, state.model_version + 1, threads(), report);
    if (!m.ok()) return m.status();
    mdl = *m;
  }
  if (const auto* lda = mdl->discriminant()) {  // the new model's, or the kept one's
    report.discriminant_dims = static_cast<std::uint32_t>(lda->dims());
    report.discriminant_classes = mdl->spec().discriminant.classes;
    report.discriminant_tag = mdl->spec().discriminant.tag;
  }
  const double t1 = now();
  if (cancel_requested(o.cancel)) return Status::Cancelled(kBuildCancelled);
  MOCAPDB_RETURN_IF_ERROR(embed_all(*mdl, clips, threads(), o.cancel));
  const double t2 = now();
  ParamsRec params;
  params.distance = static_cast<std::uint8_t>(*kind);
  params.band = o.band;
  bool want_index = !o.skip_index && (new_model || o.reindex || o.index_only || state.index_version == 0 ||
                                      distance_changed || index_damaged);
  report.index_damaged = index_damaged;
  if (!want_index && !o.skip_index && state.index_version != 0) {
    // A kept index holds distances between the stored embeddings: if this
    // build embeds any clip otherwise (features recomputed, or a build of
    // other code under the same model), its bounds no longer hold.
    auto txn = env_->begin_read();
    if (!txn.ok()) return txn.status();
    auto changed = embeddings_differ(*txn, t(*txn), clips);
    if (!changed.ok()) return changed.status();
    if (*changed) want_index = true, report.index_stale = true;
  }
  if (erp_weight > 0) {
    params.erp_weight = erp_weight;
    if (want_index || !(kept_erp_scale > 0)) {
      std::vector<distance::SeqView> views;
      views.reserve(clips.size());
      for (const auto& c : clips) views.push_back({c.embedded.values.data(), c.embedded.frames, c.embedded.dims});
      params.erp_scale = distance::erp_scale_for(views, o.band);
    } else {
      params.erp_scale = kept_erp_scale;
    }
    report.erp_scale = params.erp_scale;
  }
  distance::DistanceParams dp = to_distance_params(params);
  std::optional<IndexState> idx;
  if (want_index) {
    auto built = build_index(clips, o, dp, state.index_version + 1, mdl->version(), threads(), report);
    if (built.status().code() == Status::Code::kCancelled) return built.status();
    if (!built.ok()) return built.status().WithContext("index");
    idx = std::move(built).value();
  }
  const double t3 = now();
  Status written = write_with_state([&](storage::WriteTxn& txn, StateRec& s) -> Status {
    // The last moment a cancel takes effect: this transaction is the build's only write.
    if (cancel_requested(o.cancel)) return Status::Cancelled(kBuildCancelled);
    if (!same_build_inputs(s, state))
      return Status::Aborted(std::string(kBuildInputsChanged) + " (" + std::to_string(kBuildAttempts) +
                             " attempts); run build again");
    // Older builds must refuse the file rather than drop a model part they
    // do not know (format.h).
    const std::uint32_t need = format_needed(*mdl, params);
    if (need != 0) {
      auto f = txn.get(t().meta, kMetaFormat);
      if (!f.ok()) return f.status();
      auto v = decode_format(*f);
      if (!v.ok()) return v.status();
      if (need > kFormatSealed && *v < kFormatSealed) {  // the marks after 3 each need sealed records
        const bool speed = mdl->spec().speed_normalize, erp = params.erp_weight > 0,
                   yaw = mdl->spec().yaw_smoothing_seconds > 0;
        std::string what, off;
        const auto add = [&](bool on, const char* name, const char* flag) {
          if (!on) return;
          what += (what.empty() ? "" : ", ") + std::string(name);
          off += (off.empty() ? "" : " ") + std::string(flag);
        };
        add(speed, "a model with speed normalisation", "--speed-normalize false");
        add(erp, "a DTW distance with an ERP term", "--erp-weight 0");
        add(yaw, "a model with yaw smoothing", "--yaw-smoothing 0");
        return Status::FailedPrecondition("this file is format " + std::to_string(*v) +
                                          " (written by an older build): " + what + " marks it format " +
                                          std::to_string(need) +
                                          ", which needs sealed records; run `mocapdb upgrade` first, or build with " +
                                          off);
      }
      if (*v < need) MOCAPDB_RETURN_IF_ERROR(txn.put(t().meta, kMetaFormat, encode_format(need)));
    }
    if (new_model) {
      MOCAPDB_RETURN_IF_ERROR(txn.put(t().models, storage::encode_u32(mdl->version()), mdl->encode()));
      s.model_version = mdl->version();
    }
    MOCAPDB_RETURN_IF_ERROR(txn.put(t().meta, kMetaParams, encode_params(params)));
    ++s.embedding_epoch;  // every embedding is rewritten below (even under the same model version)
    for (const auto& c : clips) {
      std::string key = storage::encode_u64(c.id);
      if (c.features_recomputed) MOCAPDB_RETURN_IF_ERROR(txn.put(t().features, key, encode_features(c.features)));
      FramesRec rec;
      rec.frames = c.embedded.frames;
      rec.dims = c.embedded.dims;
      rec.model_version = mdl->version();
      rec.residual_mean = c.embedded.residual_mean;
      rec.residual_max = c.embedded.residual_max;
      rec.trim_begin = c.embedded.trim_begin;
      rec.values = c.embedded.values;
      MOCAPDB_RETURN_IF_ERROR(txn.put(t().embeddings, key, encode_embedding(rec)));
    }
    if (idx) {
      MOCAPDB_RETURN_IF_ERROR(write_index(txn, t(), *idx));
      s.index_version = idx->version;
      s.clips_since_index = 0;
    } else if (new_model || o.skip_index) {
      // An index over another model's embeddings would answer wrongly: drop it.
      for (auto table : {t().refdist, t().far, t().near, t().refseq, t().index}) MOCAPDB_RETURN_IF_ERROR(txn.clear(table));
      s.index_version = 0;
    }
    return Status::OK();
  });
  MOCAPDB_RETURN_IF_ERROR(written);
  report.model_version = mdl->version();
  report.index_version = idx ? idx->version : 0;
  report.training_frames = new_model ? mdl->training_rows() : 0;
  report.clips_embedded = clips.size();
  report.references = idx ? idx->dri.references.size() : 0;
  report.seconds_train = t1 - t0;
  report.seconds_embed = t2 - t1;
  report.seconds_index = t3 - t2;
  if (mdl->isomap())
    report.eigenvalues.assign(mdl->isomap()->eigenvalues().begin(), mdl->isomap()->eigenvalues().end());
  return report;
}

}  // namespace mocapdb::db
