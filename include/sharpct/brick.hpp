/// @file brick.hpp
/// @brief Dense arrays over a global index box: the brick view every stage kernel reads and
///        writes. A kernel computes its output on a box and reads inputs that cover that box
///        plus the stencil's halo, always addressed with *global* vertex indices.
///
/// The in-memory path is one brick covering the whole grid; the streaming engine gives each
/// stage a z-ring (below) whose halo planes were filled by the neighbouring layers' results of
/// the previous stage. Because every per-vertex result depends only on global indices and
/// input values, the two produce identical bits.
///
/// A *z-ring* array covers a tall logical box but stores only a power-of-two number of
/// z-planes: plane z lives in slot (z - lo.z) & mask. The streaming engine keeps each stage's
/// results in one, so neighbouring layers are read in place (no halo copies) while memory is
/// bounded by the ring, not the volume. For an ordinary array the mask is all ones and the
/// addressing is the usual x + nx (y + ny z).
#pragma once

#include "sharpct/detail/assert.hpp"
#include "sharpct/detail/page_buffer.hpp"
#include "sharpct/grid.hpp"

#include <algorithm>
#include <cstddef>
#include <vector>

namespace sharpct {

namespace detail {
constexpr Index kNoRing = ~Index(0);
}

/// Strided read-only view of samples of type T over a global box (no ownership).
template <class T>
class BoxView {
public:
    BoxView() = default;
    BoxView(const T* data, const Box& box, Index zMask = detail::kNoRing)
        : mData(data), mBox(box), mSize(box.size()), mZMask(zMask) {}

    const Box& box() const { return mBox; }
    const T* data() const { return mData; }
    std::size_t offset(const Index3& p) const {
        SHARPCT_ASSERT(mBox.contains(p));
        return static_cast<std::size_t>(
            (p.x - mBox.lo.x) + mSize.x * ((p.y - mBox.lo.y) + mSize.y * ((p.z - mBox.lo.z) & mZMask)));
    }
    const T& operator()(const Index3& p) const { return mData[offset(p)]; }

private:
    const T* mData = nullptr;
    Box mBox;
    Index3 mSize;
    Index mZMask = detail::kNoRing;
};

/// Owning dense array of T over a global box, x fastest; optionally a z-ring.
template <class T>
class BoxArray {
public:
    BoxArray() = default;
    /// Stores every plane of `box`.
    explicit BoxArray(const Box& box, const T& init = T{})
        : mBox(box), mSize(box.size()), mData(static_cast<std::size_t>(box.count()), init) {}
    /// A z-ring over `box` storing `ringPlanes` planes (a power of two).
    BoxArray(const Box& box, Index ringPlanes, const T& init)
        : mBox(box), mSize(box.size()), mZMask(ringPlanes - 1),
          mData(static_cast<std::size_t>(box.size().x * box.size().y * ringPlanes), init) {
        SHARPCT_ASSERT(ringPlanes > 0 && (ringPlanes & (ringPlanes - 1)) == 0);
    }

    const Box& box() const { return mBox; }
    /// Stored elements (all of box for an ordinary array, ringPlanes planes for a ring).
    std::size_t size() const { return mData.size(); }
    bool isRing() const { return mZMask != detail::kNoRing; }
    Index ringPlanes() const { return isRing() ? mZMask + 1 : mSize.z; }
    T* data() { return mData.data(); }
    const T* data() const { return mData.data(); }
    std::size_t offset(const Index3& p) const {
        SHARPCT_ASSERT(mBox.contains(p));
        return static_cast<std::size_t>(
            (p.x - mBox.lo.x) + mSize.x * ((p.y - mBox.lo.y) + mSize.y * ((p.z - mBox.lo.z) & mZMask)));
    }
    T& operator()(const Index3& p) { return mData[offset(p)]; }
    const T& operator()(const Index3& p) const { return mData[offset(p)]; }
    BoxView<T> view() const { return BoxView<T>(mData.data(), mBox, mZMask); }

private:
    Box mBox;
    Index3 mSize;
    Index mZMask = detail::kNoRing;
    detail::PageBuffer<T> mData;
};

/// Copy the values of `src` on `box` (inside both arrays' boxes) into `dst`.
template <class T>
void copyBox(const BoxArray<T>& src, const Box& box, BoxArray<T>& dst) {
    SHARPCT_ASSERT(src.box().contains(box) && dst.box().contains(box));
    for (Index z = box.lo.z; z < box.hi.z; ++z)
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            const Index3 row{box.lo.x, y, z};
            std::copy_n(src.data() + src.offset(row), box.hi.x - box.lo.x,
                        dst.data() + dst.offset(row));
        }
}

}  // namespace sharpct
