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
/// A *z-ring* array covers a tall logical box but stores only `ringPlanes` z-planes: plane z
/// lives in slot (z - lo.z) mod ringPlanes. The streaming engine keeps each stage's results in
/// one, so neighbouring layers are read in place (no halo copies) while memory is bounded by
/// the ring, not the volume. For an ordinary array the addressing is the usual
/// x + nx (y + ny z).
#pragma once

#include "sharpct/detail/assert.hpp"
#include "sharpct/detail/page_buffer.hpp"
#include "sharpct/grid.hpp"

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace sharpct {

namespace detail {

/// Storage plane of plane z (z >= 0, relative to the box): z mod planes for a ring of any
/// plane count, by two multiplications (Lemire's fastmod; exact for z and planes below 2^32)
/// instead of a division; z itself for an ordinary array (planes 0).
class PlaneSlot {
public:
    PlaneSlot() = default;
    explicit PlaneSlot(Index planes)
        : mPlanes(static_cast<std::uint64_t>(planes)),
          mMagic(~std::uint64_t{0} / static_cast<std::uint64_t>(planes) + 1) {
        SHARPCT_ASSERT(planes > 0 && planes < (Index{1} << 32));
    }
    Index operator()(Index z) const {
        if (!mPlanes) return z;
        SHARPCT_ASSERT(z >= 0 && z < (Index{1} << 32));
        const std::uint64_t low = mMagic * static_cast<std::uint64_t>(z);
        // The high word of low * planes (planes < 2^32), without 128-bit arithmetic.
        const std::uint64_t cross = ((low & 0xffffffffu) * mPlanes) >> 32;
        return static_cast<Index>(((low >> 32) * mPlanes + cross) >> 32);
    }
    bool isRing() const { return mPlanes != 0; }
    Index planes() const { return static_cast<Index>(mPlanes); }

private:
    std::uint64_t mPlanes = 0, mMagic = 0;
};

}  // namespace detail

/// Strided read-only view of samples of type T over a global box (no ownership).
template <class T>
class BoxView {
public:
    BoxView() = default;
    BoxView(const T* data, const Box& box, detail::PlaneSlot slot = {})
        : mData(data), mBox(box), mSize(box.size()), mSlot(slot) {}

    const Box& box() const { return mBox; }
    const T* data() const { return mData; }
    std::size_t offset(const Index3& p) const {
        SHARPCT_ASSERT(mBox.contains(p));
        return static_cast<std::size_t>(
            (p.x - mBox.lo.x) + mSize.x * ((p.y - mBox.lo.y) + mSize.y * mSlot(p.z - mBox.lo.z)));
    }
    const T& operator()(const Index3& p) const { return mData[offset(p)]; }

private:
    const T* mData = nullptr;
    Box mBox;
    Index3 mSize;
    detail::PlaneSlot mSlot;
};

/// Owning dense array of T over a global box, x fastest; optionally a z-ring.
template <class T>
class BoxArray {
public:
    BoxArray() = default;
    /// Stores every plane of `box`.
    explicit BoxArray(const Box& box, const T& init = T{})
        : mBox(box), mSize(box.size()), mData(static_cast<std::size_t>(box.count()), init) {}
    /// A z-ring over `box` storing `ringPlanes` planes.
    BoxArray(const Box& box, Index ringPlanes, const T& init)
        : mBox(box), mSize(box.size()), mSlot(ringPlanes),
          mData(static_cast<std::size_t>(box.size().x * box.size().y * ringPlanes), init) {}

    const Box& box() const { return mBox; }
    /// Stored elements (all of box for an ordinary array, ringPlanes planes for a ring).
    std::size_t size() const { return mData.size(); }
    bool isRing() const { return mSlot.isRing(); }
    Index ringPlanes() const { return isRing() ? mSlot.planes() : mSize.z; }
    T* data() { return mData.data(); }
    const T* data() const { return mData.data(); }
    std::size_t offset(const Index3& p) const {
        SHARPCT_ASSERT(mBox.contains(p));
        return static_cast<std::size_t>(
            (p.x - mBox.lo.x) + mSize.x * ((p.y - mBox.lo.y) + mSize.y * mSlot(p.z - mBox.lo.z)));
    }
    T& operator()(const Index3& p) { return mData[offset(p)]; }
    const T& operator()(const Index3& p) const { return mData[offset(p)]; }
    BoxView<T> view() const { return BoxView<T>(mData.data(), mBox, mSlot); }

private:
    Box mBox;
    Index3 mSize;
    detail::PlaneSlot mSlot;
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
