#include "engine/embed/geodesic.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <string>

#include "engine/embed/parallel.h"

namespace mocapdb::embed {
namespace {

// Indexed 4-ary min-heap of (distance, node) with decrease-key: keys sit in
// the heap array itself (contiguous children, no indirection), the heap never
// holds more than n entries, and nothing is allocated per relaxation.
class DijkstraWorkspace {
 public:
  explicit DijkstraWorkspace(size_t n) : dist_(n), heap_(n), pos_(n) {}

  // Distances from source into dist(); returns the number of nodes reached.
  size_t run(const NeighborGraph& g, uint32_t source) {
    std::fill(dist_.begin(), dist_.end(), std::numeric_limits<double>::infinity());
    std::fill(pos_.begin(), pos_.end(), kAbsent);
    dist_[source] = 0;
    size_ = 0;
    push({0.0, source});
    size_t reached = 0;
    while (size_ > 0) {
      const Entry top = pop();
      ++reached;
      const Arc* arc = g.arcs.data() + g.offsets[top.node];
      const Arc* end = g.arcs.data() + g.offsets[top.node + 1];
      for (; arc != end; ++arc) {
        const uint32_t v = arc->target;
        const double alt = top.dist + arc->weight;
        if (alt < dist_[v]) {
          dist_[v] = alt;
          if (pos_[v] == kAbsent) push({alt, v}); else sift_up(pos_[v], {alt, v});
        }
      }
    }
    return reached;
  }
  const std::vector<double>& dist() const { return dist_; }

 private:
  struct Entry {
    double dist;
    uint32_t node;
  };
  static constexpr uint32_t kAbsent = UINT32_MAX;
  static constexpr uint32_t kDone = UINT32_MAX - 1;
  static constexpr size_t kArity = 4;

  void push(Entry e) { sift_up(size_++, e); }
  Entry pop() {
    Entry top = heap_[0];
    pos_[top.node] = kDone;
    if (--size_ > 0) sift_down(heap_[size_]);
    return top;
  }
  // Moves e up from slot i (a free slot or e's current one).
  void sift_up(size_t i, Entry e) {
    while (i > 0) {
      size_t parent = (i - 1) / kArity;
      if (!(e.dist < heap_[parent].dist)) break;
      place(i, heap_[parent]);
      i = parent;
    }
    place(i, e);
  }
  // Places e, taken from the end, starting at the root.
  void sift_down(Entry e) {
    size_t i = 0;
    for (;;) {
      size_t first = kArity * i + 1;
      if (first >= size_) break;
      size_t last = std::min(first + kArity, size_), best = first;
      for (size_t c = first + 1; c < last; ++c)
        if (heap_[c].dist < heap_[best].dist) best = c;
      if (!(heap_[best].dist < e.dist)) break;
      place(i, heap_[best]);
      i = best;
    }
    place(i, e);
  }
  void place(size_t i, Entry e) {
    heap_[i] = e;
    pos_[e.node] = static_cast<uint32_t>(i);
  }

  std::vector<double> dist_;
  std::vector<Entry> heap_;
  std::vector<uint32_t> pos_;  // slot in heap_, kAbsent (never seen) or kDone (settled)
  size_t size_ = 0;
};

// D = min(D, D^T), in tiles for cache locality.
void symmetrise_min(float* d, size_t n) {
  constexpr size_t kTile = 64;
  for (size_t i0 = 0; i0 < n; i0 += kTile)
    for (size_t j0 = i0; j0 < n; j0 += kTile)
      for (size_t i = i0; i < std::min(n, i0 + kTile); ++i)
        for (size_t j = std::max(j0, i + 1); j < std::min(n, j0 + kTile); ++j) {
          float m = std::min(d[i * n + j], d[j * n + i]);
          d[i * n + j] = m;
          d[j * n + i] = m;
        }
}

}  // namespace

Status all_pairs_geodesic(const NeighborGraph& graph, int threads, std::vector<float>* out) {
  const size_t n = graph.n;
  out->assign(n * n, 0.0f);
  std::atomic<size_t> unreachable_source{SIZE_MAX};
  const size_t chunk = 16;
  const size_t workers = worker_count(n, chunk, threads);
  std::vector<DijkstraWorkspace> work;
  work.reserve(workers);
  for (size_t w = 0; w < workers; ++w) work.emplace_back(n);
  parallel_for(n, chunk, threads, [&](size_t begin, size_t end, size_t worker) {
    DijkstraWorkspace& ws = work[worker];
    for (size_t s = begin; s < end; ++s) {
      if (ws.run(graph, static_cast<uint32_t>(s)) != n) unreachable_source.store(s);
      float* row = out->data() + s * n;
      const double* dist = ws.dist().data();
      for (size_t j = 0; j < n; ++j) row[j] = static_cast<float>(dist[j]);
    }
  });
  if (unreachable_source.load() != SIZE_MAX) {
    return Status::InvalidArgument("geodesic: graph is disconnected (from node " +
                                   std::to_string(unreachable_source.load()) + ")");
  }
  symmetrise_min(out->data(), n);
  return Status::OK();
}

}  // namespace mocapdb::embed
