#include "engine/embed/geodesic.h"

#include <atomic>
#include <cmath>
#include <limits>
#include <string>

#include "engine/embed/parallel.h"

namespace mocapdb::embed {
namespace {

// Indexed binary min-heap over node ids keyed by dist[]; supports
// decrease-key, so the heap never holds more than n entries and nothing is
// allocated per relaxation.
class DijkstraWorkspace {
 public:
  explicit DijkstraWorkspace(size_t n) : dist_(n), heap_(n), pos_(n, kAbsent) {}

  // Distances from source into dist(); returns the number of nodes reached.
  size_t run(const NeighborGraph& g, uint32_t source) {
    std::fill(dist_.begin(), dist_.end(), std::numeric_limits<double>::infinity());
    std::fill(pos_.begin(), pos_.end(), kAbsent);
    dist_[source] = 0;
    size_ = 0;
    push(source);
    size_t reached = 0;
    while (size_ > 0) {
      uint32_t u = pop();
      ++reached;
      const double du = dist_[u];
      for (size_t p = g.offsets[u]; p < g.offsets[u + 1]; ++p) {
        uint32_t v = g.targets[p];
        double alt = du + g.weights[p];
        if (alt < dist_[v]) {
          dist_[v] = alt;
          if (pos_[v] == kAbsent) push(v); else sift_up(pos_[v]);
        }
      }
    }
    return reached;
  }
  const std::vector<double>& dist() const { return dist_; }

 private:
  static constexpr uint32_t kAbsent = UINT32_MAX;
  static constexpr uint32_t kDone = UINT32_MAX - 1;

  void push(uint32_t v) {
    heap_[size_] = v;
    pos_[v] = static_cast<uint32_t>(size_);
    sift_up(size_++);
  }
  uint32_t pop() {
    uint32_t top = heap_[0];
    pos_[top] = kDone;
    if (--size_ > 0) {
      heap_[0] = heap_[size_];
      pos_[heap_[0]] = 0;
      sift_down(0);
    }
    return top;
  }
  void sift_up(size_t i) {
    uint32_t v = heap_[i];
    while (i > 0) {
      size_t parent = (i - 1) / 2;
      if (!(dist_[v] < dist_[heap_[parent]])) break;
      place(i, heap_[parent]);
      i = parent;
    }
    place(i, v);
  }
  void sift_down(size_t i) {
    uint32_t v = heap_[i];
    for (;;) {
      size_t child = 2 * i + 1;
      if (child >= size_) break;
      if (child + 1 < size_ && dist_[heap_[child + 1]] < dist_[heap_[child]]) ++child;
      if (!(dist_[heap_[child]] < dist_[v])) break;
      place(i, heap_[child]);
      i = child;
    }
    place(i, v);
  }
  void place(size_t i, uint32_t v) {
    heap_[i] = v;
    pos_[v] = static_cast<uint32_t>(i);
  }

  std::vector<double> dist_;
  std::vector<uint32_t> heap_;
  std::vector<uint32_t> pos_;  // index in heap_, kAbsent (never seen) or kDone (settled)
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
