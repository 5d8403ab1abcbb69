// The Isomap neighbourhood graph: exact kNN edges (Euclidean weights),
// symmetrised, with disconnected components joined through their closest
// pairs (Boruvka over components: each round adds, for every component, the
// shortest edge to any other component, i.e. a minimum spanning forest of the
// component graph), so every geodesic is finite.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "engine/embed/knn.h"

namespace mocapdb::embed {

// One directed half of an edge. The weight is the exact Euclidean distance
// rounded to float: geodesics are stored as float32 anyway, and 8-byte arcs
// keep Dijkstra's adjacency scans dense in cache.
struct Arc {
  uint32_t target;
  float weight;
};

// Undirected graph in CSR form; each edge is stored in both directions and
// each adjacency list is sorted by target.
struct NeighborGraph {
  size_t n = 0;
  std::vector<size_t> offsets;    // n + 1
  std::vector<Arc> arcs;
};

struct NeighborGraphInfo {
  size_t components = 1;      // before joining
  size_t bridges = 0;         // edges added to join them
  double knn_radius = 0;      // median over rows of the distance to the k-th neighbour
  size_t exact_scans = 0;     // kNN queries the float screen could not settle
};

// Builds the graph over the searcher's base rows (the training rows).
// REQUIRES: rows are pairwise distinct, 1 <= k < searcher.n().
NeighborGraph build_neighbor_graph(const KnnSearcher& searcher, const float* rows, size_t k,
                                   int threads, NeighborGraphInfo* info);

}  // namespace mocapdb::embed
