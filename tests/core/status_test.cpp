#include <doctest/doctest.h>

#include "mocapdb/status.h"

using mocapdb::Result;
using mocapdb::Status;

TEST_CASE("Status carries code and message, context is prefixed") {
  Status s = Status::Corruption("checksum mismatch").WithContext("clips/42");
  CHECK_FALSE(s.ok());
  CHECK(s.IsCorruption());
  CHECK(s.ToString() == "Corruption: clips/42: checksum mismatch");
  CHECK(Status::OK().ToString() == "OK");
  CHECK(Status::OK().WithContext("x").ok());
}

TEST_CASE("Result holds a value or a non-OK status") {
  Result<int> good = 7;
  REQUIRE(good.ok());
  CHECK(*good == 7);
  CHECK(good.status().ok());
  Result<int> bad = Status::NotFound("clip 3");
  CHECK_FALSE(bad.ok());
  CHECK(bad.status().IsNotFound());
}
