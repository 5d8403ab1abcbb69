// check_invariants (see dri.h): the checks `verify` needs, in one pass each.
#include <algorithm>
#include <cmath>
#include <string>

#include "engine/index/dri.h"

namespace mocapdb::index {

namespace {

Status corrupt(const std::string& what) { return Status::Corruption("DRI index: " + what); }

Status check_row(const DriIndex& idx, const ClipRow& row) {
  const size_t m = idx.references.size();
  const std::string name = "clip " + std::to_string(row.clip);
  if (row.ref_dist.size() != m) {
    return corrupt(name + " has " + std::to_string(row.ref_dist.size()) + " reference distances, expected " +
                   std::to_string(m));
  }
  for (float d : row.ref_dist) {
    if (!std::isfinite(d) || d < 0) return corrupt(name + " has reference distance " + std::to_string(d));
  }
  if (row.ref_list.empty() || row.ref_list.size() > idx.params.per_clip_refs) {
    return corrupt(name + " has a reference list of " + std::to_string(row.ref_list.size()) + " entries");
  }
  std::vector<char> seen(m, 0);
  for (uint16_t j : row.ref_list) {
    if (j >= m || seen[j]) return corrupt(name + " lists reference " + std::to_string(j) + " unknown or twice");
    seen[j] = 1;
  }
  return Status::OK();
}

// The set must be exactly the rows whose stored distance satisfies `member`.
template <typename Member>
Status check_set(const DriIndex& idx, size_t j, const std::vector<ClipId>& set, const char* kind,
                 Member member) {
  const std::string name = std::string(kind) + " set of reference " + std::to_string(j);
  size_t next = 0;
  for (const ClipRow& row : idx.rows) {
    if (!member(idx.references[j], row.ref_dist[j])) continue;
    if (next >= set.size() || set[next] != row.clip) {
      return corrupt(name + " lacks clip " + std::to_string(row.clip));
    }
    ++next;
  }
  if (next != set.size()) {
    return corrupt(name + " holds clip " + std::to_string(set[next]) + " wrongly");
  }
  return Status::OK();
}

}  // namespace

Status check_invariants(const DriIndex& idx) {
  const size_t m = idx.references.size();
  if (m == 0) return corrupt("no references");
  for (size_t i = 0; i < idx.rows.size(); ++i) {
    if (i > 0 && idx.rows[i - 1].clip >= idx.rows[i].clip) {
      return corrupt("rows not sorted and unique at clip " + std::to_string(idx.rows[i].clip));
    }
    MOCAPDB_RETURN_IF_ERROR(check_row(idx, idx.rows[i]));
  }
  for (const SampleQuery& q : idx.samples) {
    if (q.ref_dist.size() != m) return corrupt("sample query " + std::to_string(q.clip) + " has wrong size");
  }
  if (idx.far.size() != m || idx.near.size() != m) return corrupt("FAR/NEAR set count differs from reference count");
  for (size_t j = 0; j < m; ++j) {
    const Reference& r = idx.references[j];
    const std::string name = "reference " + std::to_string(j);
    if (!std::isfinite(r.mu) || !std::isfinite(r.omega) || r.omega < 0) return corrupt(name + " has bad mu/omega");
    if (r.active && find_row(idx, r.clip) == nullptr) {
      return corrupt("active " + name + " names missing clip " + std::to_string(r.clip));
    }
    auto far = [](const Reference& ref, float d) { return in_far(ref, d); };
    auto near = [](const Reference& ref, float d) { return in_near(ref, d); };
    MOCAPDB_RETURN_IF_ERROR(check_set(idx, j, idx.far[j], "FAR", far));
    MOCAPDB_RETURN_IF_ERROR(check_set(idx, j, idx.near[j], "NEAR", near));
  }
  return Status::OK();
}

}  // namespace mocapdb::index
