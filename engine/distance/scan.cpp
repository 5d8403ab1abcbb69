#include "engine/distance/scan.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <chrono>
#include <system_error>
#include <thread>

#include "engine/distance/cascade.h"
#include "engine/distance/scan_workers.h"

namespace mocapdb::distance {
namespace {

bool hit_less(const ScanHit& x, const ScanHit& y) {
  return x.score < y.score || (x.score == y.score && x.id < y.id);
}

// hub_weight * hub[i]: what a k-NN subtracts from sequence i's distance (0 without hub reduction).
class HubOffsets {
 public:
  explicit HubOffsets(const ScanOptions& o)
      : hub_(o.hub_weight != 0 ? o.hub : nullptr), weight_(hub_ ? o.hub_weight : 0.0) {}
  double operator()(uint32_t i) const { return hub_ ? weight_ * static_cast<double>((*hub_)[i]) : 0.0; }
  double score(double d, double offset) const { return hub_score(d, offset, weight_); }
  double abandon_at(double radius, double offset) const { return hub_abandon_at(radius, offset, weight_); }

 private:
  const std::vector<float>* hub_;
  double weight_;
};

// The best k hits seen by one worker: a max-heap by (distance, id).
class TopK {
 public:
  explicit TopK(size_t k) : k_(k) { heap_.reserve(k + 1); }
  bool full() const { return heap_.size() == k_; }
  double kth() const { return full() ? heap_.front().score : kInfinity; }
  // Returns true when the hit entered the top k.
  bool offer(ScanHit h) {
    if (full() && !hit_less(h, heap_.front())) return false;
    heap_.push_back(h);
    std::push_heap(heap_.begin(), heap_.end(), hit_less);
    if (heap_.size() > k_) {
      std::pop_heap(heap_.begin(), heap_.end(), hit_less);
      heap_.pop_back();
    }
    return true;
  }
  const std::vector<ScanHit>& hits() const { return heap_; }

 private:
  size_t k_;
  std::vector<ScanHit> heap_;
};

struct WorkerState {
  Workspace ws;
  CascadeCounters counters;
  std::vector<ScanHit> hits;
};

void finish_stats(const std::vector<WorkerState>& workers, uint64_t candidates,
                  std::chrono::steady_clock::time_point start, ScanStats* stats) {
  if (stats == nullptr) return;
  *stats = ScanStats{};
  stats->candidates = candidates;
  for (const WorkerState& w : workers) {
    stats->pruned_by_lower_bound += w.counters.pruned;
    stats->distances_computed += w.counters.computed;
    stats->distances_abandoned += w.counters.abandoned;
    stats->cells += w.ws.cells();
  }
  stats->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

std::vector<ScanHit> merge_sorted(std::vector<WorkerState>& workers, size_t limit) {
  std::vector<ScanHit> all;
  for (WorkerState& w : workers) all.insert(all.end(), w.hits.begin(), w.hits.end());
  std::sort(all.begin(), all.end(), hit_less);
  if (all.size() > limit) all.resize(limit);
  return all;
}

// Candidates as (bound on the score, index), sorted by bound then index.
std::vector<std::pair<double, uint32_t>> order_by_bound(const Cascade& cascade,
                                                        const std::vector<uint32_t>& eligible,
                                                        const HubOffsets& offset, Workspace& ws) {
  std::vector<std::pair<double, uint32_t>> order;
  order.reserve(eligible.size());
  for (uint32_t i : eligible) order.emplace_back(offset.score(cascade.lower_bound(i, kInfinity, ws), offset(i)), i);
  std::sort(order.begin(), order.end());
  return order;
}

bool visit_by_bound(const ScanOptions& o, const DistanceParams& p) {
  switch (o.order) {
    case ScanOptions::VisitOrder::kAsStored: return false;
    case ScanOptions::VisitOrder::kByLowerBound: return true;
    case ScanOptions::VisitOrder::kAuto: break;
  }
  return p.kind == DistanceKind::kErp;
}

}  // namespace

std::vector<ScanHit> knn_scan(const SequenceSet& set, SeqView q, size_t k,
                              const DistanceParams& params, const ScanOptions& options,
                              ScanStats* stats) {
  const auto start = std::chrono::steady_clock::now();
  if (k == 0 || q.dims != set.dims() || !check_sequence(q).ok()) {
    if (stats != nullptr) *stats = ScanStats{};
    return {};
  }
  const std::vector<uint32_t> eligible = eligible_indices(set, options);
  const Cascade cascade(set, q, params, options.cascade);
  std::vector<WorkerState> workers(thread_count(options, eligible.size()));
  const HubOffsets offset(options);
  std::vector<std::pair<double, uint32_t>> ordered;
  if (visit_by_bound(options, params)) ordered = order_by_bound(cascade, eligible, offset, workers[0].ws);
  std::atomic<double> bound{kInfinity};
  std::atomic<size_t> next{0};
  run_workers(options, static_cast<int>(workers.size()), [&](int w) {
    WorkerState& me = workers[w];
    TopK top(std::max<size_t>(1, std::min(k, eligible.size())));
    for (size_t b = next.fetch_add(kBlock); b < eligible.size(); b = next.fetch_add(kBlock)) {
      for (size_t c = b; c < std::min(b + kBlock, eligible.size()); ++c) {
        const double threshold = std::min(top.kth(), bound.load(std::memory_order_relaxed));
        uint32_t i = eligible[c];
        if (!ordered.empty()) {
          // Sorted by bound: everything from here on is provably too far.
          if (ordered[c].first > threshold + 1e-9 * std::fabs(threshold)) {
            me.counters.pruned += 1;
            continue;
          }
          i = ordered[c].second;
        }
        if (c + 1 < eligible.size()) cascade.prefetch(ordered.empty() ? eligible[c + 1] : ordered[c + 1].second);
        const double off = offset(i);
        const double abandon = offset.abandon_at(threshold, off);
        const double d = cascade.evaluate(i, abandon, me.ws, me.counters);
        if (d < kInfinity && top.offer(ScanHit{set.id(i), d, offset.score(d, off)}) && top.full()) {
          lower_to(bound, top.kth());
        }
      }
    }
    me.hits = top.hits();
  });
  std::vector<ScanHit> result = merge_sorted(workers, k);
  finish_stats(workers, eligible.size(), start, stats);
  return result;
}

std::vector<ScanHit> range_scan(const SequenceSet& set, SeqView q, double eps,
                                const DistanceParams& params, const ScanOptions& options,
                                ScanStats* stats) {
  const auto start = std::chrono::steady_clock::now();
  if (q.dims != set.dims() || !(eps >= 0) || !check_sequence(q).ok()) {
    if (stats != nullptr) *stats = ScanStats{};
    return {};
  }
  const std::vector<uint32_t> eligible = eligible_indices(set, options);
  const Cascade cascade(set, q, params, options.cascade);
  std::vector<WorkerState> workers(thread_count(options, eligible.size()));
  std::atomic<size_t> next{0};
  run_workers(options, static_cast<int>(workers.size()), [&](int w) {
    WorkerState& me = workers[w];
    for (size_t b = next.fetch_add(kBlock); b < eligible.size(); b = next.fetch_add(kBlock)) {
      for (size_t c = b; c < std::min(b + kBlock, eligible.size()); ++c) {
        const uint32_t i = eligible[c];
        const double d = cascade.evaluate(i, eps, me.ws, me.counters);
        if (d <= eps) me.hits.push_back(ScanHit{set.id(i), d, d});
      }
    }
  });
  std::vector<ScanHit> result = merge_sorted(workers, SIZE_MAX);
  finish_stats(workers, eligible.size(), start, stats);
  return result;
}

namespace {

// Every eligible candidate's full distance, sorted by (score, id); the
// offsets are options' hub reduction when `hub` (k-NN), else none.
std::vector<ScanHit> all_distances(const SequenceSet& set, SeqView q, const DistanceParams& params,
                                   const ScanOptions& options, bool hub, ScanStats* stats) {
  const auto start = std::chrono::steady_clock::now();
  if (q.dims != set.dims() || !check_sequence(q).ok()) {
    if (stats != nullptr) *stats = ScanStats{};
    return {};
  }
  const std::vector<uint32_t> eligible = eligible_indices(set, options);
  std::vector<WorkerState> workers(thread_count(options, eligible.size()));
  const HubOffsets offset(hub ? options : ScanOptions{});
  std::atomic<size_t> next{0};
  run_workers(options, static_cast<int>(workers.size()), [&](int w) {
    WorkerState& me = workers[w];
    for (size_t b = next.fetch_add(kBlock); b < eligible.size(); b = next.fetch_add(kBlock)) {
      for (size_t c = b; c < std::min(b + kBlock, eligible.size()); ++c) {
        const uint32_t i = eligible[c];
        const double d = compute(q, set.view(i), params, kInfinity, me.ws);
        me.hits.push_back(ScanHit{set.id(i), d, offset.score(d, offset(i))});
        ++me.counters.computed;
      }
    }
  });
  std::vector<ScanHit> hits = merge_sorted(workers, SIZE_MAX);
  finish_stats(workers, eligible.size(), start, stats);
  return hits;
}

}  // namespace

std::vector<ScanHit> naive_knn_scan(const SequenceSet& set, SeqView q, size_t k,
                                    const DistanceParams& params, const ScanOptions& options,
                                    ScanStats* stats) {
  std::vector<ScanHit> hits = all_distances(set, q, params, options, true, stats);
  // A distance past double's range (frame costs overflowing) is no neighbour,
  // as knn_scan never offers one: the two answer alike.
  hits.erase(std::remove_if(hits.begin(), hits.end(), [](const ScanHit& h) { return !(h.distance < kInfinity); }),
             hits.end());
  if (hits.size() > k) hits.resize(k);
  return hits;
}

std::vector<ScanHit> naive_range_scan(const SequenceSet& set, SeqView q, double eps,
                                      const DistanceParams& params, const ScanOptions& options,
                                      ScanStats* stats) {
  std::vector<ScanHit> hits = all_distances(set, q, params, options, false, stats);
  hits.erase(std::remove_if(hits.begin(), hits.end(), [&](const ScanHit& h) { return !(h.distance <= eps); }),
             hits.end());
  return hits;
}

}  // namespace mocapdb::distance
