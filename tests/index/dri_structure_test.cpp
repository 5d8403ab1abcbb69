// Structure of a built index: FAR/NEAR membership, reference choice with
// ω-exclusion, reference lists, and clear errors on bad input.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <set>

#include "engine/index/dri.h"
#include "engine/index/dri_query.h"
#include "point_cloud.h"

namespace mocapdb::index {
namespace {

using testing::make_cloud;
using testing::Metric;
using testing::PointCloud;

TEST_CASE("FAR/NEAR sets hold exactly the clips beyond mu +- omega") {
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    CAPTURE(seed);
    const PointCloud cloud = make_cloud(seed, 800, 6, 8, Metric::kEuclidean);
    DriParams p;
    p.references = 12;
    p.seed = seed;
    auto idx = build_dri(cloud.ids, cloud.pair(), p);
    REQUIRE(idx.ok());
    REQUIRE(check_invariants(*idx).ok());
    REQUIRE(idx->far.size() == idx->references.size());
    size_t nonempty = 0;
    for (size_t j = 0; j < idx->references.size(); ++j) {
      const Reference& r = idx->references[j];
      CHECK(r.omega == doctest::Approx(p.omega * idx->scale));
      CHECK(std::is_sorted(idx->far[j].begin(), idx->far[j].end()));
      for (ClipId c : idx->far[j]) {
        CHECK(find_row(*idx, c)->ref_dist[j] > r.mu + r.omega);
        CHECK(cloud.exact(cloud.points.at(r.clip), c) > r.mu + r.omega - 1e-4);
      }
      for (ClipId c : idx->near[j]) CHECK(find_row(*idx, c)->ref_dist[j] < r.mu - r.omega);
      // Disjoint, and every clip outside both is within mu ± omega.
      for (const ClipRow& row : idx->rows) {
        const bool far = std::binary_search(idx->far[j].begin(), idx->far[j].end(), row.clip);
        const bool near = std::binary_search(idx->near[j].begin(), idx->near[j].end(), row.clip);
        CHECK(!(far && near));
        CHECK(far == in_far(r, row.ref_dist[j]));
        CHECK(near == in_near(r, row.ref_dist[j]));
      }
      nonempty += !idx->far[j].empty() && !idx->near[j].empty();
    }
    CHECK(nonempty > 0);
  }
}

TEST_CASE("check_invariants reports a damaged set or row") {
  const PointCloud cloud = make_cloud(5, 300, 4, 4, Metric::kEuclidean);
  auto built = build_dri(cloud.ids, cloud.pair(), DriParams{});
  REQUIRE(built.ok());
  size_t j = 0;
  while (built->far[j].empty()) ++j;
  {
    DriIndex idx = *built;
    idx.far[j].pop_back();
    CHECK(check_invariants(idx).IsCorruption());
  }
  {
    DriIndex idx = *built;
    idx.near[j].push_back(idx.far[j].back());
    CHECK(check_invariants(idx).IsCorruption());
  }
  {
    DriIndex idx = *built;
    idx.rows[3].ref_list.push_back(idx.rows[3].ref_list.front());
    CHECK(check_invariants(idx).IsCorruption());
  }
  {
    DriIndex idx = *built;
    idx.rows[7].ref_dist.pop_back();
    CHECK(check_invariants(idx).IsCorruption());
  }
}

TEST_CASE("References are distinct and respect omega-exclusion") {
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    CAPTURE(seed);
    const PointCloud cloud = make_cloud(seed, 600, 5, 6, Metric::kEuclidean);
    DriParams p;
    p.references = 24;
    p.omega = 0.3;  // large, so the exclusion bites
    p.min_benefit = 0;
    p.seed = seed;
    auto idx = build_dri(cloud.ids, cloud.pair(), p);
    REQUIRE(idx.ok());
    const auto& refs = idx->references;
    CHECK(refs.size() >= 2);
    CHECK(refs.size() <= 24);
    std::set<ClipId> distinct;
    for (const Reference& r : refs) distinct.insert(r.clip);
    CHECK(distinct.size() == refs.size());
    const double omega = refs[0].omega;
    for (size_t a = 0; a < refs.size(); ++a) {
      const auto& pa = cloud.points.at(refs[a].clip);
      double farthest = 0;
      for (ClipId c : cloud.ids) farthest = std::max(farthest, cloud.exact(pa, c));
      for (size_t b = a + 1; b < refs.size(); ++b) {  // chosen later, so not excluded by a
        const double d = cloud.exact(pa, refs[b].clip);
        CHECK(d > omega * (1 - 1e-6));
        CHECK(d < (farthest - omega) * (1 + 1e-6));
      }
    }
  }
}

TEST_CASE("Reference lists are distinct, sized m_s, and benefit-dropped references are gone") {
  const PointCloud cloud = make_cloud(9, 800, 8, 10, Metric::kEuclidean);
  DriParams p;
  p.references = 32;
  p.per_clip_refs = 6;
  p.min_benefit = 20;  // high: most references cannot abandon 20 clips per sample query
  auto idx = build_dri(cloud.ids, cloud.pair(), p);
  REQUIRE(idx.ok());
  REQUIRE(check_invariants(*idx).ok());
  CHECK(idx->references.size() < 32);
  CHECK(idx->references.size() >= 6);
  for (const ClipRow& row : idx->rows) CHECK(row.ref_list.size() == 6);
  uint64_t total = 0;
  for (const Reference& r : idx->references) total += r.benefit;
  CHECK(total > 0);
  CHECK(idx->samples.size() == 64);
  for (const SampleQuery& q : idx->samples) CHECK(find_row(*idx, q.clip)->ref_dist == q.ref_dist);
}

TEST_CASE("Bad input gets a clear error, never a crash") {
  const PointCloud cloud = make_cloud(3, 200, 4, 3, Metric::kEuclidean);
  CHECK(build_dri({}, cloud.pair(), DriParams{}).status().IsInvalidArgument());
  std::vector<ClipId> twice = {cloud.ids[0], cloud.ids[1], cloud.ids[0]};
  CHECK(build_dri(twice, cloud.pair(), DriParams{}).status().IsInvalidArgument());
  DriParams zero;
  zero.references = 0;
  CHECK(build_dri(cloud.ids, cloud.pair(), zero).status().IsInvalidArgument());
  DriParams nan_omega;
  nan_omega.omega = NAN;
  CHECK(build_dri(cloud.ids, cloud.pair(), nan_omega).status().IsInvalidArgument());
  auto nan_oracle = [](ClipId, ClipId, double) { return NAN; };
  auto bad = build_dri(cloud.ids, nan_oracle, DriParams{});
  REQUIRE(!bad.ok());
  CHECK(bad.status().IsInvalidArgument());
  CHECK(bad.status().message().find("nan") != std::string::npos);

  auto idx = build_dri(cloud.ids, cloud.pair(), DriParams{});
  REQUIRE(idx.ok());
  const size_t m = idx->references.size();
  const auto q = cloud.points.at(cloud.ids[0]);
  std::vector<float> qd = cloud.ref_dist(*idx, q);
  std::vector<float> short_qd(qd.begin(), qd.end() - 1);
  CHECK(knn_query(*idx, short_qd, 5, cloud.to(q), {}, nullptr).status().IsInvalidArgument());
  CHECK(range_query(*idx, qd, -1, cloud.to(q), {}, nullptr).status().IsInvalidArgument());
  CHECK(range_query(*idx, qd, NAN, cloud.to(q), {}, nullptr).status().IsInvalidArgument());
  std::vector<float> nan_qd = qd;
  nan_qd[0] = NAN;
  CHECK(range_query_one_way(*idx, nan_qd, 1, cloud.to(q), {}, nullptr).status().IsInvalidArgument());
  auto k0 = knn_query(*idx, qd, 0, cloud.to(q), {}, nullptr);
  REQUIRE(k0.ok());
  CHECK(k0->empty());

  CHECK(make_row(*idx, 99, std::vector<float>(m + 1, 1.0f)).status().IsInvalidArgument());
  CHECK(make_row(*idx, 99, std::vector<float>(m, -1.0f)).status().IsInvalidArgument());
  auto dup = make_row(*idx, cloud.ids[5], std::vector<float>(m, 1.0f));
  REQUIRE(dup.ok());
  CHECK(insert(*idx, *dup).code() == Status::Code::kAlreadyExists);
  ClipRow broken = *make_row(*idx, 5, std::vector<float>(m, 1.0f));
  broken.ref_list.push_back(static_cast<uint16_t>(m));
  CHECK(insert(*idx, broken).IsInvalidArgument());
  CHECK(remove(*idx, 5).IsNotFound());
  CHECK(check_invariants(*idx).ok());
}

TEST_CASE("A tiny database still builds and answers") {
  const PointCloud cloud = make_cloud(4, 3, 2, 1, Metric::kEuclidean);
  auto idx = build_dri(cloud.ids, cloud.pair(), DriParams{});
  REQUIRE(idx.ok());
  CHECK(idx->references.size() >= 1);
  CHECK(idx->references.size() <= 3);
  REQUIRE(check_invariants(*idx).ok());
  const auto q = cloud.points.at(cloud.ids[1]);
  auto hits = knn_query(*idx, cloud.ref_dist(*idx, q), 10, cloud.to(q), {}, nullptr);
  REQUIRE(hits.ok());
  CHECK(hits->size() == 3);
  CHECK(hits->front().clip == cloud.ids[1]);
  CHECK(hits->front().distance == 0);
}

}  // namespace
}  // namespace mocapdb::index
