// Geodesic distances of Isomap: Dijkstra from every node of the neighbour
// graph, parallel over sources.
//
// Edge weights are float (see Arc); paths are accumulated in double and
// stored as float32: the inputs are
// float32 features, so a float32 geodesic (relative precision 6e-8) carries
// all the information they have, and it halves the largest array of the model
// (n x n) and the memory traffic of every extension (k geodesic rows per new
// frame). The stored matrix is made exactly symmetric (min of the two
// directions), so MDS and the extension read the very same numbers.
#pragma once

#include <cstddef>
#include <vector>

#include "engine/embed/neighbor_graph.h"
#include "mocapdb/status.h"

namespace mocapdb::embed {

// out: n x n row-major, symmetric, zero diagonal.
// Errors: InvalidArgument if the graph is disconnected (a node unreachable).
Status all_pairs_geodesic(const NeighborGraph& graph, int threads, std::vector<float>* out);

}  // namespace mocapdb::embed
