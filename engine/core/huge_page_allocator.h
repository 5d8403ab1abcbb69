// HugePageAllocator: for the large arrays a query reads at random (the
// sequence blocks of a SequenceSet, the LB_Kim endpoint table, the
// reference-distance columns): written once at load, read by every query.
//
// * Allocations of at least 2 MiB are 2 MiB-aligned and advised as
//   transparent huge pages (Linux madvise(MADV_HUGEPAGE); a hint: without
//   THP, or where the kernel has none free, they are ordinary pages). A
//   50 000-clip load faults in ~300 MB of blocks; with 4 KiB pages that is
//   ~75 000 page faults at load and as many pages unmapped at exit, and a
//   query that reads candidates across them misses the TLB on most.
// * Elements are default-initialised, not zeroed: resize() reserves room
//   the caller fills (a block's envelope part is written by summarize_into
//   or copied), so zeroing would be a wasted pass over the block. Code that
//   needs zeros says so (assign(n, 0.0f)).
//
// Stateless; thread-safety as malloc's.
#pragma once

#include <cstddef>
#include <cstdlib>
#include <new>
#include <type_traits>
#include <utility>
#include <vector>

namespace mocapdb {

// The huge-page advice for [p, p + bytes) (no-op where not supported).
void advise_huge_pages(void* p, std::size_t bytes) noexcept;

template <typename T>
struct HugePageAllocator {
  static_assert(std::is_trivially_destructible_v<T>);
  using value_type = T;
  static constexpr std::size_t kHugePage = std::size_t{2} << 20;

  HugePageAllocator() noexcept = default;
  template <typename U>
  HugePageAllocator(const HugePageAllocator<U>&) noexcept {}

  T* allocate(std::size_t n) {
    if (n > static_cast<std::size_t>(-1) / sizeof(T)) throw std::bad_array_new_length();
    const std::size_t bytes = n * sizeof(T);
    if (bytes > static_cast<std::size_t>(-1) - kHugePage) throw std::bad_alloc();  // rounding up would wrap
    if (bytes < kHugePage) {
      if (void* p = std::malloc(bytes ? bytes : 1)) return static_cast<T*>(p);
      throw std::bad_alloc();
    }
    const std::size_t rounded = (bytes + kHugePage - 1) / kHugePage * kHugePage;
    void* p = nullptr;
    if (posix_memalign(&p, kHugePage, rounded) != 0) throw std::bad_alloc();
    advise_huge_pages(p, rounded);
    return static_cast<T*>(p);
  }
  void deallocate(T* p, std::size_t) noexcept { std::free(p); }

  // Default-initialisation for value-less construction (resize), the usual
  // construction otherwise.
  template <typename U>
  void construct(U* p) noexcept(std::is_nothrow_default_constructible_v<U>) {
    ::new (static_cast<void*>(p)) U;
  }
  template <typename U, typename... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }

  friend bool operator==(const HugePageAllocator&, const HugePageAllocator&) noexcept { return true; }
};

// A vector whose storage comes from HugePageAllocator.
template <typename T>
using HugePageVector = std::vector<T, HugePageAllocator<T>>;

}  // namespace mocapdb
