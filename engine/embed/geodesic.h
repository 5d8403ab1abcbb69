// Geodesic distances of Isomap: single-source shortest paths from every node
// of the neighbour graph, parallel over clusters of sources.
//
// Method: a greedy dominating set of "centres" (every node is a centre or
// adjacent to one) partitions the nodes into clusters. A centre runs Dijkstra
// and records its settle order; each other member of its cluster reuses that
// order as a hint: two branch-free relaxation sweeps in that order, then a
// Dijkstra-ordered fix-up from every node whose distance dropped after it was
// last relaxed (a label-correcting method, so it ends at the same fixed
// point). With non-negative weights and monotone rounded addition the
// shortest-path fixed point is unique, so every row is bit-identical to plain
// Dijkstra's whatever the hint, the cluster layout or the thread count
// (tests/embed/geodesic_test.cpp checks it against a textbook Dijkstra).
//
// Edge weights are float (see Arc); paths are accumulated in double (measured:
// float accumulation is ~10 % faster but triples the training-row extension
// error, 3.7e-7 -> 1.0e-6 at n = 4000) and stored as float32: the inputs are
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

// out: n x n row-major, symmetric, zero diagonal. threads: 0 = hardware.
// REQUIRES: finite non-negative weights; offsets/arcs a valid CSR over n.
// Memory: the output plus ~(24 n) bytes of scratch per worker.
// Errors: InvalidArgument if the graph is disconnected (a node unreachable).
Status all_pairs_geodesic(const NeighborGraph& graph, int threads, std::vector<float>* out);

}  // namespace mocapdb::embed
