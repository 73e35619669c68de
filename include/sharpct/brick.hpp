/// @file brick.hpp
/// @brief Dense arrays over a global index box: the brick view every stage kernel reads and
///        writes. A kernel computes its output on a box and reads inputs that cover that box
///        plus the stencil's halo, always addressed with *global* vertex indices.
///
/// The in-memory path is one brick covering the whole grid; the streaming engine gives each
/// stage a brick whose halo was filled from neighbouring bricks' results of the previous stage.
/// Because every per-vertex result depends only on global indices and input values, the two
/// produce identical bits.
#pragma once

#include "sharpct/detail/assert.hpp"
#include "sharpct/grid.hpp"

#include <algorithm>
#include <cstddef>
#include <vector>

namespace sharpct {

/// Strided read-only view of samples of type T over a global box (no ownership).
template <class T>
class BoxView {
public:
    BoxView() = default;
    BoxView(const T* data, const Box& box) : mData(data), mBox(box), mSize(box.size()) {}

    const Box& box() const { return mBox; }
    const T* data() const { return mData; }
    std::size_t offset(const Index3& p) const {
        SHARPCT_ASSERT(mBox.contains(p));
        return static_cast<std::size_t>((p.x - mBox.lo.x) +
                                        mSize.x * ((p.y - mBox.lo.y) + mSize.y * (p.z - mBox.lo.z)));
    }
    const T& operator()(const Index3& p) const { return mData[offset(p)]; }

private:
    const T* mData = nullptr;
    Box mBox;
    Index3 mSize;
};

/// Owning dense array of T over a global box, x fastest.
template <class T>
class BoxArray {
public:
    BoxArray() = default;
    explicit BoxArray(const Box& box, const T& init = T{})
        : mBox(box), mSize(box.size()), mData(static_cast<std::size_t>(box.count()), init) {}

    const Box& box() const { return mBox; }
    std::size_t size() const { return mData.size(); }
    T* data() { return mData.data(); }
    const T* data() const { return mData.data(); }
    std::size_t offset(const Index3& p) const {
        SHARPCT_ASSERT(mBox.contains(p));
        return static_cast<std::size_t>((p.x - mBox.lo.x) +
                                        mSize.x * ((p.y - mBox.lo.y) + mSize.y * (p.z - mBox.lo.z)));
    }
    T& operator()(const Index3& p) { return mData[offset(p)]; }
    const T& operator()(const Index3& p) const { return mData[offset(p)]; }
    BoxView<T> view() const { return BoxView<T>(mData.data(), mBox); }
    /// Strides in elements for stepping along x, y, z.
    Index stride(int d) const { return d == 0 ? 1 : (d == 1 ? mSize.x : mSize.x * mSize.y); }

private:
    Box mBox;
    Index3 mSize;
    std::vector<T> mData;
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
