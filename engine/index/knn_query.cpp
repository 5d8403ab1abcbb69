// knn_query and knn_query_one_way (see dri_query.h).
//
// Plan: (1) a first radius from the query's own distances to the k nearest
// live reference clips; (2) FAR/NEAR sets at that radius; (3) bounds over all
// M references for the survivors (column copy, vectorised), radius tightened
// to the k-th smallest upper bound, sets again; (4) candidates in increasing
// lower bound, exact distances abandoned at the radius, which shrinks to the
// k-th best. The sets are not re-applied as the radius shrinks: every
// candidate's all-M lower bound already drops whatever a set would. Each
// clip's M_s list is not read by queries: in memory the all-M bound of a
// block of rows costs less than an M_s gather (M_s still serves the build's
// benefit count and FAR/NEAR maintenance).
//
// Hub reduction (options.hub_weight w > 0) ranks by score = hub_score(d,
// w h(c), w), which never decreases with d: the radius is on the score, each
// candidate's bounds go through hub_score, its distance abandons at
// hub_abandon_at(radius); the sets, which drop whole groups of clips at
// once, are applied at the distance no clip's score can be within the
// radius beyond: min(radius + w max h, radius / (1 - w)).
#include <algorithm>
#include <cstdint>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <optional>

#include "engine/index/bounds.h"
#include "engine/index/query_common.h"
#include "engine/index/set_pruning.h"

namespace mocapdb::index {

namespace {

enum class Mode { kDoubleReference, kOneWay };

struct Candidate {
  double lb, ub;
  size_t row;
};

constexpr double kInf = std::numeric_limits<double>::infinity();

// k-th smallest value, +inf when there are fewer than k.
double kth_smallest(std::vector<double>& values, size_t k) {
  if (values.size() < k) return kInf;
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(k - 1), values.end());
  return values[k - 1];
}

// Upper bound on the k-th neighbour score from the references that are
// themselves live, eligible clips: d(q, r_j) is known (float-rounded, hence
// the margin) before any per-clip work.
double seed_radius(const DriIndex& idx, const RefColumns& cols, std::span<const float> qd, size_t k,
                   const QueryOptions& options) {
  std::vector<double> known;
  for (size_t j = 0; j < idx.references.size(); ++j) {
    const ClipId clip = idx.references[j].clip;
    const ClipRow* row = find_row(idx, clip);
    if (row == nullptr || !eligible(options, clip)) continue;
    const double offset = options.hub_weight * cols.hub[static_cast<size_t>(row - idx.rows.data())];
    known.push_back(hub_score(qd[j] * (1 + kRoundingMargin), offset, options.hub_weight));
  }
  return kth_smallest(known, k);
}

// Max-heap on (score, clip): the front is the current k-th best.
class BestK {
 public:
  explicit BestK(size_t k) : k_(k) {}
  bool full() const { return hits_.size() == k_; }
  double worst() const { return hits_.front().score; }
  void offer(ClipId clip, double d, double score) {
    hits_.push_back({clip, d, false, score});
    std::push_heap(hits_.begin(), hits_.end(), hit_less);
    if (hits_.size() > k_) {
      std::pop_heap(hits_.begin(), hits_.end(), hit_less);
      hits_.pop_back();
    }
  }
  std::vector<Hit> sorted() && {
    sort_hits(hits_);
    return std::move(hits_);
  }

 private:
  size_t k_;
  std::vector<Hit> hits_;
};

class KnnSearch {
 public:
  KnnSearch(Mode mode, const DriIndex& idx, const RefColumns& cols, std::span<const float> qd, size_t k,
            double slack, const QueryDistance& dist, const QueryOptions& options)
      : idx_(idx), cols_(cols), qd_(qd), k_(k), slack_(slack), dist_(dist), options_(options),
        hub_weight_(options.hub_weight), max_offset_(hub_weight_ * cols.hub_max), best_(k) {
    if (mode == Mode::kDoubleReference) sets_.emplace(idx, qd, slack);
  }

  std::vector<Hit> run(QueryStats& st) {
    radius_ = seed_radius(idx_, cols_, qd_, k_, options_);
    st.dropped_by_sets = shrink_sets();
    collect_candidates(st);
    // The k-th smallest upper bound tightens the radius only when it can drop
    // a candidate: with k candidates or fewer each is an answer, and under
    // slack (bounds that may not hold) the tightened radius could lose one.
    if (candidates_.size() > k_) {
      std::vector<double> ubs;
      ubs.reserve(candidates_.size());
      for (const Candidate& c : candidates_) ubs.push_back(c.ub);
      radius_ = std::min(radius_, kth_smallest(ubs, k_));
      shrink_sets();  // clips it drops are counted when their candidate is skipped
    }
    // Drop what the tightened radius excludes, then visit in increasing lower
    // bound, sorted a chunk at a time (the visit usually stops well before
    // the end; a sorted run lets it prefetch the clips a few places ahead).
    const double r = radius_;
    if (options_.row_lower_bounds_block) {
      // Candidates are in row order: each block's bounds are computed once.
      constexpr size_t kB = QueryOptions::kRowBoundBlock;
      for_parts(candidates_.size(), kPartCandidates, [&](size_t, size_t begin, size_t end) {
        double bounds[kB];
        size_t have = SIZE_MAX;
        for (size_t i = begin; i < end; ++i) {
          Candidate& c = candidates_[i];
          if (c.lb > r) continue;
          const size_t first = c.row / kB * kB;
          if (first != have) options_.row_lower_bounds_block(have = first, bounds);
          c.lb = std::max(c.lb, hub_score(bounds[c.row - first], offset(c.row), hub_weight_));
        }
      });
    } else if (options_.row_lower_bound) {
      for_parts(candidates_.size(), kPartCandidates, [&](size_t, size_t begin, size_t end) {
        for (size_t i = begin; i < end; ++i) {
          Candidate& c = candidates_[i];
          if (c.lb <= r) c.lb = std::max(c.lb, hub_score(options_.row_lower_bound(c.row), offset(c.row), hub_weight_));
        }
      });
    }
    auto kept = std::partition(candidates_.begin(), candidates_.end(), [r](const Candidate& c) { return c.lb <= r; });
    st.dropped_by_lower_bound += static_cast<uint64_t>(candidates_.end() - kept);
    candidates_.erase(kept, candidates_.end());
    visit_candidates(st);
    std::vector<Hit> hits = std::move(best_).sorted();
    if (hits.size() < k_) {  // rare: count the eligible clips only then
      size_t eligible_rows = 0;
      for (size_t row = 0; row < cols_.rows && eligible_rows < k_; ++row) eligible_rows += eligible(options_, cols_.ids[row]);
      if (eligible_rows > hits.size()) st.answers_short = std::min(k_, eligible_rows) - hits.size();
    }
    return hits;
  }

 private:
  // Drops the sets prunable at the current radius (on the distance: the
  // hub_abandon_at of the score radius for the largest offset); returns the
  // clips newly dropped.
  uint64_t shrink_sets() {
    if (!sets_ || !std::isfinite(radius_)) return 0;
    return sets_->apply(max_offset_ == 0 ? radius_ : hub_abandon_at(radius_, max_offset_, hub_weight_));
  }

  // w h(row): what hub reduction subtracts from the row's distance (0 without).
  double offset(size_t row) const { return hub_weight_ == 0 ? 0.0 : hub_weight_ * cols_.hub[row]; }

  // The distance above which `row` cannot beat score radius r.
  double abandon_at(double r, size_t row) const { return hub_abandon_at(r, offset(row), hub_weight_); }

  // Bounds over all M references for every row the sets did not drop, a
  // block of rows at a time from the column copy (elementwise, vectorised):
  // cheaper than a clip's M_s list through an indirection, and the tightest
  // lower bound orders the visit best (near clips first, so the radius
  // shrinks early and later distances abandon sooner).
  // In parts of kBoundPartBlocks blocks (through options_.parallel_for on a
  // large index), each into its own list, joined in part order: the same
  // candidates in the same order as one pass.
  void collect_candidates(QueryStats& st) {
    constexpr size_t kB = RefColumns::kBlock;
    const size_t n = cols_.rows, blocks = (n + kB - 1) / kB;
    const size_t parts = (blocks + kBoundPartBlocks - 1) / kBoundPartBlocks;
    part_candidates_.resize(parts);
    part_dropped_.assign(parts, 0);
    for_parts(blocks, kBoundPartBlocks, [&](size_t part, size_t block_begin, size_t block_end) {
      std::vector<Candidate>& out = part_candidates_[part];
      out.clear();
      uint64_t dropped = 0;
      float lb[kB], ub[kB];
      for (size_t first = block_begin * kB; first < std::min(n, block_end * kB); first += kB) {
        const uint64_t gone = sets_ ? sets_->dropped_word(first / kB) : 0;
        const size_t count = std::min(kB, n - first);
        if (gone == (count == kB ? ~uint64_t{0} : (uint64_t{1} << count) - 1)) continue;
        bounds_block(cols_, qd_.data(), first, slack_, lb, ub);
        for (size_t b = 0; b < count; ++b) {
          if ((gone >> b) & 1) continue;
          const double off = offset(first + b);
          const double lower = hub_score(lb[b], off, hub_weight_);
          if (lower > radius_) {
            ++dropped;
            continue;
          }
          if (!eligible(options_, cols_.ids[first + b])) continue;
          out.push_back({lower, hub_score(ub[b], off, hub_weight_), first + b});
        }
      }
      part_dropped_[part] = dropped;
    });
    size_t total = 0;
    for (size_t p = 0; p < parts; ++p) {
      st.dropped_by_lower_bound += part_dropped_[p];
      total += part_candidates_[p].size();
    }
    candidates_.reserve(total);
    for (const auto& part : part_candidates_) candidates_.insert(candidates_.end(), part.begin(), part.end());
  }

  void for_parts(size_t n, size_t per_part, const std::function<void(size_t, size_t, size_t)>& fn) const {
    index::for_parts(options_, cols_.rows, n, per_part, fn);
  }

  static bool sooner(const Candidate& a, const Candidate& b) { return a.lb != b.lb ? a.lb < b.lb : a.row < b.row; }

  // Sorts candidates_ in increasing lower bound through position i (or the
  // end), a chunk at a time, doubling: the visit usually stops well before
  // the end, and a sorted run lets it prefetch the clips a few places ahead.
  void sort_through(size_t i) {
    constexpr size_t kFirstChunk = 256;
    const size_t n = candidates_.size();
    const auto at = [this](size_t p) { return candidates_.begin() + static_cast<std::ptrdiff_t>(p); };
    while (sorted_end_ <= i && sorted_end_ < n) {
      const size_t end = std::min(n, sorted_end_ + std::max(kFirstChunk, sorted_end_));
      if (end < n) std::nth_element(at(sorted_end_), at(end), candidates_.end(), sooner);
      std::sort(at(sorted_end_), at(end), sooner);
      sorted_end_ = end;
    }
  }

  // Rounds of up to kRound candidates (row_order_round in row order), each fixed (sets, lower bound against
  // the radius at its start) before any of its distances: the answers then
  // do not depend on how a round is evaluated (dri_query.h, distance_batch).
  void visit_candidates(QueryStats& st) {
    constexpr size_t kRound = QueryOptions::kRound;
    constexpr size_t kRoundsInTurn = 2;
    size_t n = candidates_.size();
    size_t next = 0, rounds = 0;
    while (next < n) {
      const double round_radius = radius_;
      round_.clear();
      // Row order: the radius is near its final value, and one round is
      // the unit the caller's workers share, so rounds are longer there.
      const size_t round_size = row_order_ ? std::max<size_t>(1, options_.row_order_round) : kRound;
      while (round_.size() < round_size && next < n) {
        sort_through(next);
        const Candidate& cand = candidates_[next];
        if (sets_ && sets_->dropped(cand.row)) {
          ++st.dropped_by_sets;
          ++next;
          continue;
        }
        if (cand.lb > round_radius) {
          if (row_order_) {  // rows in storage order: only this one is out
            ++st.dropped_by_lower_bound;
            ++next;
            continue;
          }
          st.dropped_by_lower_bound += n - next;  // the rest, in increasing lb
          next = n;
          break;
        }
        round_.push_back(next++);
      }
      if (round_.empty()) return;
      if (!tried_row_order_ && next >= options_.row_order_after && next < n) {
        switch_to_row_order(next, st);
        n = candidates_.size();
      }
      // Most queries end within their first rounds, where the radius is
      // still shrinking fast: those stay in turn; a long visit goes wide.
      if (options_.distance_batch && round_.size() > 1 && rounds >= kRoundsInTurn && batch_pays()) {
        evaluate_round_at_once(round_radius, next, st);
      } else if (options_.distance_batch && options_.batch_min_seconds > 0) {
        const auto started = std::chrono::steady_clock::now();
        evaluate_round_in_turn(st);
        in_turn_seconds_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
        in_turn_distances_ += round_.size();
      } else {
        evaluate_round_in_turn(st);
      }
      ++rounds;
    }
  }

  bool batch_pays() const {
    if (!(options_.batch_min_seconds > 0)) return true;
    return in_turn_distances_ > 0 &&
           static_cast<double>(round_.size()) * in_turn_seconds_ / static_cast<double>(in_turn_distances_) >=
               options_.batch_min_seconds;
  }

  // Candidates [next, n) that the radius keeps go in row order (the
  // round just fixed keeps its own order), when there are enough of them
  // for the scattered reads of a bound-order visit to cost more than the
  // radius gains from that order.
  void switch_to_row_order(size_t next, QueryStats& st) {
    tried_row_order_ = true;
    const double r = radius_;
    const auto tail = candidates_.begin() + static_cast<std::ptrdiff_t>(next);
    const auto kept = std::partition(tail, candidates_.end(), [r](const Candidate& c) { return c.lb <= r; });
    st.dropped_by_lower_bound += static_cast<uint64_t>(candidates_.end() - kept);
    candidates_.erase(kept, candidates_.end());  // the radius never grows back
    if (candidates_.size() - next <= options_.row_order_min) {
      sorted_end_ = next;  // few left: bound order (the partition may have reordered the sorted run)
      return;
    }
    std::sort(tail, candidates_.end(), [](const Candidate& a, const Candidate& b) { return a.row < b.row; });
    st.row_order_candidates = candidates_.size() - next;
    sorted_end_ = candidates_.size();
    row_order_ = true;
  }

  // One distance at a time, each abandoned at the radius as it shrinks.
  void evaluate_round_in_turn(QueryStats& st) {
    constexpr size_t kAhead = QueryOptions::kPrefetchAhead;
    for (size_t pos : round_) {
      if (options_.prefetch) {
        sort_through(pos + 3 * kAhead);
        for (int stage = 0; stage < 3; ++stage) {
          const size_t ahead = pos + kAhead * static_cast<size_t>(3 - stage);
          if (ahead < sorted_end_) options_.prefetch(cols_.ids[candidates_[ahead].row], stage);
        }
      }
      const size_t row = candidates_[pos].row;
      const ClipId clip = cols_.ids[row];
      const double d = dist_(clip, abandon_at(radius_, row));
      ++st.distances_computed;
      if (std::isinf(d)) ++st.distances_abandoned;
      take(clip, d, hub_score(d, offset(row), hub_weight_));
    }
  }

  // The whole round through distance_batch at the radius it started with,
  // then its hits in visit order. `next` = the first candidate after the
  // round, whose bookkeeping is prefetched meanwhile.
  void evaluate_round_at_once(double round_radius, size_t next, QueryStats& st) {
    round_clips_.clear();
    double abandon = round_radius;  // one value for the round: the loosest of its candidates'
    for (size_t pos : round_) {
      round_clips_.push_back(cols_.ids[candidates_[pos].row]);
      abandon = std::max(abandon, abandon_at(round_radius, candidates_[pos].row));
    }
    if (options_.prefetch) {  // bookkeeping only: later stages would stall here, before the workers start
      for (ClipId clip : round_clips_) options_.prefetch(clip, 0);
      sort_through(next + QueryOptions::kRound);
      for (size_t p = next; p < std::min(sorted_end_, next + QueryOptions::kRound); ++p)
        options_.prefetch(cols_.ids[candidates_[p].row], 0);
    }
    round_dist_.assign(round_clips_.size(), kInf);
    options_.distance_batch(round_clips_, abandon, round_dist_);
    for (size_t j = 0; j < round_clips_.size(); ++j) {
      ++st.distances_computed;
      if (std::isinf(round_dist_[j])) ++st.distances_abandoned;
      take(round_clips_[j], round_dist_[j], hub_score(round_dist_[j], offset(candidates_[round_[j]].row), hub_weight_));
    }
  }

  // A score <= the radius joins the k best and may shrink the radius. Sets
  // are not re-applied: each candidate's lower bound over all M stored
  // distances already drops every clip a set would.
  void take(ClipId clip, double d, double score) {
    if (!(score <= radius_)) return;
    best_.offer(clip, d, score);
    if (best_.full() && best_.worst() < radius_) radius_ = best_.worst();
  }

  const DriIndex& idx_;
  const RefColumns& cols_;
  std::span<const float> qd_;
  size_t k_;
  double slack_;
  const QueryDistance& dist_;
  const QueryOptions& options_;
  double hub_weight_, max_offset_;
  BestK best_;
  std::optional<SetPruner> sets_;
  // Parts of the bounds pass (collect_candidates: kBoundPartBlocks blocks)
  // and of the row_lower_bound pass (1 024 candidates).
  static constexpr size_t kPartCandidates = 1024;
  std::vector<std::vector<Candidate>> part_candidates_;
  std::vector<uint64_t> part_dropped_;
  std::vector<Candidate> candidates_;
  size_t sorted_end_ = 0;             // candidates_[0, sorted_end_) are in visit order
  bool row_order_ = false;            // the rest of the visit is in row order
  bool tried_row_order_ = false;      // switch_to_row_order ran (it runs once)
  double in_turn_seconds_ = 0;        // rounds evaluated in turn (timed when batch_min_seconds > 0)
  size_t in_turn_distances_ = 0;
  std::vector<size_t> round_;         // positions in candidates_ of the current round
  std::vector<ClipId> round_clips_;
  std::vector<double> round_dist_;
  double radius_ = kInf;
};

Result<std::vector<Hit>> knn_impl(Mode mode, const DriIndex& idx, std::span<const float> qd, size_t k,
                                  const QueryDistance& dist, const QueryOptions& options, QueryStats* stats) {
  QueryTimer timer(stats);
  MOCAPDB_RETURN_IF_ERROR(validate_query(idx, qd));
  MOCAPDB_RETURN_IF_ERROR(validate_hub_weight(options));
  Result<double> slack = effective_slack(idx, options);
  if (!slack.ok()) return slack.status();
  RefColumns owned;
  Result<const RefColumns*> cols = columns_for(idx, options, &owned);
  if (!cols.ok()) return cols.status();
  QueryStats st;
  st.clips = idx.rows.size();
  st.reference_distances = qd.size();
  std::vector<Hit> hits;
  if (k > 0 && !idx.rows.empty()) {
    hits = KnnSearch(mode, idx, **cols, qd, k, *slack, dist, options).run(st);
    const AnswerCheck check = check_answers(idx, **cols, qd, options, k, 0, hits);
    st.references_missed = check.references_missed;
    st.answer_slack_needed = check.slack_needed;
  }
  if (stats) *stats = st;
  return hits;
}

}  // namespace

Result<std::vector<Hit>> knn_query(const DriIndex& idx, std::span<const float> query_ref_dist, size_t k,
                                   const QueryDistance& dist, const QueryOptions& options, QueryStats* stats) {
  return knn_impl(Mode::kDoubleReference, idx, query_ref_dist, k, dist, options, stats);
}

Result<std::vector<Hit>> knn_query_one_way(const DriIndex& idx, std::span<const float> query_ref_dist, size_t k,
                                           const QueryDistance& dist, const QueryOptions& options,
                                           QueryStats* stats) {
  return knn_impl(Mode::kOneWay, idx, query_ref_dist, k, dist, options, stats);
}

}  // namespace mocapdb::index
