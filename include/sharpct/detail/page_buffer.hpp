/// @file page_buffer.hpp
/// @brief Storage for large arrays (stage rings, in-memory volumes): zeroed pages straight
///        from the kernel (no second zeroing pass) and transparent huge pages where the system
///        offers them, so that a multi-hundred-MB array costs hundreds of page faults rather
///        than tens of thousands.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstring>
#include <type_traits>
#include <utility>

namespace sharpct::detail {

/// Zeroed bytes; large blocks are mapped (huge pages advised), small ones from the heap.
void* allocateZeroedBytes(std::size_t bytes);
void releaseBytes(void* p, std::size_t bytes);

/// A fixed-size array of trivially copyable T, value-initialised.
template <class T>
class PageBuffer {
    static_assert(std::is_trivially_copyable_v<T>, "PageBuffer holds plain data");

public:
    PageBuffer() = default;
    PageBuffer(std::size_t n, const T& init) : mSize(n) {
        mData = static_cast<T*>(allocateZeroedBytes(n * sizeof(T)));
        if (!allZeroBytes(init)) std::fill_n(mData, n, init);
    }
    PageBuffer(const PageBuffer& o) : mSize(o.mSize) {
        mData = static_cast<T*>(allocateZeroedBytes(mSize * sizeof(T)));
        if (mSize) std::memcpy(mData, o.mData, mSize * sizeof(T));
    }
    PageBuffer(PageBuffer&& o) noexcept
        : mData(std::exchange(o.mData, nullptr)), mSize(std::exchange(o.mSize, 0)) {}
    PageBuffer& operator=(PageBuffer o) noexcept {
        std::swap(mData, o.mData);
        std::swap(mSize, o.mSize);
        return *this;
    }
    ~PageBuffer() { releaseBytes(mData, mSize * sizeof(T)); }

    std::size_t size() const { return mSize; }
    T* data() { return mData; }
    const T* data() const { return mData; }
    T& operator[](std::size_t i) { return mData[i]; }
    const T& operator[](std::size_t i) const { return mData[i]; }

private:
    static bool allZeroBytes(const T& v) {
        const unsigned char* b = reinterpret_cast<const unsigned char*>(&v);
        return std::all_of(b, b + sizeof(T), [](unsigned char c) { return c == 0; });
    }
    T* mData = nullptr;
    std::size_t mSize = 0;
};

}  // namespace sharpct::detail
