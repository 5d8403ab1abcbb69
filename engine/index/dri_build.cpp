// build_dri, make_row, insert, remove, find_row (see dri.h).
#include <algorithm>
#include <cmath>
#include <random>
#include <string>

#include "engine/index/dri.h"
#include "engine/index/reference_lists.h"
#include "engine/index/reference_selection.h"

namespace mocapdb::index {

namespace {

constexpr uint32_t kMaxReferences = 65535;  // ref_list entries are uint16

Status validate_params(const DriParams& p) {
  auto bad = [](const std::string& what) { return Status::InvalidArgument("DriParams: " + what); };
  if (p.references == 0 || p.references > kMaxReferences) return bad("references must be in [1, 65535]");
  if (p.per_clip_refs == 0) return bad("per_clip_refs must be >= 1");
  if (p.cluster_sample == 0 || p.cluster_pool == 0) return bad("cluster_sample and cluster_pool must be >= 1");
  if (!(p.omega >= 0) || !std::isfinite(p.omega)) return bad("omega must be finite and >= 0");
  if (!(p.benefit_eps >= 0) || !std::isfinite(p.benefit_eps)) return bad("benefit_eps must be finite and >= 0");
  if (!(p.slack >= 0 && p.slack < 1)) return bad("slack must be in [0, 1)");
  if (!(p.min_benefit >= 0) || !std::isfinite(p.min_benefit)) return bad("min_benefit must be finite and >= 0");
  return Status::OK();
}

bool row_less(const ClipRow& row, ClipId id) { return row.clip < id; }

std::vector<ClipRow>::const_iterator row_position(const DriIndex& idx, ClipId clip) {
  return std::lower_bound(idx.rows.begin(), idx.rows.end(), clip, row_less);
}

void insert_sorted(std::vector<ClipId>& set, ClipId id) {
  set.insert(std::lower_bound(set.begin(), set.end(), id), id);
}

void erase_sorted(std::vector<ClipId>& set, ClipId id) {
  auto it = std::lower_bound(set.begin(), set.end(), id);
  if (it != set.end() && *it == id) set.erase(it);
}

// §3.3: FAR_i / NEAR_i from the stored distances and mu ± omega.
void map_refs_to_db(DriIndex& idx) {
  const size_t m = idx.references.size();
  idx.far.assign(m, {});
  idx.near.assign(m, {});
  for (const ClipRow& row : idx.rows) {
    for (size_t j = 0; j < m; ++j) {
      if (in_far(idx.references[j], row.ref_dist[j])) idx.far[j].push_back(row.clip);
      if (in_near(idx.references[j], row.ref_dist[j])) idx.near[j].push_back(row.clip);
    }
  }
}

void pick_sample_queries(DriIndex& idx) {
  std::mt19937_64 rng(idx.params.seed ^ 0x5eed5a3b1e5ULL);
  const size_t n = idx.rows.size();
  const size_t count = std::min<size_t>(idx.params.sample_queries, n);
  std::vector<size_t> order(n);
  for (size_t i = 0; i < n; ++i) order[i] = i;
  for (size_t i = 0; i < count; ++i) std::swap(order[i], order[i + rng() % (n - i)]);
  order.resize(count);
  std::sort(order.begin(), order.end());
  for (size_t i : order) idx.samples.push_back({idx.rows[i].clip, idx.rows[i].ref_dist});
}

Status validate_ref_dist(const DriIndex& idx, ClipId clip, std::span<const float> ref_dist) {
  if (ref_dist.size() != idx.references.size()) {
    return Status::InvalidArgument("clip " + std::to_string(clip) + ": " + std::to_string(ref_dist.size()) +
                                   " reference distances, index has " + std::to_string(idx.references.size()));
  }
  for (float d : ref_dist) {
    if (!std::isfinite(d) || d < 0) {
      return Status::InvalidArgument("clip " + std::to_string(clip) + ": reference distance " +
                                     std::to_string(d) + " (must be finite and >= 0)");
    }
  }
  return Status::OK();
}

}  // namespace

Result<DriIndex> build_dri(std::span<const ClipId> clips, const PairDistance& dist, const DriParams& params) {
  MOCAPDB_RETURN_IF_ERROR(validate_params(params));
  if (clips.empty()) return Status::InvalidArgument("build_dri: no clips");
  std::vector<ClipId> sorted(clips.begin(), clips.end());
  std::sort(sorted.begin(), sorted.end());
  if (auto dup = std::adjacent_find(sorted.begin(), sorted.end()); dup != sorted.end()) {
    return Status::InvalidArgument("build_dri: clip " + std::to_string(*dup) + " listed twice");
  }
  CheckedOracle oracle(dist);
  Result<ReferenceChoice> chosen = choose_references(sorted, oracle, params);
  if (!chosen.ok()) return chosen.status().WithContext("build_dri");
  const ReferenceChoice& choice = chosen.value();

  DriIndex idx;
  idx.params = params;
  idx.scale = choice.scale;
  const size_t m = choice.positions.size();
  for (size_t j = 0; j < m; ++j) {
    idx.references.push_back({sorted[choice.positions[j]], choice.mu[j], choice.omega, 0, true});
  }
  idx.rows.resize(sorted.size());
  for (size_t i = 0; i < sorted.size(); ++i) {
    idx.rows[i].clip = sorted[i];
    idx.rows[i].ref_dist.resize(m);
    for (size_t j = 0; j < m; ++j) idx.rows[i].ref_dist[j] = choice.columns[j][i];
  }
  pick_sample_queries(idx);
  map_db_to_refs(idx);
  map_refs_to_db(idx);
  return idx;
}

Result<ClipRow> make_row(const DriIndex& idx, ClipId clip, std::vector<float> ref_dist) {
  MOCAPDB_RETURN_IF_ERROR(validate_ref_dist(idx, clip, ref_dist));
  const size_t m = idx.references.size();
  ReferenceListChooser chooser(idx.samples, m, benefit_eps_abs(idx), idx.params.per_clip_refs,
                               std::vector<char>(m, 1));
  ClipRow row;
  row.clip = clip;
  row.ref_list = chooser.choose(ref_dist, nullptr);
  row.ref_dist = std::move(ref_dist);
  return row;
}

Status insert(DriIndex& idx, ClipRow row) {
  MOCAPDB_RETURN_IF_ERROR(validate_ref_dist(idx, row.clip, row.ref_dist));
  const size_t m = idx.references.size();
  std::vector<char> seen(m, 0);
  for (uint16_t j : row.ref_list) {
    if (j >= m || seen[j]) {
      return Status::InvalidArgument("clip " + std::to_string(row.clip) + ": bad reference list entry " +
                                     std::to_string(j));
    }
    seen[j] = 1;
  }
  auto pos = row_position(idx, row.clip);
  if (pos != idx.rows.end() && pos->clip == row.clip) {
    return Status::AlreadyExists("clip " + std::to_string(row.clip) + " is already indexed");
  }
  idx.far.resize(m);
  idx.near.resize(m);
  for (size_t j = 0; j < m; ++j) {
    if (in_far(idx.references[j], row.ref_dist[j])) insert_sorted(idx.far[j], row.clip);
    if (in_near(idx.references[j], row.ref_dist[j])) insert_sorted(idx.near[j], row.clip);
  }
  idx.rows.insert(pos, std::move(row));
  ++idx.inserted_since_build;
  return Status::OK();
}

Status remove(DriIndex& idx, ClipId clip) {
  auto pos = row_position(idx, clip);
  if (pos == idx.rows.end() || pos->clip != clip) {
    return Status::NotFound("clip " + std::to_string(clip) + " is not indexed");
  }
  for (size_t j = 0; j < idx.far.size(); ++j) erase_sorted(idx.far[j], clip);
  for (size_t j = 0; j < idx.near.size(); ++j) erase_sorted(idx.near[j], clip);
  for (Reference& r : idx.references) {
    if (r.clip == clip) r.active = false;
  }
  idx.rows.erase(pos);
  return Status::OK();
}

const ClipRow* find_row(const DriIndex& idx, ClipId clip) {
  auto pos = row_position(idx, clip);
  return pos != idx.rows.end() && pos->clip == clip ? &*pos : nullptr;
}

}  // namespace mocapdb::index
