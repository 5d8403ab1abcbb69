// HugePageAllocator: large allocations 2 MiB-aligned (the THP advice needs
// whole huge pages), small ones from malloc, values kept through growth and
// copies, explicit values honoured (assign / resize with a value).
#include <doctest/doctest.h>

#include <algorithm>
#include <cstdint>
#include <numeric>

#include "engine/core/huge_page_allocator.h"

using namespace mocapdb;

TEST_CASE("HugePageAllocator: large blocks are huge-page aligned, small ones usable, impossible sizes refused") {
  HugePageAllocator<float> a;
  const std::size_t large = HugePageAllocator<float>::kHugePage / sizeof(float) + 3;  // just over 2 MiB
  float* p = a.allocate(large);
  CHECK(reinterpret_cast<std::uintptr_t>(p) % HugePageAllocator<float>::kHugePage == 0);
  p[0] = 1;
  p[large - 1] = 2;  // the whole request is usable
  CHECK(p[0] + p[large - 1] == 3);
  a.deallocate(p, large);
  float* q = a.allocate(16);
  REQUIRE(q != nullptr);
  q[0] = q[15] = 4;
  CHECK(q[0] + q[15] == 8);
  a.deallocate(q, 16);
  CHECK_THROWS_AS((void)a.allocate(static_cast<std::size_t>(-1) / 2), std::bad_array_new_length);
  // Within a huge page of SIZE_MAX bytes: rounding the size up would wrap.
  HugePageAllocator<unsigned char> bytes;
  CHECK_THROWS_AS((void)bytes.allocate(static_cast<std::size_t>(-1) - 5), std::bad_alloc);
}

TEST_CASE("HugePageVector keeps its values through growth and copies; explicit values are written") {
  HugePageVector<float> v;
  for (int i = 0; i < 1'000'000; ++i) v.push_back(static_cast<float>(i));  // grows past 2 MiB
  HugePageVector<float> copy = v;
  REQUIRE(copy.size() == 1'000'000);
  CHECK(copy[0] == 0.0f);
  CHECK(copy[999'999] == 999'999.0f);
  CHECK(std::equal(v.begin(), v.end(), copy.begin()));
  copy.assign(700'000, 0.0f);
  CHECK(std::accumulate(copy.begin(), copy.end(), 0.0) == 0.0);
  copy.resize(800'000, 5.0f);
  CHECK(copy[799'999] == 5.0f);
  CHECK(copy[699'999] == 0.0f);
}
