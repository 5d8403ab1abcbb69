#include "engine/core/huge_page_allocator.h"

#include <sys/mman.h>

namespace mocapdb {

void advise_huge_pages(void* p, std::size_t bytes) noexcept {
#ifdef MADV_HUGEPAGE
  // A hint: EINVAL (no THP in this kernel) leaves ordinary pages.
  (void)madvise(p, bytes, MADV_HUGEPAGE);
#else
  (void)p;
  (void)bytes;
#endif
}

}  // namespace mocapdb
