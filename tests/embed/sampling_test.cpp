#include <doctest/doctest.h>

#include <algorithm>
#include <set>

#include "engine/embed/sampling.h"

using mocapdb::embed::FrameRef;
using mocapdb::embed::sample_frames;

TEST_CASE("sample_frames returns exactly n distinct sorted frames inside their clips") {
  std::vector<uint32_t> frames = {100, 7, 1, 0, 333, 50};
  for (size_t n : {1u, 5u, 60u, 200u, 490u, 491u}) {
    auto s = sample_frames(frames, n, 42);
    REQUIRE(s.ok());
    CHECK(s->size() == n);
    CHECK(std::is_sorted(s->begin(), s->end(), [](const FrameRef& a, const FrameRef& b) {
      return a.clip != b.clip ? a.clip < b.clip : a.frame < b.frame;
    }));
    std::set<std::pair<uint32_t, uint32_t>> unique;
    for (const FrameRef& f : *s) {
      REQUIRE(f.clip < frames.size());
      CHECK(f.frame < frames[f.clip]);
      unique.insert({f.clip, f.frame});
    }
    CHECK(unique.size() == n);
  }
}

TEST_CASE("sample_frames spreads over clips in proportion and over time") {
  std::vector<uint32_t> frames = {1000, 3000, 6000};
  auto s = sample_frames(frames, 500, 7);
  REQUIRE(s.ok());
  size_t count[3] = {0, 0, 0};
  for (const FrameRef& f : *s) ++count[f.clip];
  CHECK(count[0] == 50);
  CHECK(count[1] == 150);
  CHECK(count[2] == 300);
  // One frame per stratum of width 20 in clip 2: consecutive picks are less
  // than two strata apart, and the first and last strata are covered.
  std::vector<uint32_t> picks;
  for (const FrameRef& f : *s)
    if (f.clip == 2) picks.push_back(f.frame);
  CHECK(picks.front() < 20);
  CHECK(picks.back() >= 5980);
  for (size_t i = 1; i < picks.size(); ++i) CHECK(picks[i] - picks[i - 1] < 40);
}

TEST_CASE("sample_frames is deterministic in the seed and jitters with it") {
  std::vector<uint32_t> frames = {400, 900, 250};
  auto a = sample_frames(frames, 100, 1), b = sample_frames(frames, 100, 1), c = sample_frames(frames, 100, 2);
  REQUIRE((a.ok() && b.ok() && c.ok()));
  CHECK(*a == *b);
  CHECK(*a != *c);
  // Largest-remainder apportionment: totals per clip do not depend on the seed.
  auto per_clip = [](const std::vector<FrameRef>& v, uint32_t clip) {
    return std::count_if(v.begin(), v.end(), [&](const FrameRef& f) { return f.clip == clip; });
  };
  for (uint32_t clip = 0; clip < 3; ++clip) CHECK(per_clip(*a, clip) == per_clip(*c, clip));
}

TEST_CASE("sample_frames of every frame returns all of them") {
  std::vector<uint32_t> frames = {3, 0, 5};
  auto s = sample_frames(frames, 8, 99);
  REQUIRE(s.ok());
  std::vector<FrameRef> all = {{0, 0}, {0, 1}, {0, 2}, {2, 0}, {2, 1}, {2, 2}, {2, 3}, {2, 4}};
  CHECK(*s == all);
}

TEST_CASE("sample_frames rejects n == 0 and n beyond the frames") {
  std::vector<uint32_t> frames = {3, 4};
  CHECK(sample_frames(frames, 0, 1).status().IsInvalidArgument());
  auto too_many = sample_frames(frames, 8, 1);
  CHECK(too_many.status().IsInvalidArgument());
  CHECK(too_many.status().message().find("only 7") != std::string::npos);
  CHECK(sample_frames({}, 1, 1).status().IsInvalidArgument());
}
