#include "sharpct/detail/page_buffer.hpp"

#include <sys/mman.h>

#include <cstdint>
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
    // Aligned to a huge page, so that every 2 MiB of the array can be one: map a huge page
    // more than needed and give back the ends.
    const std::size_t size = mappedSize(bytes);
    void* m = ::mmap(nullptr, size + kHugePage, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS,
                     -1, 0);
    if (m == MAP_FAILED) throw std::bad_alloc();
    auto* base = static_cast<char*>(m);
    const std::size_t lead = (kHugePage - reinterpret_cast<std::uintptr_t>(base) % kHugePage) % kHugePage;
    if (lead) ::munmap(base, lead);
    if (kHugePage - lead) ::munmap(base + lead + size, kHugePage - lead);
    void* p = base + lead;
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
