#include "sharpct/detail/page_buffer.hpp"

#include <sys/mman.h>

#include <cstdlib>
#include <new>

namespace sharpct::detail {

namespace {
// Below this, the heap (calloc) is cheaper than a mapping.
constexpr std::size_t kMapThreshold = 1u << 20;
constexpr std::size_t kHugePage = 2u << 20;

std::size_t mappedSize(std::size_t bytes) { return (bytes + kHugePage - 1) / kHugePage * kHugePage; }
}  // namespace

void* allocateZeroedBytes(std::size_t bytes) {
    if (bytes == 0) return nullptr;
    if (bytes < kMapThreshold) {
        void* p = std::calloc(1, bytes);
        if (!p) throw std::bad_alloc();
        return p;
    }
    const std::size_t size = mappedSize(bytes);
    void* p = ::mmap(nullptr, size, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) throw std::bad_alloc();
#ifdef MADV_HUGEPAGE
    ::madvise(p, size, MADV_HUGEPAGE);  // advice only: fine if the system says no
#endif
    return p;
}

void releaseBytes(void* p, std::size_t bytes) {
    if (!p) return;
    if (bytes < kMapThreshold)
        std::free(p);
    else
        ::munmap(p, mappedSize(bytes));
}

}  // namespace sharpct::detail
