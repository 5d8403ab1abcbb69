// bench_quality: leave-one-out retrieval quality of many configurations in
// one process. Features are computed once per feature configuration; every
// variant then trains the real embedding model (db::EmbeddingModel: the
// standardisation + Isomap/PCA code the database uses), embeds every clip,
// and ranks all other clips with the real distance (distance::naive_knn_scan,
// the exact full ranking `mocapdb eval` uses for mAP).
//
//   bench_quality [--data DIR] [--threads T] [--classes] [--root-motion] [--relations] [--hub] [--holdout]
//                 [--holdout-styles S,S,...] [--folds K] [--expand] VARIANT...
//   VARIANT = "name key=value key=value ..."   (keys below, defaults = the
//             database defaults)
//
// Keys: method (isomap|pca|raw), dims, k (Isomap neighbours), n (training
// frames), seed, fps, pos / ang / vel (group weights), root (root slots),
// dist (dtw|erp|twed|euclidean), band, erpw (DTW's ERP term weight, 0 = plain DTW;
// the default 0.5, its scale measured on each ranked set), norm (none|len: divide the distance by
// sqrt(n + m), a per-pair constant, evaluated on the ranking); trim / margin /
// minframes (features::IdleTrimOptions, applied to every clip before training
// and embedding); deriv (w: append w x the central difference of each
// embedded dimension); speednorm (1, the default: pose velocities divided
// by their median norm over the clip, features/speed_norm.h; 0 = off); yawsmooth (seconds, 1 the default:
// the root's yaw rate blended with its mean over +- that, features/yaw_smoothing.h; 0 = off); whiten (alpha: embedded dimension j scaled by
// std_j^-alpha); joint-weight factors wrist, elbow, shoulder, ankle,
// knee, hip, eff (wrists + ankles), head (head + neck), chest, arms, legs
// (multiplied into FeatureOptions::joint_weights); relational features
// (features/relational.h, round 4): rel (weight of every subset), reldist,
// relheight, reloff, relflex (one subset's weight), relvel (weight of the
// velocities of the weighted subsets, or of all when no subset is), relpath
// (1: take the relational path even with every weight 0, a check that it
// equals the plain one), relsig (tau: soft booleans), relpost (1: append
// after the PCA), relpca (with relpost: own PCA to this many dims),
// relperdim (1: one scale per relation). Each subset is standardised like a feature group
// (its RMS standard deviation), appended to the standardised 144-dim row and
// reduced by the same PCA code (embed::PcaModel) as the database's; pos=0
// with rel=w replaces the positions group by the relations.
// trim defaults to 0.5, the database default (trim=0 turns it off).
//
// --hub (round 5): rank every clip against every other, then also score each
// hub-reduction re-ranking of the plain ranking (hub_sweep(): CSLS, local
// scaling, mutual proximity; neighbourhoods exclude the query), with the
// depth in the plain ranking each re-ranked top-10 comes from.
//
// --holdout: bench/holdout_styles.sh's instrument on the exact ranking
// (styles angry / happy / old / proud / tired of dataset-1 and active of
// dataset-2 are neither trained on nor stored; each is a query against the
// rest, relevant = same content): P@1 / P@10 overall and per dataset.
//
// --hub with --holdout (round 15): the same schemes on the held-out
// queries, the kept clips' rows (holdout_rankings) giving the neighbourhoods.
//
// --fuse (round 15; with or without --holdout): each query's full ranking
// re-ranked by the plain distance plus a weighted distance between clip
// descriptors of the embedded sequences (fuse_sweep()).
//
// --expand (round 9; with or without --holdout): query expansion in
// distance space, scored like the plain ranking (expand_sweep(): q's m
// nearest stored clips as extra queries, distances or ranks fused).
//
// --folds K (K >= 2, variants with lda, not with --holdout): K-fold
// cross-validation of the LDA: clip i in fold i % K, each fold's queries
// rank every other clip under an LDA trained on the other folds (so the
// relevant clips of the query's fold are left out of its training too: a
// little pessimistic against the database, whose part is trained on every
// stored clip); the PCA part stays trained on all clips.
//
// Relevance and metrics follow `mocapdb eval --tag dataset,content --k 10`:
// queries are the Bandai clips (class = dataset/content from the file name
// dataset-{dataset}_{content}_{style}_{id}); CMU clips stay in the database
// as unlabelled distractors; classes with one clip are not queried; "large"
// = queries whose class has at least 10 other clips. Only the exact ranking
// is measured here (the index path's recall and time come from `mocapdb
// eval`).
#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include "mocapdb/options.h"
#include "engine/db/embedding_model.h"
#include "engine/distance/band.h"
#include "engine/distance/distance.h"
#include "engine/distance/metric_distances.h"
#include "engine/distance/scan.h"
#include "engine/distance/sequence_set.h"
#include "engine/embed/pca.h"
#include "engine/embed/sampling.h"
#include "engine/features/features.h"
#include "engine/features/idle_trim.h"
#include "engine/features/speed_norm.h"
#include "engine/features/yaw_smoothing.h"
#include "engine/features/relational.h"
#include "engine/io/motion_reader.h"
#include "engine/skeleton/joint_mapping.h"

namespace mocapdb::bench {
namespace {

namespace fs = std::filesystem;
using features::kFeatureDim;

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

// The database default distance (mocapdb/options.h BuildOptions: DTW, band
// 0.1, the ERP term; its scale is measured per set, with_erp_scale()).
distance::DistanceParams database_distance() {
  distance::DistanceParams p;
  const BuildOptions defaults;
  p.band = defaults.band;
  p.erp_weight = defaults.erp_weight;
  return p;
}

struct Variant {
  std::string name;
  std::string method = "pca";
  int dims = 16, neighbors = 10;
  std::size_t sample = 3000;
  std::uint64_t seed = 1;
  features::FeatureOptions features;
  distance::DistanceParams distance = database_distance();
  bool length_norm = false;
  bool train_half = false;  // train on the even-numbered clips only (the odd ones are "unseen")
  double yaw_smoothing = 1.0;  // seconds (features/yaw_smoothing.h, the database default); 0 = off
  int center = 0;  // experiment: subtract each clip's mean of 1 positions, 2 angles, 3 both (root slots kept)
  features::IdleTrimOptions trim = {0.5f, 0.3, 8};  // idle trimming of every clip (training and embedding alike)
  double derivative = 0;  // experiment: append derivative * central difference of each embedded dimension
  double step_penalty = -1;  // experiment (round 9): >= 0 ranks by DTW with this x (mean frame variance) per non-diagonal step
  int context = 0;        // experiment (round 9): append context_weight * (x[t -/+ context] - x[t]) per dimension
  double context_weight = 1;
  bool speed_norm = true;  // divide each clip's pose velocities by their median norm (the database default since Round 12)
  std::array<float, features::kRelationalSubsets> rel{};  // relational subset weights (0 = off)
  float rel_vel = 0;       // weight of the relational velocities
  bool rel_path = false;   // force the relational path (check: all weights 0 == the plain path)
  float rel_sigmoid = 0;   // > 0: relational values as soft booleans, sigmoid((x - threshold) / tau)
  bool rel_post = false;   // append the standardised relations after the PCA instead of before it
  int rel_pca = 0;         // with rel_post: reduce the relations by their own PCA to this many dims (0 = all)
  bool rel_per_dim = false;  // each relation scaled by its own standard deviation, not its subset's RMS
  int lda = 0;            // experiment: > 0 = project the embedded frames on this many LDA directions
  double lda_reg = 0.1;   // LDA: within-class scatter + lda_reg * trace / D * I
  double lda_pow = 0;     // LDA: direction i scaled by eigenvalue_i^lda_pow
  bool lda_balanced = false;  // LDA: every class weighted alike (not by frames)
  bool lda_content = false;  // LDA: class = content alone (not dataset/content)
  bool lda_raw = false;   // LDA: fitted on (and applied to) the raw standardised 144-dim rows
  double lda_mix = 0;     // LDA: > 0 = keep the embedded frame and append lda_mix x its LDA projection
  double whiten = 0;  // experiment: embedded dimension j scaled by std_j^-whiten (std over the training clips)
  bool relational() const {
    return rel_path || rel_vel > 0 || std::any_of(rel.begin(), rel.end(), [](float w) { return w > 0; });
  }
};

struct Clip {
  std::string name;
  std::string dataset, klass;  // klass = "dataset/content", "" for CMU
  std::string style, content;
  bool held_out = false;  // --holdout: a style the database and the model never see
  features::ClipFeatures features;
  std::vector<float> relational;  // frames x kRelationalRowDim (features/relational.h)
};

// Runs fn(i) for i in [0, n) on `threads` threads.
template <typename Fn>
void parallel_for(std::size_t n, int threads, Fn fn) {
  std::atomic<std::size_t> next{0};
  auto worker = [&] {
    for (std::size_t i; (i = next.fetch_add(1)) < n;) fn(i);
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
}

std::vector<fs::path> motion_files(const fs::path& root) {
  std::vector<fs::path> files;
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file() && io::is_motion_file(e.path())) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  return files;
}

// --holdout's styles (--holdout-styles a,b,...: these instead, in both
// datasets; e.g. childish,chimpira,feminine,giant,musical,normal holds out
// dataset-2's normal takes against a database of active ones).
std::vector<std::string> g_holdout_styles;

void label(Clip& c) {
  std::vector<std::string> parts;
  std::stringstream ss(c.name);
  for (std::string p; std::getline(ss, p, '_');) parts.push_back(p);
  if (parts.size() == 4 && parts[0].rfind("dataset-", 0) == 0) {
    c.dataset = parts[0];
    c.klass = parts[0] + "/" + parts[1];
    c.style = parts[2];
    c.content = parts[1];
    // bench/holdout_styles.sh's split
    static const std::vector<std::string> kHeldOutDataset1 = {"angry", "happy", "old", "proud", "tired"};
    if (!g_holdout_styles.empty())
      c.held_out = std::find(g_holdout_styles.begin(), g_holdout_styles.end(), c.style) != g_holdout_styles.end();
    else
      c.held_out = c.dataset == "dataset-1" ? std::find(kHeldOutDataset1.begin(), kHeldOutDataset1.end(), c.style) !=
                                                  kHeldOutDataset1.end()
                                            : c.style == "active";
  }
}

std::vector<Clip> load(const std::vector<fs::path>& files, const features::FeatureOptions& fo, int threads) {
  std::vector<Clip> clips(files.size());
  std::vector<std::string> errors(files.size());
  parallel_for(files.size(), threads, [&](std::size_t i) {
    clips[i].name = files[i].stem().string();
    label(clips[i]);
    auto m = io::read_motion_file(files[i]);
    if (!m.ok()) return void(errors[i] = m.status().ToString());
    auto mapping = skeleton::map_to_canonical(*m, files[i].string());
    if (!mapping.ok()) return void(errors[i] = mapping.status().ToString());
    auto f = features::compute_features(*m, *mapping, fo);
    if (!f.ok()) return void(errors[i] = f.status().ToString());
    clips[i].features = std::move(f).value();
    const auto& cf = clips[i].features;
    clips[i].relational.resize(std::size_t{cf.frames} * features::kRelationalRowDim);
    features::relational_rows(cf.values.data(), cf.frames, fo.fps, clips[i].relational.data());
  });
  for (std::size_t i = 0; i < files.size(); ++i)
    if (!errors[i].empty()) std::fprintf(stderr, "skip %s: %s\n", files[i].c_str(), errors[i].c_str());
  std::erase_if(clips, [](const Clip& c) { return c.features.frames == 0; });
  return clips;
}

void center_clip(Clip& c, int groups) {
  for (int g = 0; g < 2; ++g) {
    if (!(groups & (1 << g))) continue;
    for (int i = g * features::kGroupDim + 3; i < (g + 1) * features::kGroupDim; ++i) {
      double mean = 0;
      for (std::uint32_t t = 0; t < c.features.frames; ++t) mean += c.features.values[std::size_t{t} * kFeatureDim + i];
      mean /= c.features.frames;
      for (std::uint32_t t = 0; t < c.features.frames; ++t)
        c.features.values[std::size_t{t} * kFeatureDim + i] -= static_cast<float>(mean);
    }
  }
}

void trim_clip(Clip& c, const features::IdleTrimOptions& trim, double fps) {
  const auto r = features::active_frames(c.features.values.data(), c.features.frames, fps, trim);
  if (r.begin == 0 && r.end == c.features.frames) return;
  std::vector<float> kept(c.features.values.begin() + std::ptrdiff_t{r.begin} * kFeatureDim,
                          c.features.values.begin() + std::ptrdiff_t{r.end} * kFeatureDim);
  c.features.values = std::move(kept);
  c.features.frames = r.size();
  constexpr int kR = features::kRelationalRowDim;
  c.relational = std::vector<float>(c.relational.begin() + std::ptrdiff_t{r.begin} * kR,
                                    c.relational.begin() + std::ptrdiff_t{r.end} * kR);
}

void speed_normalise(Clip& c) {  // the engine's (features/speed_norm.h), as embed() applies it
  features::apply_speed_scale(c.features.values.data(), c.features.frames,
                              features::speed_scale(c.features.values.data(), c.features.frames));
}

// Appends w * (x[t+1] - x[t-1]) / 2 (one-sided at the ends) per dimension.
db::Embedded with_derivative(const db::Embedded& e, double w) {
  db::Embedded out;
  out.frames = e.frames;
  out.dims = 2 * e.dims;
  out.values.resize(std::size_t{out.frames} * out.dims);
  for (std::uint32_t t = 0; t < e.frames; ++t) {
    const std::uint32_t lo = t > 0 ? t - 1 : 0, hi = t + 1 < e.frames ? t + 1 : e.frames - 1;
    const double span = hi > lo ? static_cast<double>(hi - lo) : 1.0;
    for (std::uint32_t d = 0; d < e.dims; ++d) {
      out.values[std::size_t{t} * out.dims + d] = e.values[std::size_t{t} * e.dims + d];
      out.values[std::size_t{t} * out.dims + e.dims + d] = static_cast<float>(
          w * (e.values[std::size_t{hi} * e.dims + d] - e.values[std::size_t{lo} * e.dims + d]) / span);
    }
  }
  return out;
}

// Appends w * (x[t - k] - x[t]) and w * (x[t + k] - x[t]) per dimension
// (clamped at the ends): a shapeDTW-style local-shape descriptor.
db::Embedded with_context(const db::Embedded& e, int k, double w) {
  db::Embedded out;
  out.frames = e.frames;
  out.dims = 3 * e.dims;
  out.values.resize(std::size_t{out.frames} * out.dims);
  const auto at = [&](std::int64_t t, std::uint32_t d) {
    t = std::clamp<std::int64_t>(t, 0, std::int64_t{e.frames} - 1);
    return e.values[static_cast<std::size_t>(t) * e.dims + d];
  };
  for (std::uint32_t t = 0; t < e.frames; ++t)
    for (std::uint32_t d = 0; d < e.dims; ++d) {
      float* row = out.values.data() + std::size_t{t} * out.dims;
      const float x = at(t, d);
      row[d] = x;
      row[e.dims + d] = static_cast<float>(w * (at(std::int64_t{t} - k, d) - x));
      row[2 * e.dims + d] = static_cast<float>(w * (at(std::int64_t{t} + k, d) - x));
    }
  return out;
}

// Joint-weight shorthands: one key multiplies the weights of several joints.
bool apply_joint_key(const std::string& key, float x, features::FeatureOptions* f) {
  using J = skeleton::CanonicalJoint;
  static const std::map<std::string, std::vector<J>> kGroups = {
      {"wrist", {J::kLeftWrist, J::kRightWrist}},
      {"elbow", {J::kLeftElbow, J::kRightElbow}},
      {"shoulder", {J::kLeftShoulder, J::kRightShoulder}},
      {"ankle", {J::kLeftAnkle, J::kRightAnkle}},
      {"knee", {J::kLeftKnee, J::kRightKnee}},
      {"hip", {J::kLeftHip, J::kRightHip}},
      {"eff", {J::kLeftWrist, J::kRightWrist, J::kLeftAnkle, J::kRightAnkle}},
      {"head", {J::kHead, J::kNeck}},
      {"chest", {J::kChest}},
      {"arms", {J::kLeftShoulder, J::kLeftElbow, J::kLeftWrist, J::kRightShoulder, J::kRightElbow, J::kRightWrist}},
      {"legs", {J::kLeftHip, J::kLeftKnee, J::kLeftAnkle, J::kRightHip, J::kRightKnee, J::kRightAnkle}},
  };
  auto it = kGroups.find(key);
  if (it == kGroups.end()) return false;
  for (J j : it->second) f->joint_weights[static_cast<std::size_t>(skeleton::index_of(j))] *= x;
  return true;
}

Result<std::shared_ptr<const db::EmbeddingModel>> train(const std::vector<Clip>& clips, const Variant& v,
                                                        int threads, bool holdout) {
  std::vector<std::uint32_t> frames;
  std::vector<std::size_t> used;
  for (std::size_t i = 0; i < clips.size(); ++i) {
    if ((v.train_half && i % 2) || (holdout && clips[i].held_out)) continue;
    frames.push_back(clips[i].features.frames);
    used.push_back(i);
  }
  auto sample = embed::sample_frames(frames, v.sample, v.seed);
  if (!sample.ok()) return sample.status();
  std::vector<float> rows;
  rows.reserve(sample->size() * kFeatureDim);
  for (const auto& ref : *sample) {
    const float* row = clips[used[ref.clip]].features.values.data() + std::size_t{ref.frame} * kFeatureDim;
    rows.insert(rows.end(), row, row + kFeatureDim);
  }
  db::EmbeddingModel::TrainSpec spec;
  auto method = db::parse_embed_method(v.method);
  if (!method.ok()) return method.status();
  spec.method = *method;
  spec.features = v.features;
  spec.neighbors = v.neighbors;
  spec.dims = v.dims;
  spec.threads = threads;
  spec.seed = v.seed;
  return db::EmbeddingModel::train(std::move(rows), sample->size(), spec, 1);
}

// The relational path: [standardised 144-dim row | standardised relational
// row] -> PCA. The 144-dim part uses the database's FeatureStats; each
// relational subset (values, and separately velocities) gets its own mean per
// dimension and one scale, its RMS standard deviation, times its weight.
constexpr int kExtendedDim = kFeatureDim + features::kRelationalRowDim;

// Soft booleans in Müller et al.'s spirit: fixed physical thresholds (body
// heights; cosines for flexion), "hands close", "hand near the face", "hand
// above the head / shoulder / hip", "foot lifted", "hand in front", "arm
// out", "elbow / knee bent", with width tau (heights; 5 tau for cosines).
constexpr float kSoftThreshold[features::kRelationalDim] = {
    0.15f, 0.15f, 0.15f, 0.15f, 0.15f, 0.12f, 0.12f, 0.2f, 0.3f, 0.3f,  // distances
    0, 0, 0, 0, 0, 0, 0.03f, 0.03f,                                      // heights
    0.15f, 0.15f, 0.2f, 0.2f,                                            // offsets
    0.5f, 0.5f, 0.5f, 0.5f};                                             // flexion (cos)

void soft_booleans(float tau, float* values) {
  if (tau <= 0) return;
  for (int i = 0; i < features::kRelationalDim; ++i) {
    const double width = i >= features::subset_range(features::RelationalSubset::kFlexion).begin ? 5.0 * tau : tau;
    values[i] = static_cast<float>(1.0 / (1.0 + std::exp(-(values[i] - kSoftThreshold[i]) / width)));
  }
}

struct RelationalModel {
  features::FeatureStats stats;
  std::array<float, features::kRelationalRowDim> mean{}, inv_scale{};
  std::optional<embed::PcaModel> pca;
  float tau = 0;
  // rel_post: pca reduces the 144-dim part only; the relational part is
  // appended after it, through rel_pca when set.
  bool post = false;
  std::optional<embed::PcaModel> rel_pca;
  std::uint32_t dims() const {
    if (!post) return static_cast<std::uint32_t>(pca->dims());
    return static_cast<std::uint32_t>(pca->dims() + (rel_pca ? rel_pca->dims() : features::kRelationalRowDim));
  }

  void extended_rows(const Clip& c, std::size_t first, std::size_t count, float* out) const {
    for (std::size_t t = first; t < first + count; ++t, out += kExtendedDim) {
      const float* raw = c.features.values.data() + t * kFeatureDim;
      const float* rel = c.relational.data() + t * features::kRelationalRowDim;
      for (int i = 0; i < kFeatureDim; ++i) out[i] = (raw[i] - stats.mean[i]) * stats.inv_scale[i];
      std::array<float, features::kRelationalRowDim> r;
      std::copy_n(rel, r.size(), r.begin());
      soft_booleans(tau, r.data());
      for (int i = 0; i < features::kRelationalRowDim; ++i) out[kFeatureDim + i] = (r[i] - mean[i]) * inv_scale[i];
    }
  }
};

// Fits mean / inv_scale of the relational part on n rows of kExtendedDim
// whose relational part is still raw.
void fit_relational(const std::vector<float>& rows, std::size_t n, const Variant& v, RelationalModel* m) {
  constexpr int kR = features::kRelationalRowDim;
  std::array<double, kR> sum{}, sum_sq{};
  for (std::size_t r = 0; r < n; ++r)
    for (int i = 0; i < kR; ++i) sum[i] += rows[r * kExtendedDim + kFeatureDim + i];
  for (int i = 0; i < kR; ++i) m->mean[i] = static_cast<float>(sum[i] / static_cast<double>(n));
  for (std::size_t r = 0; r < n; ++r)
    for (int i = 0; i < kR; ++i) {
      const double d = rows[r * kExtendedDim + kFeatureDim + i] - double{m->mean[i]};
      sum_sq[i] += d * d;
    }
  const bool any_value = std::any_of(v.rel.begin(), v.rel.end(), [](float w) { return w > 0; });
  for (int s = 0; s < features::kRelationalSubsets; ++s) {
    const auto range = features::subset_range(static_cast<features::RelationalSubset>(s));
    for (int part = 0; part < 2; ++part) {
      const int offset = part * features::kRelationalDim;
      const float w = part == 0 ? v.rel[s] : (v.rel[s] > 0 || !any_value ? v.rel_vel : 0.0f);
      double variance = 0;
      for (int i = range.begin; i < range.end; ++i) variance += sum_sq[offset + i] / static_cast<double>(n);
      const double rms = std::sqrt(variance / (range.end - range.begin));
      for (int i = range.begin; i < range.end; ++i) {
        const double scale = v.rel_per_dim ? std::sqrt(sum_sq[offset + i] / static_cast<double>(n)) : rms;
        m->inv_scale[offset + i] = static_cast<float>(scale > 1e-12 ? w / scale : w);
      }
    }
  }
}

Result<std::shared_ptr<const RelationalModel>> train_relational(const std::vector<Clip>& clips, const Variant& v) {
  std::vector<std::uint32_t> frames;
  std::vector<std::size_t> used;
  for (std::size_t i = 0; i < clips.size(); ++i) {
    if (v.train_half && i % 2) continue;
    frames.push_back(clips[i].features.frames);
    used.push_back(i);
  }
  auto sample = embed::sample_frames(frames, v.sample, v.seed);
  if (!sample.ok()) return sample.status();
  const std::size_t n = sample->size();
  std::vector<float> raw;
  raw.reserve(n * kFeatureDim);
  for (const auto& ref : *sample) {
    const float* row = clips[used[ref.clip]].features.values.data() + std::size_t{ref.frame} * kFeatureDim;
    raw.insert(raw.end(), row, row + kFeatureDim);
  }
  auto m = std::make_shared<RelationalModel>();
  m->tau = v.rel_sigmoid;
  m->stats = features::fit_feature_stats(raw.data(), n, v.features);
  std::vector<float> rows(n * kExtendedDim);
  for (std::size_t r = 0; r < n; ++r) {
    const auto& ref = (*sample)[r];
    const Clip& c = clips[used[ref.clip]];
    std::copy_n(c.features.values.data() + std::size_t{ref.frame} * kFeatureDim, kFeatureDim, &rows[r * kExtendedDim]);
    std::copy_n(c.relational.data() + std::size_t{ref.frame} * features::kRelationalRowDim,
                features::kRelationalRowDim, &rows[r * kExtendedDim + kFeatureDim]);
    soft_booleans(v.rel_sigmoid, &rows[r * kExtendedDim + kFeatureDim]);
  }
  fit_relational(rows, n, v, m.get());
  for (std::size_t r = 0; r < n; ++r) {
    float* row = &rows[r * kExtendedDim];
    for (int i = 0; i < kFeatureDim; ++i) row[i] = (row[i] - m->stats.mean[i]) * m->stats.inv_scale[i];
    for (int i = 0; i < features::kRelationalRowDim; ++i)
      row[kFeatureDim + i] = (row[kFeatureDim + i] - m->mean[i]) * m->inv_scale[i];
  }
  m->post = v.rel_post;
  if (m->post) {
    std::vector<float> base(n * kFeatureDim), rel(n * features::kRelationalRowDim);
    for (std::size_t r = 0; r < n; ++r) {
      std::copy_n(&rows[r * kExtendedDim], kFeatureDim, &base[r * kFeatureDim]);
      std::copy_n(&rows[r * kExtendedDim + kFeatureDim], features::kRelationalRowDim,
                  &rel[r * features::kRelationalRowDim]);
    }
    auto pca = embed::PcaModel::train(base.data(), n, kFeatureDim, v.dims);
    if (!pca.ok()) return pca.status();
    m->pca.emplace(std::move(pca).value());
    if (v.rel_pca > 0) {
      auto rp = embed::PcaModel::train(rel.data(), n, features::kRelationalRowDim, v.rel_pca);
      if (!rp.ok()) return rp.status();
      m->rel_pca.emplace(std::move(rp).value());
    }
    return std::shared_ptr<const RelationalModel>(std::move(m));
  }
  auto pca = embed::PcaModel::train(rows.data(), n, kExtendedDim, v.dims);
  if (!pca.ok()) return pca.status();
  m->pca.emplace(std::move(pca).value());
  return std::shared_ptr<const RelationalModel>(std::move(m));
}

Result<db::Embedded> embed_relational(const RelationalModel& m, const Clip& c) {
  db::Embedded e;
  e.frames = c.features.frames;
  e.dims = m.dims();
  std::vector<float> rows(std::size_t{e.frames} * kExtendedDim);
  m.extended_rows(c, 0, e.frames, rows.data());
  e.values.assign(std::size_t{e.frames} * e.dims, 0.f);
  if (!m.post) {
    MOCAPDB_RETURN_IF_ERROR(m.pca->extend(rows.data(), e.frames, e.values.data()));
    return e;
  }
  constexpr int kR = features::kRelationalRowDim;
  const std::size_t d = m.pca->dims(), rd = e.dims - d;
  std::vector<float> base(std::size_t{e.frames} * kFeatureDim), rel(std::size_t{e.frames} * kR);
  for (std::size_t t = 0; t < e.frames; ++t) {
    std::copy_n(&rows[t * kExtendedDim], kFeatureDim, &base[t * kFeatureDim]);
    std::copy_n(&rows[t * kExtendedDim + kFeatureDim], kR, &rel[t * kR]);
  }
  std::vector<float> low(std::size_t{e.frames} * d), rel_low(std::size_t{e.frames} * rd);
  MOCAPDB_RETURN_IF_ERROR(m.pca->extend(base.data(), e.frames, low.data()));
  if (m.rel_pca) MOCAPDB_RETURN_IF_ERROR(m.rel_pca->extend(rel.data(), e.frames, rel_low.data()));
  else rel_low = rel;
  for (std::size_t t = 0; t < e.frames; ++t) {
    std::copy_n(&low[t * d], d, &e.values[t * e.dims]);
    std::copy_n(&rel_low[t * rd], rd, &e.values[t * e.dims + d]);
  }
  return e;
}

struct Scores {
  double n = 0, p1 = 0, pk = 0, ap = 0, rp = 0;
  void add(double a, double b, double c, double d) { n += 1, p1 += a, pk += b, ap += c, rp += d; }
  std::string str() const {
    char buf[96];
    std::snprintf(buf, sizeof buf, "%.3f %.3f %.3f", p1 / n, pk / n, ap / n);
    return buf;
  }
};

struct Report {
  Scores all, large;
  std::map<std::string, Scores> per_dataset, per_class;
  std::map<std::string, std::map<std::string, int>> confusion;  // class -> top-1 class -> count
  int wrong_top1 = 0, wrong_top1_same_style = 0;                 // dataset-1 queries
  int wrong_top1_other_dataset = 0;                              // all queries
  Scores within_dataset;  // dataset-1 queries ranked against dataset-1 clips only
  std::vector<std::string> errors;  // dataset-1 queries whose top-1 is wrong: "query -> top-1 (rank of first relevant)"
};

// DTW with a penalty omega on every horizontal or vertical step (amerced
// DTW, Herrmann & Webb 2023), in the database's band (distance::Band), the
// same squared-Euclidean local cost and square root of the path sum; omega
// = 0 is the database's DTW (up to rounding: the database sums float frame
// costs, this doubles). Plain and slow: a
// bench-only experiment (round 9).
double penalised_dtw(distance::SeqView a, distance::SeqView b, double band, double omega, std::vector<double>& rows) {
  const std::uint32_t n = a.frames, m = b.frames, d = a.dims;
  const distance::Band bd(n, m, band);
  constexpr double kInfD = std::numeric_limits<double>::infinity();
  rows.assign(2 * std::size_t{m}, kInfD);
  double* prev = rows.data();
  double* cur = rows.data() + m;
  std::uint32_t prev_lo = 0, prev_hi = 0;
  for (std::uint32_t i = 0; i < n; ++i) {
    const std::uint32_t lo = bd.lo(i), hi = bd.hi(i);
    for (std::uint32_t j = lo; j <= hi; ++j) {
      double c = 0;
      for (std::uint32_t k = 0; k < d; ++k) {
        const double diff = double{a.data[std::size_t{i} * d + k]} - double{b.data[std::size_t{j} * d + k]};
        c += diff * diff;
      }
      double best = kInfD;
      if (i == 0 && j == 0) best = 0;
      if (i > 0 && j > 0 && j - 1 >= prev_lo && j - 1 <= prev_hi) best = std::min(best, prev[j - 1]);
      if (i > 0 && j >= prev_lo && j <= prev_hi) best = std::min(best, prev[j] + omega);
      if (j > lo) best = std::min(best, cur[j - 1] + omega);
      cur[j] = best + c;
    }
    if (i > 0)
      for (std::uint32_t j = prev_lo; j <= prev_hi; ++j) prev[j] = kInfD;
    std::swap(prev, cur);
    prev_lo = lo, prev_hi = hi;
  }
  return std::sqrt(prev[m - 1]);
}

// Mean over the clips' frames of the summed per-dimension variance (the
// unit of pen=): E|x - y|^2 = 2 x this for two independent frames.
double mean_frame_variance(const distance::SequenceSet& set) {
  const std::uint32_t d = set.dims();
  std::vector<double> sum(d, 0), sq(d, 0);
  double count = 0;
  for (std::size_t i = 0; i < set.size(); ++i) {
    const auto v = set.view(i);
    for (std::uint32_t t = 0; t < v.frames; ++t)
      for (std::uint32_t k = 0; k < d; ++k) {
        const double x = v.data[std::size_t{t} * d + k];
        sum[k] += x, sq[k] += x * x;
      }
    count += v.frames;
  }
  double total = 0;
  for (std::uint32_t k = 0; k < d; ++k) total += sq[k] / count - (sum[k] / count) * (sum[k] / count);
  return total;
}

// Every clip of `set` (but `exclude`) ranked by penalised_dtw from q.
std::vector<distance::ScanHit> penalised_ranking(const distance::SequenceSet& set, distance::SeqView q,
                                                 std::uint64_t exclude, double band, double omega) {
  std::vector<distance::ScanHit> r;
  std::vector<double> rows;
  for (std::size_t i = 0; i < set.size(); ++i) {
    if (set.id(i) == exclude) continue;
    const double dist = penalised_dtw(q, set.view(i), band, omega, rows);
    r.push_back({set.id(i), dist, dist});
  }
  std::sort(r.begin(), r.end(), [](const auto& x, const auto& y) {
    return x.distance < y.distance || (x.distance == y.distance && x.id < y.id);
  });
  return r;
}

// The variant with its ERP term's scale measured on `set` (as a build
// measures it on the stored clips: distance::erp_scale_for).
Variant with_erp_scale(const Variant& v, const distance::SequenceSet& set) {
  Variant out = v;
  if (v.distance.erp_weight > 0) {
    std::vector<distance::SeqView> views;
    for (std::size_t i = 0; i < set.size(); ++i) views.push_back(set.view(i));
    out.distance.erp_scale = distance::erp_scale_for(views, v.distance.band);
  }
  return out;
}

// Full exact ranking of every other clip for query q (sorted by distance, id).
std::vector<distance::ScanHit> ranking(const distance::SequenceSet& set, std::size_t q,
                                       const std::vector<std::uint32_t>& frames, const Variant& v,
                                       double penalty_unit) {
  distance::ScanOptions so;
  so.threads = 1;
  so.exclude_id = q;
  if (v.step_penalty >= 0) return penalised_ranking(set, set.view(q), q, v.distance.band, v.step_penalty * penalty_unit);
  auto r = distance::naive_knn_scan(set, set.view(q), set.size(), v.distance, so, nullptr);
  if (v.length_norm) {
    for (auto& h : r) h.distance /= std::sqrt(static_cast<double>(frames[q] + frames[h.id]));
    std::sort(r.begin(), r.end(), [](const auto& a, const auto& b) {
      return a.distance < b.distance || (a.distance == b.distance && a.id < b.id);
    });
  }
  return r;
}

using Ranking = std::vector<distance::ScanHit>;

std::map<std::string, std::size_t> class_sizes(const std::vector<Clip>& clips) {
  std::map<std::string, std::size_t> class_size;
  for (const auto& c : clips)
    if (!c.klass.empty()) ++class_size[c.klass];
  return class_size;
}

// A query is a labelled clip whose class has another clip.
std::vector<bool> query_clips(const std::vector<Clip>& clips) {
  const auto class_size = class_sizes(clips);
  std::vector<bool> is_query(clips.size());
  for (std::size_t q = 0; q < clips.size(); ++q)
    is_query[q] = !clips[q].klass.empty() && class_size.at(clips[q].klass) > 1;
  return is_query;
}

// Full exact rankings: of every query, or (every_clip) of every clip, which
// the hub-reduction schemes need for each stored clip's neighbourhood.
std::vector<Ranking> rankings(const std::vector<Clip>& clips, const distance::SequenceSet& set, const Variant& plain,
                              int threads, bool every_clip) {
  const Variant v = with_erp_scale(plain, set);
  std::vector<std::uint32_t> frames;
  for (const auto& c : clips) frames.push_back(c.features.frames);
  const auto is_query = query_clips(clips);
  const double unit = v.step_penalty >= 0 ? mean_frame_variance(set) : 0;
  std::vector<Ranking> ranks(clips.size());
  parallel_for(clips.size(), threads, [&](std::size_t q) {
    if (every_clip || is_query[q]) ranks[q] = ranking(set, q, frames, v, unit);
  });
  return ranks;
}

// Scores the queries' rankings (ranks of other clips are ignored).
Report evaluate(const std::vector<Clip>& clips, const std::vector<Ranking>& ranks, std::size_t k) {
  const auto class_size = class_sizes(clips);
  const auto is_query = query_clips(clips);
  Report rep;
  for (std::size_t q = 0; q < clips.size(); ++q) {
    if (!is_query[q] || ranks[q].empty()) continue;
    const std::string& c = clips[q].klass;
    const std::size_t relevant = class_size.at(c) - 1;
    std::size_t seen = 0, rel_seen = 0, rel_in_k = 0, rel_in_r = 0;
    double ap = 0;
    for (const auto& h : ranks[q]) {
      ++seen;
      if (clips[h.id].klass == c) ++rel_seen, ap += static_cast<double>(rel_seen) / static_cast<double>(seen);
      if (seen == k) rel_in_k = rel_seen;
      if (seen == relevant) rel_in_r = rel_seen;
    }
    const double p1 = clips[ranks[q][0].id].klass == c ? 1 : 0;
    const double pk = static_cast<double>(rel_in_k) / static_cast<double>(k);
    const double rp = static_cast<double>(rel_in_r) / static_cast<double>(relevant);
    ap /= static_cast<double>(relevant);
    rep.all.add(p1, pk, ap, rp);
    if (relevant >= k) rep.large.add(p1, pk, ap, rp);
    rep.per_dataset[clips[q].dataset].add(p1, pk, ap, rp);
    rep.per_class[c].add(p1, pk, ap, rp);
    const std::string& top = clips[ranks[q][0].id].klass;
    ++rep.confusion[c][top.empty() ? clips[ranks[q][0].id].name : top];
    if (p1 == 0 && clips[ranks[q][0].id].dataset != clips[q].dataset) ++rep.wrong_top1_other_dataset;
    if (clips[q].dataset == "dataset-1") {
      std::size_t s_seen = 0, s_rel = 0, s_rel_k = 0;
      double s_ap = 0, s_p1 = -1;
      for (const auto& h : ranks[q]) {
        if (clips[h.id].dataset != clips[q].dataset) continue;
        const bool rel = clips[h.id].klass == c;
        if (s_p1 < 0) s_p1 = rel ? 1 : 0;
        ++s_seen;
        if (rel) ++s_rel, s_ap += static_cast<double>(s_rel) / static_cast<double>(s_seen);
        if (s_seen == k) s_rel_k = s_rel;
      }
      rep.within_dataset.add(s_p1, static_cast<double>(s_rel_k) / static_cast<double>(k),
                             s_ap / static_cast<double>(relevant), 0);
    }
    if (p1 == 0 && clips[q].dataset == "dataset-1") {
      std::size_t first_rel = 0;
      while (first_rel < ranks[q].size() && clips[ranks[q][first_rel].id].klass != c) ++first_rel;
      rep.errors.push_back(clips[q].name + " -> " + clips[ranks[q][0].id].name + " (first relevant at rank " +
                           std::to_string(first_rel + 1) + ")");
      ++rep.wrong_top1;
      rep.wrong_top1_same_style += clips[ranks[q][0].id].style == clips[q].style;
    }
  }
  return rep;
}

// Whitening (experiment): dimension j of every embedded clip scaled by
// std_j^-alpha, the standard deviation over the training clips' frames.
void whiten(std::vector<Result<db::Embedded>>& embedded, const std::vector<Clip>& clips, double alpha,
            bool holdout) {
  if (alpha == 0 || embedded.empty()) return;
  const std::uint32_t d = embedded[0]->dims;
  std::vector<double> sum(d), sq(d);
  double n = 0;
  for (std::size_t i = 0; i < clips.size(); ++i) {
    if (holdout && clips[i].held_out) continue;
    const auto& e = *embedded[i];
    for (std::uint32_t t = 0; t < e.frames; ++t, n += 1)
      for (std::uint32_t j = 0; j < d; ++j) {
        const double x = e.values[std::size_t{t} * d + j];
        sum[j] += x, sq[j] += x * x;
      }
  }
  std::vector<float> scale(d);
  for (std::uint32_t j = 0; j < d; ++j) {
    const double var = std::max(sq[j] / n - (sum[j] / n) * (sum[j] / n), 1e-12);
    scale[j] = static_cast<float>(std::pow(var, -alpha / 2));
  }
  for (auto& e : embedded)
    for (std::size_t x = 0; x < e->values.size(); ++x) e->values[x] *= scale[x % d];
}

// LDA (experiment): the embedded frames projected on the v.lda leading
// discriminant directions of the labelled training clips' frames (class =
// the clip's dataset/content), Sb w = lambda (Sw + reg) w.
// The directions are fitted on `source` (the same clips embedded another way,
// e.g. the raw features) when given, else on `embedded` itself.
void lda_transform(std::vector<Result<db::Embedded>>& embedded, const std::vector<Result<db::Embedded>>* source,
                   const std::vector<Clip>& clips, const Variant& v, bool holdout) {
  if (v.lda <= 0 || embedded.empty()) return;
  const auto& src = source ? *source : embedded;
  const Eigen::Index D = src[0]->dims;
  std::map<std::string, std::pair<Eigen::VectorXd, double>> cls;
  Eigen::VectorXd total = Eigen::VectorXd::Zero(D);
  double n = 0;
  auto label = [&](std::size_t i) -> const std::string& { return v.lda_content ? clips[i].content : clips[i].klass; };
  auto used = [&](std::size_t i) { return !label(i).empty() && !(holdout && clips[i].held_out); };
  for (std::size_t i = 0; i < clips.size(); ++i) {
    if (!used(i)) continue;
    auto& [sum, count] = cls.try_emplace(label(i), Eigen::VectorXd::Zero(D), 0.0).first->second;
    const auto& e = *src[i];
    for (std::uint32_t t = 0; t < e.frames; ++t) {
      const Eigen::VectorXd x = Eigen::Map<const Eigen::VectorXf>(&e.values[std::size_t{t} * D], D).cast<double>();
      sum += x, total += x, count += 1, n += 1;
    }
  }
  Eigen::MatrixXd sw = Eigen::MatrixXd::Zero(D, D), sb = Eigen::MatrixXd::Zero(D, D);
  const Eigen::VectorXd mu = total / n;
  for (std::size_t i = 0; i < clips.size(); ++i) {
    if (!used(i)) continue;
    const auto& [sum, count] = cls.at(label(i));
    const Eigen::VectorXd mc = sum / count;
    const double w = v.lda_balanced ? 1.0 / count : 1.0;
    const auto& e = *src[i];
    for (std::uint32_t t = 0; t < e.frames; ++t) {
      const Eigen::VectorXd x = Eigen::Map<const Eigen::VectorXf>(&e.values[std::size_t{t} * D], D).cast<double>() - mc;
      sw.noalias() += w * x * x.transpose();
    }
  }
  for (const auto& [name, sc] : cls) {
    const Eigen::VectorXd dm = sc.first / sc.second - mu;
    sb.noalias() += (v.lda_balanced ? 1.0 : sc.second) * dm * dm.transpose();
  }
  sw /= n, sb /= n;  // per frame: an LDA coordinate has within-class variance ~1
  sw += v.lda_reg * sw.trace() / static_cast<double>(D) * Eigen::MatrixXd::Identity(D, D);
  Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::MatrixXd> es(sb, sw);
  const Eigen::Index L = std::min<Eigen::Index>(v.lda, D);
  Eigen::MatrixXd w(D, L);
  for (Eigen::Index j = 0; j < L; ++j)
    w.col(j) = es.eigenvectors().col(D - 1 - j) * std::pow(std::max(es.eigenvalues()(D - 1 - j), 1e-12), v.lda_pow);
  for (std::size_t i = 0; i < embedded.size(); ++i) {
    auto& e = *embedded[i];
    const auto& se = *src[i];
    const Eigen::Index keep = v.lda_mix > 0 ? e.dims : 0, out_dims = keep + L;
    const double scale = v.lda_mix > 0 ? v.lda_mix : 1.0;
    std::vector<float> out(std::size_t{e.frames} * out_dims);
    for (std::uint32_t t = 0; t < e.frames; ++t) {
      const Eigen::VectorXd x = Eigen::Map<const Eigen::VectorXf>(&se.values[std::size_t{t} * D], D).cast<double>();
      float* row = &out[std::size_t{t} * out_dims];
      std::copy_n(&e.values[std::size_t{t} * keep], keep, row);
      Eigen::Map<Eigen::VectorXf>(row + keep, L) = (scale * (w.transpose() * x)).cast<float>();
    }
    e.values = std::move(out);
    e.dims = static_cast<std::uint32_t>(out_dims);
  }
}

// --holdout (the bench/holdout_styles.sh instrument, exact ranking): the
// model is trained without the held-out styles; each held-out clip is
// ranked against the kept clips only; relevant = a kept clip of the same
// content, whatever its dataset (as the script counts).
struct HoldoutReport {
  Scores all;
  std::map<std::string, Scores> per_dataset;
  std::map<std::string, Scores> per_class;  // dataset/content of the query
};

HoldoutReport evaluate_holdout(const std::vector<Clip>& clips, const std::vector<Result<db::Embedded>>& embedded,
                               const Variant& plain, int threads, std::size_t k) {
  Variant v = plain;
  distance::SequenceSet kept(embedded[0]->dims);
  std::map<std::string, std::size_t> content_count;
  std::vector<std::size_t> queries;
  for (std::size_t i = 0; i < clips.size(); ++i) {
    if (clips[i].held_out) continue;
    distance::SeqView view{embedded[i]->values.data(), embedded[i]->frames, embedded[i]->dims};
    kept.add(i, view, distance::summarize(view, v.distance));
    if (!clips[i].content.empty()) ++content_count[clips[i].content];
  }
  for (std::size_t i = 0; i < clips.size(); ++i)
    if (clips[i].held_out && content_count.count(clips[i].content)) queries.push_back(i);
  v = with_erp_scale(plain, kept);
  const double unit = v.step_penalty >= 0 ? mean_frame_variance(kept) : 0;
  std::vector<std::pair<double, double>> scores(queries.size());
  parallel_for(queries.size(), threads, [&](std::size_t n) {
    const auto& e = *embedded[queries[n]];
    distance::ScanOptions so;
    so.threads = 1;
    const distance::SeqView qv{e.values.data(), e.frames, e.dims};
    auto hits = v.step_penalty >= 0
                    ? penalised_ranking(kept, qv, ~std::uint64_t{0}, v.distance.band, v.step_penalty * unit)
                    : distance::naive_knn_scan(kept, qv, v.length_norm ? kept.size() : k, v.distance, so, nullptr);
    if (v.length_norm) {  // as ranking(): the distance over sqrt(n + m), re-sorted
      for (auto& h : hits) h.distance /= std::sqrt(static_cast<double>(e.frames + embedded[h.id]->frames));
      std::sort(hits.begin(), hits.end(), [](const auto& a, const auto& b) {
        return a.distance < b.distance || (a.distance == b.distance && a.id < b.id);
      });
    }
    if (hits.size() > k) hits.resize(k);
    double rel = 0;
    for (const auto& h : hits) rel += clips[h.id].content == clips[queries[n]].content;
    scores[n] = {!hits.empty() && clips[hits[0].id].content == clips[queries[n]].content ? 1.0 : 0.0,
                 rel / static_cast<double>(k)};
  });
  HoldoutReport rep;
  for (std::size_t n = 0; n < queries.size(); ++n) {
    rep.all.add(scores[n].first, scores[n].second, 0, 0);
    rep.per_dataset[clips[queries[n]].dataset].add(scores[n].first, scores[n].second, 0, 0);
    rep.per_class[clips[queries[n]].dataset + "/" + clips[queries[n]].content].add(scores[n].first, scores[n].second, 0, 0);
  }
  return rep;
}

// --holdout --expand: every clip's full ranking of the kept clips (a kept
// clip's excludes itself), so the expansion can use the kept clips' rows.
std::vector<Ranking> holdout_rankings(const std::vector<Clip>& clips, const std::vector<Result<db::Embedded>>& embedded,
                                      const Variant& plain, int threads) {
  Variant v = plain;
  distance::SequenceSet kept(embedded[0]->dims);
  for (std::size_t i = 0; i < clips.size(); ++i) {
    if (clips[i].held_out) continue;
    distance::SeqView view{embedded[i]->values.data(), embedded[i]->frames, embedded[i]->dims};
    kept.add(i, view, distance::summarize(view, v.distance));
  }
  v = with_erp_scale(plain, kept);
  std::vector<Ranking> rows(clips.size());
  const double unit = v.step_penalty >= 0 ? mean_frame_variance(kept) : 0;
  parallel_for(clips.size(), threads, [&](std::size_t i) {
    const auto& e = *embedded[i];
    const distance::SeqView qv{e.values.data(), e.frames, e.dims};
    distance::ScanOptions so;
    so.threads = 1;
    if (!clips[i].held_out) so.exclude_id = i;
    rows[i] = v.step_penalty >= 0
                  ? penalised_ranking(kept, qv, clips[i].held_out ? ~std::uint64_t{0} : i, v.distance.band, v.step_penalty * unit)
                  : distance::naive_knn_scan(kept, qv, kept.size(), v.distance, so, nullptr);
  });
  return rows;
}

// The holdout scores of the held-out clips' rankings (as evaluate_holdout).
HoldoutReport score_holdout(const std::vector<Clip>& clips, const std::vector<Ranking>& rows, std::size_t k) {
  std::map<std::string, std::size_t> content_count;
  for (const auto& c : clips)
    if (!c.held_out && !c.content.empty()) ++content_count[c.content];
  HoldoutReport rep;
  for (std::size_t q = 0; q < clips.size(); ++q) {
    if (!clips[q].held_out || !content_count.count(clips[q].content) || rows[q].empty()) continue;
    double rel = 0;
    for (std::size_t i = 0; i < k && i < rows[q].size(); ++i) rel += clips[rows[q][i].id].content == clips[q].content;
    const double p1 = clips[rows[q][0].id].content == clips[q].content ? 1.0 : 0.0;
    rep.all.add(p1, rel / static_cast<double>(k), 0, 0);
    rep.per_dataset[clips[q].dataset].add(p1, rel / static_cast<double>(k), 0, 0);
  }
  return rep;
}

void print_holdout(const std::string& name, const HoldoutReport& rep, double seconds) {
  std::printf("%-28s holdout all (%.0f) P@1 %.3f P@10 %.3f", name.c_str(), rep.all.n, rep.all.p1 / rep.all.n,
              rep.all.pk / rep.all.n);
  for (const auto& [ds, s] : rep.per_dataset) std::printf(" | %s (%.0f) %.3f / %.3f", ds.c_str(), s.n, s.p1 / s.n, s.pk / s.n);
  std::printf(" | %5.1f s\n", seconds);
}

// Hub reduction (round 5): re-rank each query's full plain ranking by a
// density-corrected distance, from the same exact distances (no labels).
// Every clip's ranking of every other clip gives its neighbourhood:
// r_c = mean distance from c to its kr nearest stored clips ("mean"), or
// the distance to its kr-th nearest ("kth", Zelnik-Manor & Perona's sigma).
// Leave-one-out: the query q is not a stored clip during its own query, so it
// is excluded from every c's neighbourhood unless keep_query is set (a check
// of how much that matters).
struct HubScheme {
  enum Kind { kCsls, kLocalScaling, kMutualProximity } kind = kCsls;
  double alpha = 0;         // CSLS: d - alpha * r_c
  int kr = 10;              // neighbourhood size
  bool kth = false;         // r = the kr-th distance instead of the mean of the first kr
  bool keep_query = false;  // check: leave q in c's neighbourhood
  std::size_t depth = 0;    // > 0: re-rank only the plain top `depth` (an index k'-NN answer), keep the rest
  std::string name() const {
    char buf[96];
    const bool two_digits = std::abs(alpha * 100 - std::round(alpha * 100)) < 1e-9;
    if (kind == kCsls) std::snprintf(buf, sizeof buf, two_digits ? "csls a%.2f kr%d" : "csls a%.3f kr%d", alpha, kr);
    else if (kind == kLocalScaling) std::snprintf(buf, sizeof buf, "ls%s kr%d", kth ? "-kth" : "-mean", kr);
    else std::snprintf(buf, sizeof buf, "mp");
    return std::string(buf) + (keep_query ? " keepq" : "") + (depth ? " k'" + std::to_string(depth) : "");
  }
};

// Mean of the first kr distances of row (or the kr-th), skipping clip `skip`.
double neighbourhood_radius(const Ranking& row, int kr, std::uint64_t skip, bool kth) {
  double sum = 0, last = 0;
  int taken = 0;
  for (const auto& h : row) {
    if (h.id == skip) continue;
    sum += h.distance, last = h.distance;
    if (++taken == kr) break;
  }
  if (taken == 0) return 1;
  return kth ? last : sum / taken;
}

// Number of entries of the ascending row farther than d, not counting `skip`.
std::size_t farther_than(const Ranking& row, double d, std::uint64_t skip) {
  auto it = std::upper_bound(row.begin(), row.end(), d, [](double x, const distance::ScanHit& h) { return x < h.distance; });
  std::size_t n = static_cast<std::size_t>(row.end() - it);
  for (; it != row.end(); ++it)
    if (it->id == skip) return n - 1;
  return n;
}

// q's plain ranking re-ranked by the scheme; ties by plain distance, then id.
// ScanHit::distance of the result keeps the plain distance.
Ranking rerank(const std::vector<Ranking>& rows, std::size_t q, const HubScheme& s) {
  const Ranking& plain = rows[q];
  const std::uint64_t skip = s.keep_query ? ~std::uint64_t{0} : q;
  const std::size_t n = plain.size(), m = s.depth ? std::min(s.depth, n) : n;
  std::vector<std::pair<double, std::size_t>> key(n);  // (score, position in plain)
  for (std::size_t i = m; i < n; ++i) key[i] = {0, i};
  for (std::size_t i = 0; i < m; ++i) {
    const auto& h = plain[i];
    const Ranking& row = rows[h.id];
    double score = h.distance;
    if (s.kind == HubScheme::kCsls) {
      score = h.distance - s.alpha * neighbourhood_radius(row, s.kr, skip, s.kth);
    } else if (s.kind == HubScheme::kLocalScaling) {
      const double rq = neighbourhood_radius(plain, s.kr, ~std::uint64_t{0}, s.kth);
      const double rc = neighbourhood_radius(row, s.kr, skip, s.kth);
      score = h.distance / std::sqrt(std::max(rq * rc, 1e-300));
    } else {
      // Empirical mutual proximity: P(d(q, .) > d) * P(d(c, .) > d).
      const double px = static_cast<double>(farther_than(plain, h.distance, ~std::uint64_t{0})) / static_cast<double>(n);
      const double py = static_cast<double>(farther_than(row, h.distance, skip)) / static_cast<double>(n);
      score = 1.0 - px * py;
    }
    key[i] = {score, i};
  }
  std::sort(key.begin(), key.begin() + static_cast<std::ptrdiff_t>(m));  // position breaks ties: plain distance, id
  Ranking out(n);
  for (std::size_t i = 0; i < n; ++i) out[i] = plain[key[i].second];
  return out;
}

// Query expansion in distance space (--expand, round 9): q's m nearest
// stored clips n_1..n_m act as extra queries, score(c) = d(q, c) + lambda *
// mean_j d(n_j, c) (d(n, n) = 0, so the neighbours themselves gain); "rank"
// fuses ranks instead of distances. Needs every stored clip's ranking of the
// other stored clips (leave-one-out: q is excluded from every row it uses).
struct ExpandScheme {
  int m = 3;
  double lambda = 1;
  bool by_rank = false;
  std::size_t depth = 0;  // > 0: re-rank only the plain top `depth`
  std::string name() const {
    char buf[96];
    std::snprintf(buf, sizeof buf, "qe%s m%d l%.2f%s", by_rank ? "-rank" : "", m, lambda,
                  depth ? (" k'" + std::to_string(depth)).c_str() : "");
    return buf;
  }
};

std::vector<ExpandScheme> expand_sweep() {
  std::vector<ExpandScheme> out;
  for (int m : {1, 2, 3, 5, 10})
    for (double l : {0.25, 0.5, 1.0, 2.0}) out.push_back({m, l, false, 0});
  for (int m : {3, 5}) out.push_back({m, 1.0, false, 100});
  for (int m : {3, 5})
    for (double l : {0.5, 1.0}) out.push_back({m, l, true, 0});
  return out;
}

// Dense n x n matrix of the rows (rows[i] ranks stored clips for clip i);
// missing pairs are +inf, the diagonal 0.
std::vector<float> dense_distances(const std::vector<Ranking>& rows) {
  const std::size_t n = rows.size();
  std::vector<float> d(n * n, std::numeric_limits<float>::infinity());
  for (std::size_t i = 0; i < n; ++i) {
    for (const auto& h : rows[i]) d[i * n + h.id] = static_cast<float>(h.distance);
    d[i * n + i] = 0;
  }
  return d;
}

Ranking expand_rerank(const std::vector<Ranking>& rows, const std::vector<float>& dense, std::size_t q,
                      const ExpandScheme& s) {
  const Ranking& plain = rows[q];
  const std::size_t n = rows.size(), len = plain.size(), m = s.depth ? std::min(s.depth, len) : len;
  std::vector<std::size_t> nb;
  for (const auto& h : plain) {
    if (nb.size() == static_cast<std::size_t>(s.m)) break;
    nb.push_back(h.id);
  }
  std::vector<std::pair<double, std::size_t>> key(len);
  for (std::size_t i = m; i < len; ++i) key[i] = {std::numeric_limits<double>::infinity(), i};
  if (!s.by_rank) {
    for (std::size_t i = 0; i < m; ++i) {
      double sum = 0;
      for (std::size_t j : nb) sum += dense[j * n + plain[i].id];
      key[i] = {plain[i].distance + s.lambda * sum / static_cast<double>(nb.size()), i};
    }
  } else {
    // rank of c in each neighbour's row (its own position 0 for itself), q excluded
    std::vector<double> rank_sum(n, 0);
    for (std::size_t j : nb) {
      std::size_t r = 1;
      for (const auto& h : rows[j]) {
        if (h.id == q) continue;
        rank_sum[h.id] += static_cast<double>(r++);
      }
    }
    for (std::size_t i = 0; i < m; ++i)
      key[i] = {static_cast<double>(i + 1) + s.lambda * rank_sum[plain[i].id] / static_cast<double>(nb.size()), i};
  }
  std::sort(key.begin(), key.begin() + static_cast<std::ptrdiff_t>(m));
  Ranking out(len);
  for (std::size_t i = 0; i < len; ++i) out[i] = plain[key[i].second];
  return out;
}

// Clip-descriptor fusion (--fuse, round 15): each clip's embedded sequence
// summarised as one vector (per-dimension mean; "ms" adds the standard
// deviation; "pyr" adds the means of the clip's thirds), every component
// z-scored over the stored (kept) clips; q's full plain ranking re-ranked by
// d(q, c) / s_d + w * |desc(q) - desc(c)| / s_desc, s_d and s_desc the
// median plain and descriptor distances over the stored clips' pairs.
struct FuseScheme {
  int kind = 0;  // 0 mean, 1 ms, 2 pyr
  double w = 0;
  std::string name() const {
    static const char* kinds[] = {"mean", "ms", "pyr"};
    char buf[64];
    std::snprintf(buf, sizeof buf, "fuse %s w%.2f", kinds[kind], w);
    return buf;
  }
};

std::vector<FuseScheme> fuse_sweep() {
  std::vector<FuseScheme> out;
  for (int kind : {0, 1, 2})
    for (double w : {0.05, 0.1, 0.2, 0.35, 0.5, 1.0}) out.push_back({kind, w});
  return out;
}

std::vector<std::vector<float>> clip_descriptors(const std::vector<Clip>& clips,
                                                 const std::vector<Result<db::Embedded>>& embedded, int kind) {
  std::vector<std::vector<float>> out(clips.size());
  for (std::size_t i = 0; i < clips.size(); ++i) {
    const auto& e = *embedded[i];
    const std::size_t d = e.dims, t = e.frames;
    auto mean_of = [&](std::size_t from, std::size_t to, std::vector<float>& dst) {
      to = std::max(to, from + 1);
      for (std::size_t j = 0; j < d; ++j) {
        double s = 0;
        for (std::size_t f = from; f < to && f < t; ++f) s += e.values[f * d + j];
        dst.push_back(static_cast<float>(s / static_cast<double>(std::min(to, t) - std::min(from, t - 1))));
      }
    };
    auto& v = out[i];
    mean_of(0, t, v);
    if (kind >= 1)
      for (std::size_t j = 0; j < d; ++j) {
        double s = 0;
        for (std::size_t f = 0; f < t; ++f) {
          const double x = e.values[f * d + j] - v[j];
          s += x * x;
        }
        v.push_back(static_cast<float>(std::sqrt(s / static_cast<double>(t))));
      }
    if (kind == 2)
      for (int part = 0; part < 3; ++part) mean_of(t * part / 3, t * (part + 1) / 3, v);
  }
  const std::size_t m = out[0].size();
  for (std::size_t j = 0; j < m; ++j) {
    double s = 0, s2 = 0, n = 0;
    for (std::size_t i = 0; i < clips.size(); ++i)
      if (!clips[i].held_out) s += out[i][j], s2 += double(out[i][j]) * out[i][j], n += 1;
    const double mu = s / n, sd = std::sqrt(std::max(s2 / n - mu * mu, 1e-12));
    for (auto& v : out) v[j] = static_cast<float>((v[j] - mu) / sd);
  }
  return out;
}

double descriptor_distance(const std::vector<float>& a, const std::vector<float>& b) {
  double s = 0;
  for (std::size_t j = 0; j < a.size(); ++j) s += (a[j] - b[j]) * (a[j] - b[j]);
  return std::sqrt(s);
}

double median_of(std::vector<double> x) {
  if (x.empty()) return 1;
  std::nth_element(x.begin(), x.begin() + static_cast<std::ptrdiff_t>(x.size() / 2), x.end());
  return std::max(x[x.size() / 2], 1e-12);
}

// The fused re-rankings of every row in `which`, one set per scheme.
std::vector<std::pair<std::string, std::vector<Ranking>>> fuse_rerankings(
    const std::vector<Clip>& clips, const std::vector<Result<db::Embedded>>& embedded,
    const std::vector<Ranking>& rows, const std::vector<bool>& which, int threads) {
  std::vector<double> plain;
  for (std::size_t q = 0; q < rows.size(); ++q)
    if (which[q])
      for (const auto& h : rows[q]) plain.push_back(h.distance);
  const double s_d = median_of(plain);
  std::vector<std::pair<std::string, std::vector<Ranking>>> out;
  for (int kind : {0, 1, 2}) {
    const auto desc = clip_descriptors(clips, embedded, kind);
    std::vector<double> dd;
    for (std::size_t i = 0; i < clips.size(); i += 3)
      for (std::size_t j = i + 1; j < clips.size(); j += 3)
        if (!clips[i].held_out && !clips[j].held_out) dd.push_back(descriptor_distance(desc[i], desc[j]));
    const double s_desc = median_of(dd);
    for (const auto& scheme : fuse_sweep()) {
      if (scheme.kind != kind) continue;
      std::vector<Ranking> re(rows.size());
      parallel_for(rows.size(), threads, [&](std::size_t q) {
        if (!which[q]) return;
        std::vector<std::pair<double, std::size_t>> key(rows[q].size());
        for (std::size_t i = 0; i < rows[q].size(); ++i)
          key[i] = {rows[q][i].distance / s_d + scheme.w * descriptor_distance(desc[q], desc[rows[q][i].id]) / s_desc, i};
        std::sort(key.begin(), key.end());
        re[q].resize(key.size());
        for (std::size_t i = 0; i < key.size(); ++i) re[q][i] = rows[q][key[i].second];
      });
      out.emplace_back(scheme.name(), std::move(re));
    }
  }
  return out;
}

std::vector<HubScheme> hub_sweep() {
  std::vector<HubScheme> out;
  for (int kr : {5, 10, 20})
    for (double a : {0.25, 0.5, 0.75, 1.0}) out.push_back({HubScheme::kCsls, a, kr, false, false});
  for (int kr : {10, 20}) out.push_back({HubScheme::kCsls, 0.375, kr, false, false});
  for (int kr : {5, 10, 20}) out.push_back({HubScheme::kLocalScaling, 0, kr, false, false});
  for (int kr : {5, 10, 20}) out.push_back({HubScheme::kLocalScaling, 0, kr, true, false});
  out.push_back({HubScheme::kMutualProximity, 0, 0, false, false});
  out.push_back({HubScheme::kCsls, 0.5, 10, false, true});
  out.push_back({HubScheme::kLocalScaling, 0, 10, false, true});
  out.push_back({HubScheme::kMutualProximity, 0, 0, false, true});
  for (std::size_t depth : {30, 50, 100, 200}) {
    out.push_back({HubScheme::kCsls, 0.25, 10, false, false, depth});
    out.push_back({HubScheme::kCsls, 0.375, 10, false, false, depth});
    out.push_back({HubScheme::kCsls, 0.5, 10, false, false, depth});
    out.push_back({HubScheme::kCsls, 0.5, 20, false, false, depth});
    out.push_back({HubScheme::kCsls, 0.75, 10, false, false, depth});
    out.push_back({HubScheme::kLocalScaling, 0, 10, false, false, depth});
    out.push_back({HubScheme::kMutualProximity, 0, 0, false, false, depth});
  }
  return out;
}

// How deep in the plain ranking a re-ranked top-k comes from: per query, the
// largest plain rank (1-based) among its top k answers; prints the maximum,
// the 99th and 90th percentiles over queries, and the share of queries whose
// top k is reproduced exactly by re-ranking the plain top k' (k' = 20..500).
void print_depth(const std::vector<Clip>& clips, const std::vector<Ranking>& rows,
                 const std::vector<Ranking>& reranked, std::size_t k) {
  const auto is_query = query_clips(clips);
  std::vector<std::size_t> deepest;
  std::size_t deepest_rank = 0;
  std::string deepest_pair;
  for (std::size_t q = 0; q < clips.size(); ++q) {
    if (!is_query[q]) continue;
    std::vector<std::size_t> position(clips.size(), 0);
    for (std::size_t i = 0; i < rows[q].size(); ++i) position[rows[q][i].id] = i + 1;
    std::size_t worst = 0, worst_id = 0;
    for (std::size_t i = 0; i < k && i < reranked[q].size(); ++i)
      if (position[reranked[q][i].id] > worst) worst = position[reranked[q][i].id], worst_id = reranked[q][i].id;
    deepest.push_back(worst);
    if (worst > deepest_rank) deepest_rank = worst, deepest_pair = clips[q].name + " -> " + clips[worst_id].name;
  }
  std::sort(deepest.begin(), deepest.end());
  auto pct = [&](double p) { return deepest[std::min(deepest.size() - 1, static_cast<std::size_t>(p * static_cast<double>(deepest.size())))]; };
  std::printf("    depth of the top-%zu in the plain ranking: max %zu, p99 %zu, p90 %zu, p50 %zu; exact with k'", k,
              deepest.back(), pct(0.99), pct(0.90), pct(0.50));
  for (std::size_t kp : {20, 30, 50, 100, 200, 500}) {
    const auto ok = std::upper_bound(deepest.begin(), deepest.end(), kp) - deepest.begin();
    std::printf(" %zu: %.3f", kp, static_cast<double>(ok) / static_cast<double>(deepest.size()));
  }
  std::printf("; deepest: %s\n", deepest_pair.c_str());
}

bool parse_variant(const std::string& text, Variant* v, std::string* error) {
  std::stringstream ss(text);
  ss >> v->name;
  for (std::string kv; ss >> kv;) {
    const auto eq = kv.find('=');
    if (eq == std::string::npos) return *error = "expected key=value: " + kv, false;
    const std::string key = kv.substr(0, eq), val = kv.substr(eq + 1);
    const double x = std::atof(val.c_str());
    if (key == "method") v->method = val;
    else if (key == "dims") v->dims = static_cast<int>(x);
    else if (key == "k") v->neighbors = static_cast<int>(x);
    else if (key == "n") v->sample = static_cast<std::size_t>(x);
    else if (key == "seed") v->seed = static_cast<std::uint64_t>(x);
    else if (key == "fps") v->features.fps = x;
    else if (key == "pos") v->features.position_weight = static_cast<float>(x);
    else if (key == "ang") v->features.angle_weight = static_cast<float>(x);
    else if (key == "vel") v->features.velocity_weight = static_cast<float>(x);
    else if (key == "root") v->features.root_weight = static_cast<float>(x);
    else if (key == "perdim") v->features.per_dimension_scale = static_cast<float>(x);
    else if (key == "band") v->distance.band = x;
    else if (key == "norm") v->length_norm = val == "len";
    else if (key == "center") v->center = static_cast<int>(x);
    else if (key == "yawsmooth") v->yaw_smoothing = x;
    else if (key == "half") v->train_half = x != 0;
    else if (key == "smooth") v->features.smooth = x != 0;
    else if (key == "trim") v->trim.threshold = static_cast<float>(x);
    else if (key == "margin") v->trim.margin_seconds = x;
    else if (key == "minframes") v->trim.min_frames = static_cast<std::uint32_t>(x);
    else if (key == "deriv") v->derivative = x;
    else if (key == "ctx") v->context = static_cast<int>(x);
    else if (key == "pen") v->step_penalty = x;
    else if (key == "ctxw") v->context_weight = x;
    else if (key == "speednorm") v->speed_norm = x != 0;
    else if (key == "erpw") v->distance.erp_weight = x;
    else if (key == "whiten") v->whiten = x;
    else if (key == "lda") v->lda = static_cast<int>(x);
    else if (key == "ldareg") v->lda_reg = x;
    else if (key == "ldapow") v->lda_pow = x;
    else if (key == "ldabal") v->lda_balanced = x != 0;
    else if (key == "ldamix") v->lda_mix = x;
    else if (key == "ldaraw") v->lda_raw = x != 0;
    else if (key == "ldacontent") v->lda_content = x != 0;
    else if (key == "rel") v->rel.fill(static_cast<float>(x));
    else if (key == "reldist") v->rel[0] = static_cast<float>(x);
    else if (key == "relheight") v->rel[1] = static_cast<float>(x);
    else if (key == "reloff") v->rel[2] = static_cast<float>(x);
    else if (key == "relflex") v->rel[3] = static_cast<float>(x);
    else if (key == "relvel") v->rel_vel = static_cast<float>(x);
    else if (key == "relpath") v->rel_path = x != 0;
    else if (key == "relsig") v->rel_sigmoid = static_cast<float>(x);
    else if (key == "relpost") v->rel_post = x != 0;
    else if (key == "relpca") v->rel_pca = static_cast<int>(x);
    else if (key == "relperdim") v->rel_per_dim = x != 0;
    else if (apply_joint_key(key, static_cast<float>(x), &v->features)) continue;
    else if (key == "dist") {
      auto kind = distance::parse_distance_name(val);
      if (!kind.ok()) return *error = kind.status().ToString(), false;
      v->distance.kind = *kind;
    } else {
      return *error = "unknown key " + key, false;
    }
  }
  if (v->step_penalty != -1 && !(v->step_penalty >= 0)) return *error = v->name + ": pen must be >= 0", false;
  if (v->step_penalty >= 0 && (v->distance.kind != distance::DistanceKind::kDtw || v->length_norm))
    return *error = v->name + ": pen takes the DTW distance without norm=len", false;
  if (v->step_penalty >= 0 && v->distance.erp_weight > 0)
    return *error = v->name + ": pen ranks by plain penalised DTW: add erpw=0", false;
  return true;
}

// Raw features depend only on these options; variants sharing them share a load.
std::string feature_key(const Variant& v) {
  char buf[160];
  std::snprintf(buf, sizeof buf, "fps=%g center=%d smooth=%d trim=%g/%g/%u speednorm=%d yawsmooth=%g", v.features.fps, v.center,
                v.features.smooth ? 1 : 0, v.trim.threshold, v.trim.margin_seconds, v.trim.min_frames,
                v.speed_norm ? 1 : 0, v.yaw_smoothing);
  return buf;
}

void print_classes(const Report& rep) {
  std::printf("    dataset-1 wrong top-1: %d, of which the same style: %d\n", rep.wrong_top1, rep.wrong_top1_same_style);
  for (const auto& e : rep.errors) std::printf("      %s\n", e.c_str());
  for (const auto& [c, s] : rep.per_class) {
    std::printf("    %-32s n=%3.0f P@1/P@10/mAP %s  top-1:", c.c_str(), s.n, s.str().c_str());
    for (const auto& [other, count] : rep.confusion.at(c))
      if (other != c) std::printf(" %s x%d", other.c_str(), count);
    std::printf("\n");
  }
}

// Per clip: mean lateral and forward root speed (heights/s) and total turn (rad).
void print_root_motion(const std::vector<Clip>& clips, double fps) {
  for (const auto& c : clips) {
    if (c.dataset.empty()) continue;
    double lateral = 0, forward = 0, turn = 0;
    for (std::uint32_t t = 0; t < c.features.frames; ++t) {
      const float* row = c.features.values.data() + std::size_t{t} * kFeatureDim + features::kVelocityOffset;
      lateral += row[0], turn += row[1] / fps, forward += row[2];
    }
    const float* first = c.features.values.data();
    std::printf("root %-44s frames %4u lateral %6.2f forward %6.2f turn %6.2f height %.3f root-y0 %.3f\n",
                c.name.c_str(), c.features.frames, lateral / c.features.frames, forward / c.features.frames, turn,
                c.features.height_m, first[0]);
  }
}

// Per dataset-1 clip: the highest wrist-over-head and wrist-over-shoulder
// of each hand (heights; features/relational.h values 10-13).
void print_relations(const std::vector<Clip>& clips) {
  for (const auto& c : clips) {
    if (c.dataset != "dataset-1") continue;
    float top[4] = {-9, -9, -9, -9};
    for (std::uint32_t t = 0; t < c.features.frames; ++t)
      for (int i = 0; i < 4; ++i) top[i] = std::max(top[i], c.relational[std::size_t{t} * features::kRelationalRowDim + 10 + i]);
    std::printf("relations %-44s over-head l %6.3f r %6.3f over-shoulder l %6.3f r %6.3f\n", c.name.c_str(), top[0],
                top[1], top[2], top[3]);
  }
}

void print_row(const std::string& name, const Report& rep, double seconds) {
  std::printf("%-28s %s | %.3f %.3f | %s | %s | %5.1f | d1-only %s, top-1 in the other dataset %d\n", name.c_str(),
              rep.all.str().c_str(), rep.large.p1 / rep.large.n, rep.large.pk / rep.large.n,
              rep.per_dataset.at("dataset-1").str().c_str(), rep.per_dataset.at("dataset-2").str().c_str(), seconds,
              rep.within_dataset.str().c_str(), rep.wrong_top1_other_dataset);
}

int run(int argc, char** argv) {
  fs::path data = std::getenv("MOCAPDB_DATA") ? std::getenv("MOCAPDB_DATA") : "/work/shared/data";
  int threads = 2;
  bool classes = false, root_motion = false, relations = false, hub = false, holdout = false, expand = false, fuse = false;
  int folds = 0;
  std::vector<Variant> variants;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--data" && i + 1 < argc) data = argv[++i];
    else if (a == "--threads" && i + 1 < argc) threads = std::max(1, std::atoi(argv[++i]));
    else if (a == "--classes") classes = true;
    else if (a == "--root-motion") root_motion = true;
    else if (a == "--relations") relations = true;
    else if (a == "--hub") hub = true;
    else if (a == "--holdout") holdout = true;
    else if (a == "--holdout-styles" && i + 1 < argc) {
      holdout = true;
      std::stringstream list(argv[++i]);
      for (std::string style; std::getline(list, style, ',');) g_holdout_styles.push_back(style);
    }
    else if (a == "--expand") expand = true;
    else if (a == "--fuse") fuse = true;
    else if (a == "--folds" && i + 1 < argc) folds = std::atoi(argv[++i]);
    else {
      Variant v;
      std::string error;
      if (!parse_variant(a, &v, &error)) return std::fprintf(stderr, "%s\n", error.c_str()), 2;
      variants.push_back(v);
    }
  }
  if (folds == 1 || folds < 0) return std::fprintf(stderr, "--folds needs K >= 2\n"), 2;
  if (folds > 0 && holdout) return std::fprintf(stderr, "--folds and --holdout do not combine\n"), 2;
  if (folds > 0 && expand) return std::fprintf(stderr, "--folds and --expand do not combine\n"), 2;
  for (const auto& v : variants)
    if (folds > 0 && v.lda <= 0) std::fprintf(stderr, "%s: no lda, --folds ignored\n", v.name.c_str());
  if (variants.empty()) {
    variants.emplace_back();
    variants.back().name = "default";
  }
  const auto files = motion_files(data);
  std::printf("data %s: %zu files, threads %d\n", data.c_str(), files.size(), threads);
  std::printf("%-28s %-17s %-17s %-17s %-17s %s\n", "variant", "P@1 P@10 mAP", "large P@1 P@10", "dataset-1",
              "dataset-2", "seconds");
  std::map<std::string, std::vector<Clip>> cache;
  for (const auto& v : variants) {
    const double t0 = now();
    auto& clips = cache[feature_key(v)];
    if (clips.empty()) {
      clips = load(files, v.features, threads);
      for (auto& c : clips) {
        trim_clip(c, v.trim, v.features.fps);
        if (v.speed_norm) speed_normalise(c);
        center_clip(c, v.center);
        features::blend_yaw_rate(c.features.values.data(), c.features.frames,
                                 features::yaw_half_window(v.features.fps, v.yaw_smoothing));
      }
      std::size_t total = 0;
      for (const auto& c : clips) total += c.features.frames;
      std::printf("  features %s: %zu clips, %zu frames\n", feature_key(v).c_str(), clips.size(), total);
    }
    if (root_motion) print_root_motion(clips, v.features.fps);
    if (relations) print_relations(clips);
    std::vector<Result<db::Embedded>> embedded(clips.size(), Status::Aborted("not embedded"));
    if (v.relational()) {
      if (holdout) return std::fprintf(stderr, "%s: --holdout does not take relational variants\n", v.name.c_str()), 2;
      if (v.method != "pca") return std::fprintf(stderr, "%s: relational needs method=pca\n", v.name.c_str()), 2;
      auto model = train_relational(clips, v);
      if (!model.ok()) return std::fprintf(stderr, "%s: %s\n", v.name.c_str(), model.status().ToString().c_str()), 1;
      parallel_for(clips.size(), threads, [&](std::size_t i) { embedded[i] = embed_relational(**model, clips[i]); });
    } else {
      auto model = train(clips, v, threads, holdout);
      if (!model.ok()) return std::fprintf(stderr, "%s: %s\n", v.name.c_str(), model.status().ToString().c_str()), 1;
      parallel_for(clips.size(), threads, [&](std::size_t i) {
        embedded[i] = (*model)->embed(clips[i].features.values.data(), clips[i].features.frames);
      });
    }
    if (v.derivative > 0)
      for (auto& e : embedded)
        if (e.ok()) e = with_derivative(*e, v.derivative);
    if (v.context > 0)
      for (auto& e : embedded)
        if (e.ok()) e = with_context(*e, v.context, v.context_weight);
    for (const auto& e : embedded)
      if (!e.ok()) return std::fprintf(stderr, "%s\n", e.status().ToString().c_str()), 1;
    whiten(embedded, clips, v.whiten, holdout);
    std::vector<Result<db::Embedded>> lda_source;
    if (v.lda > 0 && v.lda_raw) {  // LDA directions from the raw standardised features
      Variant raw = v;
      raw.method = "raw";
      auto raw_model = train(clips, raw, threads, holdout);
      if (!raw_model.ok()) return std::fprintf(stderr, "%s\n", raw_model.status().ToString().c_str()), 1;
      for (const auto& c : clips) lda_source.push_back((*raw_model)->embed(c.features.values.data(), c.features.frames));
      for (const auto& e : lda_source)
        if (!e.ok()) return std::fprintf(stderr, "%s\n", e.status().ToString().c_str()), 1;
    }
    if (folds > 0 && v.lda > 0 && !holdout) {
      // Leave-one-out without the query in the discriminant's training:
      // clip i is in fold i % folds; each fold's queries rank every other
      // clip under an LDA fitted without that fold.
      const std::vector<bool> saved = [&] {
        std::vector<bool> h;
        for (const auto& c : clips) h.push_back(c.held_out);
        return h;
      }();
      std::vector<std::uint32_t> frames;
      for (const auto& c : clips) frames.push_back(c.features.frames);
      const auto is_query = query_clips(clips);
      std::vector<Ranking> ranks(clips.size());
      for (int f = 0; f < folds; ++f) {
        for (std::size_t i = 0; i < clips.size(); ++i) clips[i].held_out = static_cast<int>(i % folds) == f;
        auto e = embedded;
        lda_transform(e, v.lda_raw ? &lda_source : nullptr, clips, v, true);
        distance::SequenceSet fold_set(e[0]->dims);
        for (std::size_t i = 0; i < clips.size(); ++i) {
          distance::SeqView view{e[i]->values.data(), e[i]->frames, e[i]->dims};
          fold_set.add(i, view, distance::summarize(view, v.distance));
        }
        const double unit = v.step_penalty >= 0 ? mean_frame_variance(fold_set) : 0;
        const Variant fv = with_erp_scale(v, fold_set);
        parallel_for(clips.size(), threads, [&](std::size_t q) {
          if (is_query[q] && static_cast<int>(q % folds) == f) ranks[q] = ranking(fold_set, q, frames, fv, unit);
        });
      }
      for (std::size_t i = 0; i < clips.size(); ++i) clips[i].held_out = saved[i];
      print_row(v.name + " (" + std::to_string(folds) + " folds)", evaluate(clips, ranks, 10), now() - t0);
      std::fflush(stdout);
      continue;
    }
    lda_transform(embedded, v.lda_raw ? &lda_source : nullptr, clips, v, holdout);
    if (holdout) {
      const HoldoutReport hrep = evaluate_holdout(clips, embedded, v, threads, 10);
      print_holdout(v.name, hrep, now() - t0);
      if (classes)
        for (const auto& [c, sc] : hrep.per_class)
          std::printf("    %-32s n=%3.0f P@1 %.3f P@10 %.3f\n", c.c_str(), sc.n, sc.p1 / sc.n, sc.pk / sc.n);
      if (hub) {  // the stored (kept) clips' rows give their neighbourhoods
        const auto rows = holdout_rankings(clips, embedded, v, threads);
        for (const auto& scheme : hub_sweep()) {
          std::vector<Ranking> reranked(clips.size());
          parallel_for(clips.size(), threads, [&](std::size_t q) {
            if (clips[q].held_out) reranked[q] = rerank(rows, q, scheme);
          });
          print_holdout(v.name + " " + scheme.name(), score_holdout(clips, reranked, 10), 0);
        }
      }
      if (fuse) {
        const auto rows = holdout_rankings(clips, embedded, v, threads);
        std::vector<bool> which(clips.size());
        for (std::size_t q = 0; q < clips.size(); ++q) which[q] = clips[q].held_out;
        print_holdout(v.name + " plain", score_holdout(clips, rows, 10), 0);
        for (const auto& [name, re] : fuse_rerankings(clips, embedded, rows, which, threads))
          print_holdout(v.name + " " + name, score_holdout(clips, re, 10), 0);
      }
      if (expand) {
        const auto rows = holdout_rankings(clips, embedded, v, threads);
        const auto dense = dense_distances(rows);
        print_holdout(v.name + " plain", score_holdout(clips, rows, 10), 0);  // the check: equals the row above
        for (const auto& scheme : expand_sweep()) {
          std::vector<Ranking> reranked(clips.size());
          parallel_for(clips.size(), threads, [&](std::size_t q) {
            if (clips[q].held_out) reranked[q] = expand_rerank(rows, dense, q, scheme);
          });
          print_holdout(v.name + " " + scheme.name(), score_holdout(clips, reranked, 10), 0);
        }
      }
      std::fflush(stdout);
      continue;
    }
    distance::SequenceSet set(embedded[0]->dims);
    for (std::size_t i = 0; i < clips.size(); ++i) {
      const auto& e = embedded[i];
      if (!e.ok()) return std::fprintf(stderr, "%s\n", e.status().ToString().c_str()), 1;
      distance::SeqView view{e->values.data(), e->frames, e->dims};
      set.add(i, view, distance::summarize(view, v.distance));
    }
    const auto ranks = rankings(clips, set, v, threads, hub || expand);
    const Report rep = evaluate(clips, ranks, 10);
    print_row(v.name, rep, now() - t0);
    if (classes) print_classes(rep);
    if (fuse)
      for (const auto& [name, re] : fuse_rerankings(clips, embedded, ranks, query_clips(clips), threads)) {
        print_row(v.name + " " + name, evaluate(clips, re, 10), 0);
        if (classes) print_classes(evaluate(clips, re, 10));
      }
    if (expand) {
      const auto dense = dense_distances(ranks);
      const auto is_query = query_clips(clips);
      for (const auto& scheme : expand_sweep()) {
        std::vector<Ranking> reranked(clips.size());
        parallel_for(clips.size(), threads, [&](std::size_t q) {
          if (is_query[q]) reranked[q] = expand_rerank(ranks, dense, q, scheme);
        });
        print_row(v.name + " " + scheme.name(), evaluate(clips, reranked, 10), 0);
      }
    }
    if (hub) {
      for (const auto& scheme : hub_sweep()) {
        const double t1 = now();
        std::vector<Ranking> reranked(clips.size());
        const auto is_query = query_clips(clips);
        parallel_for(clips.size(), threads, [&](std::size_t q) {
          if (is_query[q]) reranked[q] = rerank(ranks, q, scheme);
        });
        const Report hub_rep = evaluate(clips, reranked, 10);
        print_row(v.name + " " + scheme.name(), hub_rep, now() - t1);
        print_depth(clips, ranks, reranked, 10);
        if (classes) print_classes(hub_rep);
      }
    }
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace
}  // namespace mocapdb::bench

int main(int argc, char** argv) { return mocapdb::bench::run(argc, argv); }
