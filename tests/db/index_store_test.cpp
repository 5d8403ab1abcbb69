// The index records' hub-reduction fields: what round-trips, and stored
// values a query could not rank by are refused as corruption, not trusted.
#include <doctest/doctest.h>

#include <limits>

#include "engine/db/index_store.h"

namespace mocapdb::db {
namespace {

IndexState with_hub(std::uint32_t neighbours, float fill, double weight) {
  IndexState s;
  s.version = 3;
  s.model_version = 2;
  s.dri.hub_neighbors = neighbours;
  s.dri.hub_fill = fill;
  s.dri.hub_weight = weight;
  return s;
}

TEST_CASE("index record: hub fields round-trip exactly, the weight in double") {
  const double weight = 0.1;  // not a float: the record keeps every bit the caller chose
  IndexState back;
  REQUIRE(decode_index_record(encode_index_record(with_hub(10, 2.5f, weight)), back).ok());
  CHECK(back.dri.hub_neighbors == 10);
  CHECK(back.dri.hub_fill == 2.5f);
  CHECK(back.dri.hub_weight == weight);
  REQUIRE(decode_index_record(encode_index_record(with_hub(0, 0, 0)), back).ok());
  CHECK(back.dri.hub_weight == 0);
}

TEST_CASE("index record: a hub weight outside [0, 1) or a bad fill radius is corruption") {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  for (double w : {1.0, 1.5, -0.25, nan, inf}) {
    INFO("weight " << w);
    IndexState back;
    Status s = decode_index_record(encode_index_record(with_hub(10, 1.0f, w)), back);
    CHECK(s.code() == Status::Code::kCorruption);
    CHECK(s.ToString().find("hub weight") != std::string::npos);
  }
  for (float fill : {-1.0f, static_cast<float>(nan), static_cast<float>(inf)}) {
    INFO("fill " << fill);
    IndexState back;
    Status s = decode_index_record(encode_index_record(with_hub(10, fill, 0.25)), back);
    CHECK(s.code() == Status::Code::kCorruption);
    CHECK(s.ToString().find("hub fill") != std::string::npos);
  }
}

TEST_CASE("reference row: the hub radius is >= 0 or -1 (not measured), anything else is corruption") {
  index::ClipRow row;
  row.clip = 7;
  row.ref_dist = {1.0f, 2.0f};
  row.ref_list = {0, 1};
  for (float r : {0.0f, 3.5f, -1.0f}) {
    row.hub_radius = r;
    index::ClipRow back;
    std::uint32_t version = 0;
    REQUIRE(decode_refrow(encode_refrow(4, row), 2, "refdist/7", &version, back).ok());
    CHECK(version == 4);
    CHECK(back.hub_radius == r);
  }
  for (float r : {-0.5f, -2.0f, std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
    INFO("radius " << r);
    row.hub_radius = r;
    index::ClipRow back;
    std::uint32_t version = 0;
    Status s = decode_refrow(encode_refrow(4, row), 2, "refdist/7", &version, back);
    CHECK(s.code() == Status::Code::kCorruption);
    CHECK(s.ToString().find("refdist/7") != std::string::npos);
  }
}

}  // namespace
}  // namespace mocapdb::db
