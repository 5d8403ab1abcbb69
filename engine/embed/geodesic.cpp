#include "engine/embed/geodesic.h"

#include <algorithm>
#include <atomic>
#include <limits>
#include <string>

#if defined(__linux__)
#include <sys/mman.h>
#endif

#include "engine/embed/parallel.h"

namespace mocapdb::embed {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Sweeps over the hint order before the fix-up (measured on the real n = 8000
// graph: after 1 sweep ~40 % of the nodes need fixing, after 2 ~4 %, after
// 3 ~0.6 %, but the third sweep costs more than it saves).
constexpr int kHintSweeps = 2;

// Indexed 4-ary min-heap of (distance, node) with decrease-key: keys in the
// heap array itself, never more than n entries, no allocation per run.
class NodeHeap {
 public:
  explicit NodeHeap(size_t n) : heap_(n), pos_(n, kAbsent) {}

  // After the heap ran empty: forgets the given settled nodes (callers pass
  // every node they settled, so no per-run O(n) clear is needed).
  void forget(const uint32_t* nodes, size_t count) {
    for (size_t i = 0; i < count; ++i) pos_[nodes[i]] = kAbsent;
  }
  bool empty() const { return size_ == 0; }
  bool settled(uint32_t v) const { return pos_[v] == kDone; }
  // Inserts v or lowers its key; REQUIRES v not settled.
  void push_or_lower(double d, uint32_t v) {
    sift_up(pos_[v] == kAbsent ? size_++ : pos_[v], {d, v});
  }
  // Removes the minimum and marks it settled.
  uint32_t pop(double* d) {
    const Entry top = heap_[0];
    pos_[top.node] = kDone;
    if (--size_ > 0) sift_down(heap_[size_]);
    *d = top.dist;
    return top.node;
  }

 private:
  struct Entry {
    double dist;
    uint32_t node;
  };
  static constexpr uint32_t kAbsent = UINT32_MAX;
  static constexpr uint32_t kDone = UINT32_MAX - 1;
  static constexpr size_t kArity = 4;

  void sift_up(size_t i, Entry e) {
    while (i > 0) {
      size_t parent = (i - 1) / kArity;
      if (!(e.dist < heap_[parent].dist)) break;
      place(i, heap_[parent]);
      i = parent;
    }
    place(i, e);
  }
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

  std::vector<Entry> heap_;
  std::vector<uint32_t> pos_;  // slot in heap_, kAbsent or kDone
  size_t size_ = 0;
};

// Per-worker scratch. Distances are accumulated in double and rounded once
// into the caller's float output row.
class GeodesicWorkspace {
 public:
  explicit GeodesicWorkspace(size_t n) : heap_(n), order_(n), fixed_(n), relaxed_(n), dist_(n) {}

  // Dijkstra from source into dist; records the settle order for hinted
  // runs. Returns the number of nodes reached.
  size_t dijkstra(const NeighborGraph& g, uint32_t source, float* row) {
    double* dist = dist_.data();
    std::fill(dist, dist + g.n, kInf);
    dist[source] = 0;
    heap_.push_or_lower(0, source);
    order_size_ = 0;
    drain(g, dist, [&](uint32_t u) { order_[order_size_++] = u; });
    heap_.forget(order_.data(), order_size_);
    for (size_t j = 0; j < g.n; ++j) row[j] = static_cast<float>(dist[j]);
    return order_size_;
  }

  // Same distances from source, guided by the settle order of the last
  // dijkstra() (a nearby source): kHintSweeps branch-free relaxation sweeps in
  // that order (skipping nodes whose distance has not changed since they were
  // last relaxed, which would be no-ops), then a Dijkstra-ordered fix-up from
  // every node whose distance dropped after it was last relaxed.
  void hinted(const NeighborGraph& g, uint32_t source, float* row) {
    double* dist = dist_.data();
    std::fill(dist, dist + g.n, kInf);
    std::fill(relaxed_.begin(), relaxed_.end(), kInf);
    dist[source] = 0;
    for (int sweep = 0; sweep < kHintSweeps; ++sweep)
      for (size_t i = 0; i < order_size_; ++i) relax_all(g, order_[i], dist);
    for (size_t i = 0; i < order_size_; ++i) {
      const uint32_t v = order_[i];
      if (dist[v] < relaxed_[v]) heap_.push_or_lower(dist[v], v);
    }
    size_t fixed = 0;
    drain(g, dist, [&](uint32_t u) { fixed_[fixed++] = u; });
    heap_.forget(fixed_.data(), fixed);
    for (size_t j = 0; j < g.n; ++j) row[j] = static_cast<float>(dist[j]);
  }

 private:
  void relax_all(const NeighborGraph& g, uint32_t u, double* dist) {
    const double du = dist[u];
    if (du == relaxed_[u]) return;  // unreached, or unchanged since: a no-op
    relaxed_[u] = du;
    const Arc* arc = g.arcs.data() + g.offsets[u];
    const Arc* end = g.arcs.data() + g.offsets[u + 1];
    for (; arc != end; ++arc) {
      const double alt = du + arc->weight;
      double& dv = dist[arc->target];
      dv = alt < dv ? alt : dv;
    }
  }

  // Pops until the heap is empty, relaxing each popped node's arcs.
  template <typename OnSettle>
  void drain(const NeighborGraph& g, double* dist, OnSettle on_settle) {
    while (!heap_.empty()) {
      double du;
      const uint32_t u = heap_.pop(&du);
      on_settle(u);
      const Arc* arc = g.arcs.data() + g.offsets[u];
      const Arc* end = g.arcs.data() + g.offsets[u + 1];
      for (; arc != end; ++arc) {
        const uint32_t v = arc->target;
        const double alt = du + arc->weight;
        if (alt < dist[v] && !heap_.settled(v)) {
          dist[v] = alt;
          heap_.push_or_lower(alt, v);
        }
      }
    }
  }

  NodeHeap heap_;
  std::vector<uint32_t> order_;  // settle order of the last dijkstra()
  std::vector<uint32_t> fixed_;  // nodes settled by the last fix-up
  size_t order_size_ = 0;
  std::vector<double> relaxed_;  // distance each node had when last relaxed
  std::vector<double> dist_;
};

// Greedy dominating set in index order: each node is a centre or adjacent
// to one; a non-centre joins its nearest adjacent centre (lowest index on
// ties). Returns clusters as CSR: members of cluster c are
// members[first[c] .. first[c+1]), the centre first.
void cluster_by_centres(const NeighborGraph& g, std::vector<uint32_t>* members,
                        std::vector<size_t>* first) {
  const size_t n = g.n;
  std::vector<char> centre(n, 0), covered(n, 0);
  for (size_t u = 0; u < n; ++u) {
    if (covered[u]) continue;
    centre[u] = covered[u] = 1;
    for (size_t a = g.offsets[u]; a < g.offsets[u + 1]; ++a) covered[g.arcs[a].target] = 1;
  }
  std::vector<uint32_t> owner(n, UINT32_MAX);
  for (size_t u = 0; u < n; ++u) {
    if (centre[u]) { owner[u] = static_cast<uint32_t>(u); continue; }
    float best = std::numeric_limits<float>::infinity();
    for (size_t a = g.offsets[u]; a < g.offsets[u + 1]; ++a) {
      const Arc& arc = g.arcs[a];
      if (centre[arc.target] && (arc.weight < best || (arc.weight == best && arc.target < owner[u]))) {
        best = arc.weight;
        owner[u] = arc.target;
      }
    }
  }
  std::vector<size_t> slot(n, 0);  // cluster index of each centre
  first->assign(1, 0);
  for (size_t u = 0; u < n; ++u)
    if (centre[u]) { slot[u] = first->size() - 1; first->push_back(0); }
  for (size_t u = 0; u < n; ++u) ++(*first)[slot[owner[u]] + 1];
  for (size_t c = 1; c < first->size(); ++c) (*first)[c] += (*first)[c - 1];
  members->assign(n, 0);
  std::vector<size_t> fill(first->begin(), first->end() - 1);
  for (size_t u = 0; u < n; ++u)
    if (centre[u]) (*members)[fill[slot[u]]++] = static_cast<uint32_t>(u);
  for (size_t u = 0; u < n; ++u)
    if (!centre[u]) (*members)[fill[slot[owner[u]]]++] = static_cast<uint32_t>(u);
}

// n x n zeros; on Linux the fresh allocation is first offered to
// transparent huge pages (the matrix is written once, row by row: with 4 KB
// pages the page faults alone were ~8 % of the geodesic time at n = 8000).
void allocate_output(std::vector<float>* out, size_t n) {
  out->clear();
  out->shrink_to_fit();
  out->reserve(n * n);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  constexpr uintptr_t kPage = 4096;
  const auto begin = (reinterpret_cast<uintptr_t>(out->data()) + kPage - 1) & ~(kPage - 1);
  const auto end = (reinterpret_cast<uintptr_t>(out->data() + n * n)) & ~(kPage - 1);
  if (end > begin) (void)madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);  // a hint only
#endif
  out->resize(n * n, 0.0f);
}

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
  allocate_output(out, n);
  std::vector<uint32_t> members;
  std::vector<size_t> first;
  cluster_by_centres(graph, &members, &first);
  const size_t clusters = first.size() - 1;
  std::atomic<size_t> unreachable_source{SIZE_MAX};
  const size_t chunk = 1;
  const size_t workers = worker_count(clusters, chunk, threads);
  std::vector<GeodesicWorkspace> work;
  work.reserve(workers);
  for (size_t w = 0; w < workers; ++w) work.emplace_back(n);
  parallel_for(clusters, chunk, threads, [&](size_t begin, size_t end, size_t worker) {
    GeodesicWorkspace& ws = work[worker];
    for (size_t c = begin; c < end; ++c) {
      const uint32_t centre = members[first[c]];
      if (ws.dijkstra(graph, centre, out->data() + centre * n) != n) unreachable_source.store(centre);
      for (size_t m = first[c] + 1; m < first[c + 1]; ++m)
        ws.hinted(graph, members[m], out->data() + members[m] * n);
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
