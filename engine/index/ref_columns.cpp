// make_ref_columns (see dri_query.h) and the check that a copy fits its index.
#include <string>

#include "engine/index/query_common.h"

namespace mocapdb::index {

RefColumns make_ref_columns(const DriIndex& idx) {
  RefColumns c;
  c.rows = idx.rows.size();
  c.refs = idx.references.size();
  c.stride = (c.rows + RefColumns::kBlock - 1) / RefColumns::kBlock * RefColumns::kBlock;
  c.ids.resize(c.rows);
  c.dist.assign(c.refs * c.stride, 0.0f);
  for (size_t i = 0; i < c.rows; ++i) {
    const ClipRow& row = idx.rows[i];
    c.ids[i] = row.clip;
    const size_t m = std::min(row.ref_dist.size(), c.refs);  // check_invariants: always M
    for (size_t j = 0; j < m; ++j) c.dist[j * c.stride + i] = row.ref_dist[j];
  }
  return c;
}

Status check_columns(const DriIndex& idx, const RefColumns& c) {
  if (c.rows != idx.rows.size() || c.refs != idx.references.size() || c.ids.size() != c.rows ||
      c.dist.size() != c.refs * c.stride || c.stride % RefColumns::kBlock != 0 || c.stride < c.rows) {
    return Status::InvalidArgument("reference columns (" + std::to_string(c.rows) + " rows x " +
                                   std::to_string(c.refs) + ") were not made from this index (" +
                                   std::to_string(idx.rows.size()) + " rows x " +
                                   std::to_string(idx.references.size()) + ")");
  }
  return Status::OK();
}

}  // namespace mocapdb::index
