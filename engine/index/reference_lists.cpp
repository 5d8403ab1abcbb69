#include "engine/index/reference_lists.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <numeric>

namespace mocapdb::index {

ReferenceListChooser::ReferenceListChooser(const std::vector<SampleQuery>& samples, size_t references,
                                           double eps, size_t per_clip_refs, std::vector<char> usable)
    : references_(references),
      queries_(samples.size()),
      words_((samples.size() + 63) / 64),
      per_clip_(per_clip_refs),
      eps_(eps),
      usable_(std::move(usable)),
      sample_dist_(references * samples.size()),
      masks_(references * words_),
      covered_(words_) {
  for (size_t q = 0; q < queries_; ++q) {
    for (size_t j = 0; j < references_; ++j) sample_dist_[j * queries_ + q] = samples[q].ref_dist[j];
  }
}

std::vector<uint16_t> ReferenceListChooser::choose(std::span<const float> ref_dist, uint64_t* benefit) {
  std::fill(masks_.begin(), masks_.end(), 0);
  std::fill(covered_.begin(), covered_.end(), 0);
  size_t usable_count = 0;
  for (size_t j = 0; j < references_; ++j) {
    if (!usable_[j]) continue;
    ++usable_count;
    const float* sd = &sample_dist_[j * queries_];
    uint64_t* mask = &masks_[j * words_];
    const double s = ref_dist[j];
    for (size_t q = 0; q < queries_; ++q) {
      if (std::fabs(sd[q] - s) > eps_) mask[q / 64] |= uint64_t{1} << (q % 64);
    }
  }
  std::vector<uint16_t> list;
  std::vector<char> taken(references_, 0);
  const size_t wanted = std::min(per_clip_, usable_count);
  while (list.size() < wanted) {
    size_t best = references_;
    int best_gain = -1;
    for (size_t j = 0; j < references_; ++j) {
      if (!usable_[j] || taken[j]) continue;
      int gain = 0;
      for (size_t w = 0; w < words_; ++w) gain += std::popcount(masks_[j * words_ + w] & ~covered_[w]);
      if (gain > best_gain || (gain == best_gain && ref_dist[j] < ref_dist[best])) best = j, best_gain = gain;
    }
    taken[best] = 1;
    list.push_back(static_cast<uint16_t>(best));
    for (size_t w = 0; w < words_; ++w) covered_[w] |= masks_[best * words_ + w];
    if (benefit != nullptr) benefit[best] += static_cast<uint64_t>(best_gain);
  }
  return list;
}

namespace {

std::vector<uint64_t> assign_lists(DriIndex& idx, const std::vector<char>& usable) {
  const size_t m = idx.references.size();
  ReferenceListChooser chooser(idx.samples, m, benefit_eps_abs(idx), idx.params.per_clip_refs, usable);
  std::vector<uint64_t> benefit(m, 0);
  for (ClipRow& row : idx.rows) row.ref_list = chooser.choose(row.ref_dist, benefit.data());
  return benefit;
}

// Which references to keep: benefit per sample query >= min_benefit, and at
// least per_clip_refs of them (the best).
std::vector<char> references_to_keep(const DriIndex& idx, const std::vector<uint64_t>& benefit) {
  const size_t m = benefit.size();
  std::vector<size_t> order(m);
  std::iota(order.begin(), order.end(), size_t{0});
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return benefit[a] > benefit[b]; });
  const double threshold = idx.params.min_benefit * static_cast<double>(idx.samples.size());
  const size_t floor = std::min<size_t>(idx.params.per_clip_refs, m);
  std::vector<char> keep(m, 0);
  for (size_t rank = 0; rank < m; ++rank) {
    const size_t j = order[rank];
    keep[j] = rank < floor || static_cast<double>(benefit[j]) >= threshold;
  }
  return keep;
}

template <typename T>
void compact(std::vector<T>& values, const std::vector<char>& keep) {
  size_t out = 0;
  for (size_t j = 0; j < values.size(); ++j) {
    if (keep[j]) values[out++] = std::move(values[j]);
  }
  values.resize(out);
}

}  // namespace

void map_db_to_refs(DriIndex& idx) {
  const size_t m = idx.references.size();
  idx.far.clear();
  idx.near.clear();
  std::vector<uint64_t> benefit = assign_lists(idx, std::vector<char>(m, 1));
  if (!idx.samples.empty()) {
    const std::vector<char> keep = references_to_keep(idx, benefit);
    if (std::count(keep.begin(), keep.end(), 1) < static_cast<std::ptrdiff_t>(m)) {
      compact(idx.references, keep);
      for (ClipRow& row : idx.rows) compact(row.ref_dist, keep);
      for (SampleQuery& q : idx.samples) compact(q.ref_dist, keep);
      benefit = assign_lists(idx, std::vector<char>(idx.references.size(), 1));
    }
  }
  for (size_t j = 0; j < idx.references.size(); ++j) idx.references[j].benefit = benefit[j];
}

}  // namespace mocapdb::index
