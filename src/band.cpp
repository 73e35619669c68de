#include "sharpct/band.hpp"

#include <oneapi/tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <type_traits>
#include <vector>

namespace sharpct {

BandRadii::BandRadii(int regionRadius, int iterations)
    : feature(regionRadius + 1),
      findReliable(regionRadius + 1 + 3 * iterations),
      normals(regionRadius + 4 + 3 * iterations),
      extendIterations(iterations) {
    SHARPCT_ASSERT(normals < 255);
}

std::vector<int> BandRadii::levels() const {
    std::vector<int> r{feature, findReliable, normals};
    for (int i = 1; i <= extendIterations; ++i) r.push_back(extend(i));
    std::sort(r.begin(), r.end());
    r.erase(std::unique(r.begin(), r.end()), r.end());
    return r;
}

BandSpans::BandSpans(const GridGeometry& geom, std::vector<int> levels, Index ringPlanes)
    : mLevels(std::move(levels)) {
    SHARPCT_ASSERT(!mLevels.empty() && std::is_sorted(mLevels.begin(), mLevels.end()));
    const Box rows{{0, 0, 0}, {static_cast<Index>(mLevels.size()), geom.dims.y, geom.dims.z}};
    mSpans = ringPlanes > 0 ? BoxArray<RowSpan>(rows, ringPlanes, RowSpan{})
                            : BoxArray<RowSpan>(rows, RowSpan{});
}

int BandSpans::level(int radius) const {
    const auto it = std::find(mLevels.begin(), mLevels.end(), radius);
    SHARPCT_ASSERT(it != mLevels.end());
    return static_cast<int>(it - mLevels.begin());
}

namespace {

/// Exactly `double(v) < isovalue`, as a compare in T's own type so that row loops vectorise:
/// for integers v < sigma iff v <= ceil(sigma) - 1; for float iff v < the smallest float >= sigma.
template <class T>
class BelowTest {
public:
    explicit BelowTest(double isovalue) {
        if constexpr (std::is_integral_v<T>) {
            const double t = std::ceil(isovalue);
            if (!(t > static_cast<double>(std::numeric_limits<T>::min())))
                mMode = Mode::None;
            else if (t > static_cast<double>(std::numeric_limits<T>::max()))
                mMode = Mode::All;
            else
                mLimit = static_cast<T>(t - 1.0);
        } else if constexpr (std::is_same_v<T, float>) {
            const double top = std::numeric_limits<float>::max();
            if (isovalue > top) {
                mLimit = std::numeric_limits<float>::infinity();
            } else if (isovalue < -top) {
                mLimit = -std::numeric_limits<float>::max();
            } else {
                float f = static_cast<float>(isovalue);
                if (static_cast<double>(f) < isovalue)
                    f = std::nextafter(f, std::numeric_limits<float>::infinity());
                mLimit = f;
            }
        } else {
            mLimit = static_cast<T>(isovalue);
        }
    }
    /// out[i] = 1 if p[i] is below the isovalue, else 0.
    void row(const T* p, Index n, std::uint8_t* out) const {
        if (mMode == Mode::None) return void(std::fill_n(out, n, std::uint8_t{0}));
        if (mMode == Mode::All) return void(std::fill_n(out, n, std::uint8_t{1}));
        const T limit = mLimit;
        for (Index i = 0; i < n; ++i) {
            if constexpr (std::is_integral_v<T>)
                out[i] = p[i] <= limit;
            else
                out[i] = p[i] < limit;
        }
    }

private:
    enum class Mode { None, All, Compare } mMode = Mode::Compare;
    T mLimit{};
};

/// First and last x of the row with kNearIsosurface, 8 flag bytes at a time (most rows have
/// none, or a few near their ends): the hull [lo, hi) of the row's part of S.
RowSpan nearSpan(const std::uint8_t* f, Index n) {
    static_assert(kNearIsosurface == 2, "the mask below");
    constexpr std::uint64_t kNearBytes = 0x0202020202020202ull;
    auto word = [&](Index i) {
        std::uint64_t w;
        std::memcpy(&w, f + i, sizeof w);
        return w & kNearBytes;
    };
    RowSpan s;
    Index i = 0;
    for (; i + 8 <= n; i += 8)
        if (const std::uint64_t w = word(i)) {
            s.lo = static_cast<std::int32_t>(i + __builtin_ctzll(w) / 8);
            break;
        }
    if (i + 8 > n) {  // none in the whole words: the tail
        for (; i < n && !(f[i] & kNearIsosurface); ++i) {
        }
        if (i == n) return {};
        s.lo = static_cast<std::int32_t>(i);
    }
    Index j = n;
    for (; j - 8 >= s.lo; j -= 8)  // whole words down to the first: the last one is found
        if (const std::uint64_t w = word(j - 8)) {
            s.hi = static_cast<std::int32_t>(j - 8 + (63 - __builtin_clzll(w)) / 8 + 1);
            return s;
        }
    for (--j; !(f[j] & kNearIsosurface); --j) {
    }
    s.hi = static_cast<std::int32_t>(j + 1);
    return s;
}

/// The hull of two spans.
inline RowSpan hull(const RowSpan& a, const RowSpan& b) {
    if (a.empty()) return b;
    if (b.empty()) return a;
    return {std::min(a.lo, b.lo), std::max(a.hi, b.hi)};
}

}  // namespace

template <class T>
void classifyInto(const BoxView<T>& s, const GridGeometry& geom, const Box& box, double isovalue,
                  BoxArray<std::uint8_t>& flags) {
    static_assert(kBelowIsovalue == 4 && kNearIsosurface == 2, "flag bits used below");
    const Index3 n = geom.dims;
    const Index w = box.hi.x - box.lo.x;
    const BelowTest<T> below(isovalue);
    // Below-isovalue bytes of the box grown by one vertex (clipped to the grid), each sample
    // compared once; then every vertex combines its 6 neighbours' bytes. Both are whole-row
    // byte loops the compiler vectorises. A neighbour outside the grid repeats the vertex
    // itself, so it never differs.
    const Box grown = box.expanded(1).intersect(geom.vertexBox());
    const Index3 gs = grown.size();
    thread_local std::vector<std::uint8_t> scratch;
    scratch.resize(static_cast<std::size_t>(gs.x * gs.y * gs.z));
    auto rowAt = [&](Index y, Index z) {
        return scratch.data() + ((y - grown.lo.y) + gs.y * (z - grown.lo.z)) * gs.x;
    };
    for (Index z = grown.lo.z; z < grown.hi.z; ++z)
        for (Index y = grown.lo.y; y < grown.hi.y; ++y)
            below.row(s.data() + s.offset({grown.lo.x, y, z}), gs.x, rowAt(y, z));
    const Index i0 = box.lo.x - grown.lo.x;  // 1, or 0 at the grid's x = 0
    const bool hasLeft = box.lo.x > 0, hasRight = box.hi.x < n.x;
    for (Index z = box.lo.z; z < box.hi.z; ++z) {
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            const std::uint8_t* c = rowAt(y, z) + i0;
            const std::uint8_t* n0 = y > 0 ? rowAt(y - 1, z) + i0 : c;
            const std::uint8_t* n1 = y < n.y - 1 ? rowAt(y + 1, z) + i0 : c;
            const std::uint8_t* n2 = z > 0 ? rowAt(y, z - 1) + i0 : c;
            const std::uint8_t* n3 = z < n.z - 1 ? rowAt(y, z + 1) + i0 : c;
            std::uint8_t* out = flags.data() + flags.offset({box.lo.x, y, z});
            auto combine = [&](Index i, std::uint8_t left, std::uint8_t right) {
                const std::uint8_t b = c[i];
                const std::uint8_t near = static_cast<std::uint8_t>(
                    (b ^ left) | (b ^ right) | (b ^ n0[i]) | (b ^ n1[i]) | (b ^ n2[i]) | (b ^ n3[i]));
                out[i] = static_cast<std::uint8_t>((b << 2) | (near << 1));
            };
            if (w == 1) {
                combine(0, hasLeft ? c[-1] : c[0], hasRight ? c[1] : c[0]);
                continue;
            }
            combine(0, hasLeft ? c[-1] : c[0], c[1]);
            for (Index i = 1; i < w - 1; ++i) combine(i, c[i - 1], c[i + 1]);
            combine(w - 1, c[w - 2], hasRight ? c[w] : c[w - 1]);
        }
    }
}

void planeSpansInto(const BoxArray<std::uint8_t>& flags, const GridGeometry& geom, Index z,
                    BandSpans& out, BoxArray<std::uint8_t>& rowNear) {
    const Index nx = geom.dims.x, ny = geom.dims.y;
    thread_local std::vector<RowSpan> rows;  // the hull of S in each row of the plane
    rows.resize(static_cast<std::size_t>(ny));
    for (Index y = 0; y < ny; ++y) {
        rows[static_cast<std::size_t>(y)] = nearSpan(flags.data() + flags.offset({0, y, z}), nx);
        rowNear({0, y, z}) = rows[static_cast<std::size_t>(y)].empty() ? 0 : kRowHasNear;
    }
    // Rows y +- k, k growing: level R takes the hull at k = R.
    const std::vector<int>& levels = out.levels();
    for (Index y = 0; y < ny; ++y) {
        RowSpan h = rows[static_cast<std::size_t>(y)];
        int k = 0;
        for (std::size_t i = 0; i < levels.size(); ++i) {
            while (k < levels[i]) {
                ++k;
                if (y - k >= 0) h = hull(h, rows[static_cast<std::size_t>(y - k)]);
                if (y + k < ny) h = hull(h, rows[static_cast<std::size_t>(y + k)]);
            }
            out.span(static_cast<int>(i), y, z) = h;
        }
    }
}

void bandSpansInto(const BandSpans& planes, const GridGeometry& geom, Index z, BandSpans& band) {
    const Index nx = geom.dims.x, ny = geom.dims.y, nz = geom.dims.z;
    const std::vector<int>& levels = band.levels();
    SHARPCT_ASSERT(planes.levels() == levels);
    thread_local std::vector<RowSpan> rows;
    for (std::size_t i = 0; i < levels.size(); ++i) {
        const int l = static_cast<int>(i), r = levels[i];
        rows.assign(static_cast<std::size_t>(ny), RowSpan{});
        for (Index zz = std::max<Index>(0, z - r); zz <= std::min<Index>(nz - 1, z + r); ++zz)
            for (Index y = 0; y < ny; ++y)
                rows[static_cast<std::size_t>(y)] = hull(rows[static_cast<std::size_t>(y)], planes.span(l, y, zz));
        for (Index y = 0; y < ny; ++y) {
            const RowSpan& h = rows[static_cast<std::size_t>(y)];
            band.span(l, y, z) =
                h.empty() ? RowSpan{}
                          : RowSpan{std::max<std::int32_t>(0, h.lo - r),
                                    static_cast<std::int32_t>(std::min<Index>(nx, Index(h.hi) + r))};
        }
    }
}

BoxArray<std::uint8_t> rowFlagArray(const GridGeometry& geom, Index ringPlanes) {
    const Box rows{{0, 0, 0}, {1, geom.dims.y, geom.dims.z}};
    return ringPlanes > 0 ? BoxArray<std::uint8_t>(rows, ringPlanes, 0) : BoxArray<std::uint8_t>(rows, 0);
}

BandSpans computeBand(const BoxArray<std::uint8_t>& flags, const GridGeometry& geom,
                      const std::vector<int>& levels) {
    BandSpans planes(geom, levels), band(geom, levels);
    BoxArray<std::uint8_t> rows = rowFlagArray(geom);
    oneapi::tbb::parallel_for(Index(0), geom.dims.z,
                              [&](Index z) { planeSpansInto(flags, geom, z, planes, rows); });
    oneapi::tbb::parallel_for(Index(0), geom.dims.z,
                              [&](Index z) { bandSpansInto(planes, geom, z, band); });
    return band;
}

#define SHARPCT_INSTANTIATE(T)                                                              \
    template void classifyInto<T>(const BoxView<T>&, const GridGeometry&, const Box&, double, \
                                  BoxArray<std::uint8_t>&);
SHARPCT_FOR_EACH_SCALAR_TYPE(SHARPCT_INSTANTIATE)
#undef SHARPCT_INSTANTIATE

}  // namespace sharpct
