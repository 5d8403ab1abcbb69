#include <doctest/doctest.h>

#include <algorithm>
#include <cstring>
#include <functional>
#include <limits>
#include <queue>
#include <random>
#include <string>
#include <tuple>
#include <vector>

#include "embed_test_util.h"
#include "engine/embed/geodesic.h"
#include "engine/embed/knn.h"
#include "engine/embed/neighbor_graph.h"

using mocapdb::embed::all_pairs_geodesic;
using mocapdb::embed::Arc;
using mocapdb::embed::NeighborGraph;

namespace {

struct Edge {
  uint32_t a, b;
  float w;
};

// CSR with both directions of every edge, each list sorted by target.
NeighborGraph make_graph(size_t n, const std::vector<Edge>& edges) {
  std::vector<std::vector<Arc>> adj(n);
  for (const Edge& e : edges) {
    adj[e.a].push_back({e.b, e.w});
    adj[e.b].push_back({e.a, e.w});
  }
  NeighborGraph g;
  g.n = n;
  g.offsets.push_back(0);
  for (auto& list : adj) {
    std::sort(list.begin(), list.end(), [](const Arc& x, const Arc& y) { return x.target < y.target; });
    g.arcs.insert(g.arcs.end(), list.begin(), list.end());
    g.offsets.push_back(g.arcs.size());
  }
  return g;
}

// Textbook Dijkstra (binary heap, lazy deletion), double sums rounded once,
// then min(D, D^T): the result all_pairs_geodesic must reproduce bit for bit.
std::vector<float> reference_geodesic(const NeighborGraph& g) {
  const size_t n = g.n;
  std::vector<float> out(n * n);
  using Item = std::pair<double, uint32_t>;
  for (size_t s = 0; s < n; ++s) {
    std::vector<double> dist(n, std::numeric_limits<double>::infinity());
    std::priority_queue<Item, std::vector<Item>, std::greater<>> queue;
    dist[s] = 0;
    queue.push({0.0, static_cast<uint32_t>(s)});
    while (!queue.empty()) {
      auto [d, u] = queue.top();
      queue.pop();
      if (d > dist[u]) continue;
      for (size_t a = g.offsets[u]; a < g.offsets[u + 1]; ++a) {
        const double alt = d + g.arcs[a].weight;
        if (alt < dist[g.arcs[a].target]) {
          dist[g.arcs[a].target] = alt;
          queue.push({alt, g.arcs[a].target});
        }
      }
    }
    for (size_t j = 0; j < n; ++j) out[s * n + j] = static_cast<float>(dist[j]);
  }
  for (size_t i = 0; i < n; ++i)
    for (size_t j = i + 1; j < n; ++j) out[i * n + j] = out[j * n + i] = std::min(out[i * n + j], out[j * n + i]);
  return out;
}

// Connected random graph: a random spanning tree plus extra edges, weights
// not metric (log-uniform over 4 decades, some exactly 0), plus one hub.
NeighborGraph random_graph(size_t n, size_t extra, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0, 1);
  auto weight = [&] { return unit(rng) < 0.02 ? 0.0f : static_cast<float>(std::pow(10.0, 4 * unit(rng) - 2)); };
  std::vector<Edge> edges;
  for (uint32_t v = 1; v < n; ++v) edges.push_back({static_cast<uint32_t>(rng() % v), v, weight()});
  for (size_t e = 0; e < extra; ++e) {
    uint32_t a = static_cast<uint32_t>(rng() % n), b = static_cast<uint32_t>(rng() % n);
    if (a != b) edges.push_back({a, b, weight()});
  }
  for (uint32_t v = 1; v < n; v += 3) edges.push_back({0, v, weight()});
  // Keep one edge per pair (the CSR of the real graph has no parallel arcs).
  std::sort(edges.begin(), edges.end(), [](const Edge& x, const Edge& y) {
    return std::minmax(x.a, x.b) < std::minmax(y.a, y.b);
  });
  edges.erase(std::unique(edges.begin(), edges.end(),
                          [](const Edge& x, const Edge& y) { return std::minmax(x.a, x.b) == std::minmax(y.a, y.b); }),
              edges.end());
  return make_graph(n, edges);
}

bool same_bytes(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

}  // namespace

TEST_CASE("geodesic: random non-metric graphs equal textbook Dijkstra bit for bit") {
  for (auto [n, extra, seed] : {std::tuple<size_t, size_t, uint64_t>{2, 0, 1}, {7, 5, 2}, {60, 40, 3},
                                {300, 900, 4}, {500, 3000, 5}}) {
    CAPTURE(n);
    NeighborGraph g = random_graph(n, extra, seed);
    std::vector<float> got;
    REQUIRE(all_pairs_geodesic(g, 2, &got).ok());
    CHECK(same_bytes(got, reference_geodesic(g)));
  }
}

TEST_CASE("geodesic: swiss-roll kNN graph equals textbook Dijkstra for every thread count") {
  auto roll = mocapdb::embed::testing::make_swiss_roll(1200, 77);
  mocapdb::embed::KnnSearcher searcher(roll.points.data(), 1200, 3);
  mocapdb::embed::NeighborGraphInfo info;
  NeighborGraph g = mocapdb::embed::build_neighbor_graph(searcher, roll.points.data(), 8, 2, &info);
  const std::vector<float> want = reference_geodesic(g);
  for (int threads : {1, 2, 3, 8}) {
    CAPTURE(threads);
    std::vector<float> got;
    REQUIRE(all_pairs_geodesic(g, threads, &got).ok());
    CHECK(same_bytes(got, want));
  }
}

TEST_CASE("geodesic: single node, and a disconnected graph is refused with the node named") {
  std::vector<float> out;
  REQUIRE(all_pairs_geodesic(make_graph(1, {}), 1, &out).ok());
  CHECK(out == std::vector<float>{0.0f});

  // Two triangles, no edge between them.
  NeighborGraph split = make_graph(6, {{0, 1, 1}, {1, 2, 1}, {0, 2, 1.5f}, {3, 4, 1}, {4, 5, 2}, {3, 5, 2}});
  auto status = all_pairs_geodesic(split, 2, &out);
  REQUIRE(status.IsInvalidArgument());
  CHECK(status.ToString().find("disconnected") != std::string::npos);
}
