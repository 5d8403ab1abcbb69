#include "engine/embed/neighbor_graph.h"

#include <algorithm>
#include <limits>
#include <numeric>
#include <tuple>

#include "engine/embed/parallel.h"

namespace mocapdb::embed {
namespace {

struct Edge {
  uint32_t a, b;  // a < b
  double w;
};

class UnionFind {
 public:
  explicit UnionFind(size_t n) : parent_(n) { std::iota(parent_.begin(), parent_.end(), 0u); }
  uint32_t find(uint32_t x) {
    while (parent_[x] != x) x = parent_[x] = parent_[parent_[x]];
    return x;
  }
  bool unite(uint32_t a, uint32_t b) {
    a = find(a);
    b = find(b);
    if (a == b) return false;
    parent_[std::max(a, b)] = std::min(a, b);
    return true;
  }

 private:
  std::vector<uint32_t> parent_;
};

// For every row, its k nearest other rows (or nearest row of another group).
void knn_all_rows(const KnnSearcher& searcher, const float* rows, size_t k,
                  const KnnExclusion& exclusion, int threads, std::vector<uint32_t>& index,
                  std::vector<double>& dist, size_t* exact_scans) {
  const size_t n = searcher.n(), dims = searcher.dims();
  index.resize(n * k);
  dist.resize(n * k);
  const size_t chunk = KnnSearcher::kQueryBlock;
  std::vector<KnnScratch> scratch(worker_count(n, chunk, threads));
  parallel_for(n, chunk, threads, [&](size_t begin, size_t end, size_t worker) {
    KnnExclusion local{exclusion.base_group, exclusion.query_group ? exclusion.query_group + begin : nullptr};
    searcher.search(rows + begin * dims, end - begin, k, local, index.data() + begin * k,
                    dist.data() + begin * k, scratch[worker]);
  });
  for (const auto& s : scratch) *exact_scans += s.exact_scans;
}

// Joins components until one is left; returns the bridges added.
size_t join_components(const KnnSearcher& searcher, const float* rows, int threads,
                       std::vector<Edge>& edges, NeighborGraphInfo* info) {
  const size_t n = searcher.n();
  UnionFind uf(n);
  for (const Edge& e : edges) uf.unite(e.a, e.b);
  std::vector<uint32_t> label(n);
  auto relabel = [&] {
    size_t count = 0;
    for (uint32_t i = 0; i < n; ++i) {
      label[i] = uf.find(i);
      count += label[i] == i;
    }
    return count;
  };
  size_t components = relabel();
  info->components = components;
  size_t bridges = 0;
  std::vector<uint32_t> index;
  std::vector<double> dist;
  while (components > 1) {
    knn_all_rows(searcher, rows, 1, {label.data(), label.data()}, threads, index, dist,
                 &info->exact_scans);
    // Cheapest outgoing edge per component, ties broken by the row pair.
    std::vector<std::tuple<double, uint32_t, uint32_t>> best(n, {std::numeric_limits<double>::infinity(), 0, 0});
    for (uint32_t i = 0; i < n; ++i) {
      uint32_t j = index[i];
      auto cand = std::make_tuple(dist[i], std::min(i, j), std::max(i, j));
      if (cand < best[label[i]]) best[label[i]] = cand;
    }
    for (uint32_t c = 0; c < n; ++c) {
      if (label[c] != c) continue;
      auto [w, a, b] = best[c];
      if (uf.unite(a, b)) {
        edges.push_back({a, b, w});
        ++bridges;
      }
    }
    components = relabel();
  }
  return bridges;
}

NeighborGraph to_csr(size_t n, const std::vector<Edge>& edges) {
  NeighborGraph g;
  g.n = n;
  g.offsets.assign(n + 1, 0);
  for (const Edge& e : edges) {
    ++g.offsets[e.a + 1];
    ++g.offsets[e.b + 1];
  }
  for (size_t i = 0; i < n; ++i) g.offsets[i + 1] += g.offsets[i];
  g.arcs.resize(g.offsets[n]);
  std::vector<size_t> fill(g.offsets.begin(), g.offsets.end() - 1);
  for (const Edge& e : edges) {
    g.arcs[fill[e.a]++] = {e.b, static_cast<float>(e.w)};
    g.arcs[fill[e.b]++] = {e.a, static_cast<float>(e.w)};
  }
  for (size_t i = 0; i < n; ++i)
    std::sort(g.arcs.begin() + static_cast<std::ptrdiff_t>(g.offsets[i]),
              g.arcs.begin() + static_cast<std::ptrdiff_t>(g.offsets[i + 1]),
              [](const Arc& x, const Arc& y) { return x.target < y.target; });
  return g;
}

}  // namespace

NeighborGraph build_neighbor_graph(const KnnSearcher& searcher, const float* rows, size_t k,
                                   int threads, NeighborGraphInfo* info) {
  const size_t n = searcher.n();
  std::vector<uint32_t> self(n);
  std::iota(self.begin(), self.end(), 0u);
  std::vector<uint32_t> index;
  std::vector<double> dist;
  knn_all_rows(searcher, rows, k, {self.data(), self.data()}, threads, index, dist,
               &info->exact_scans);

  std::vector<double> kth(n);
  for (size_t i = 0; i < n; ++i) kth[i] = dist[i * k + k - 1];
  std::nth_element(kth.begin(), kth.begin() + static_cast<std::ptrdiff_t>(n / 2), kth.end());
  info->knn_radius = kth[n / 2];

  std::vector<Edge> edges;
  edges.reserve(n * k);
  for (uint32_t i = 0; i < n; ++i) {
    for (size_t p = 0; p < k; ++p) {
      uint32_t j = index[i * k + p];
      edges.push_back({std::min(i, j), std::max(i, j), dist[i * k + p]});
    }
  }
  auto key = [](const Edge& e) { return std::make_pair(e.a, e.b); };
  std::sort(edges.begin(), edges.end(), [&](const Edge& x, const Edge& y) { return key(x) < key(y); });
  edges.erase(std::unique(edges.begin(), edges.end(),
                          [&](const Edge& x, const Edge& y) { return key(x) == key(y); }),
              edges.end());
  info->bridges = join_components(searcher, rows, threads, edges, info);
  std::sort(edges.begin(), edges.end(), [&](const Edge& x, const Edge& y) { return key(x) < key(y); });
  return to_csr(n, edges);
}

}  // namespace mocapdb::embed
