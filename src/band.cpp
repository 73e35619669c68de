#include "sharpct/band.hpp"
#include "sharpct/detail/row_scan.hpp"

#include <oneapi/tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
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

/// o[i] = min(o[i], max(k, r[i])): one step of a distance pass. Whole rows, cloned for the
/// wider vector units (integer bytes: every clone gives the same result).
__attribute__((target_clones("arch=x86-64-v4", "avx2", "default"))) void lowerByRow(
    std::uint8_t* __restrict o, const std::uint8_t* __restrict r, std::uint8_t k, Index n) {
    for (Index i = 0; i < n; ++i) o[i] = std::min(o[i], std::max(k, r[i]));
}
/// Both steps k of a z pass at once: min(max(k, a), max(k, b)) = max(k, min(a, b)).
__attribute__((target_clones("arch=x86-64-v4", "avx2", "default"))) void lowerByPair(
    std::uint8_t* __restrict o, const std::uint8_t* __restrict a, const std::uint8_t* __restrict b,
    std::uint8_t k, Index n) {
    for (Index i = 0; i < n; ++i) o[i] = std::min(o[i], std::max(k, std::min(a[i], b[i])));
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

void planeDistanceInto(const BoxArray<std::uint8_t>& flags, const GridGeometry& geom, Index z,
                       int cap, BoxArray<std::uint8_t>& out, BoxArray<std::uint8_t>& rowNear) {
    const Index nx = geom.dims.x, ny = geom.dims.y;
    const auto far = static_cast<std::uint8_t>(cap + 1);
    // Per-thread scratch: a plane of row distances is about a megabyte, too big to allocate
    // (and page-fault) once per plane.
    thread_local std::vector<std::uint8_t> rowDistance, rowHasNear;
    thread_local std::vector<Index> near;  // x of the row's vertices of S
    rowDistance.resize(static_cast<std::size_t>(nx * ny));
    rowHasNear.assign(static_cast<std::size_t>(ny), 0);
    // x: distance along the row, two sweeps.
    for (Index y = 0; y < ny; ++y) {
        const std::uint8_t* f = flags.data() + flags.offset({0, y, z});
        std::uint8_t* d = rowDistance.data() + y * nx;
        const bool any = (detail::rowOr(f, nx) & kNearIsosurface) != 0;
        rowHasNear[y] = any;
        if (!any) {
            std::fill_n(d, nx, far);
            continue;
        }
        // Few vertices of S in the row (the usual case): stamp a cone of radius cap around
        // each. Many: two serial sweeps, whose cost does not depend on the count.
        near.clear();
        for (Index x = 0; x < nx; ++x)
            if (f[x] & kNearIsosurface) near.push_back(x);
        if (static_cast<Index>(near.size()) * (2 * cap + 1) <= 4 * nx) {
            std::fill_n(d, nx, far);
            for (const Index x0 : near) {
                const Index lo = std::max<Index>(0, x0 - cap), hi = std::min<Index>(nx - 1, x0 + cap);
                for (Index x = lo; x <= hi; ++x) {
                    const auto k = static_cast<std::uint8_t>(x < x0 ? x0 - x : x - x0);
                    d[x] = std::min(d[x], k);
                }
            }
            continue;
        }
        std::uint8_t run = far;
        for (Index x = 0; x < nx; ++x) {
            run = (f[x] & kNearIsosurface) ? 0 : static_cast<std::uint8_t>(std::min<int>(run + 1, far));
            d[x] = run;
        }
        run = far;
        for (Index x = nx - 1; x >= 0; --x) {
            run = (f[x] & kNearIsosurface) ? 0 : static_cast<std::uint8_t>(std::min<int>(run + 1, far));
            d[x] = std::min(d[x], run);
        }
    }
    // y: min over rows y+-k of max(k, row distance); whole rows at a time (vectorised). A row
    // without a near vertex is all `far` and cannot lower anything: skipped.
    for (Index y = 0; y < ny; ++y) {
        std::uint8_t* o = out.data() + out.offset({0, y, z});
        std::copy_n(rowDistance.data() + y * nx, nx, o);
        bool any = rowHasNear[y] != 0;
        for (int k = 1; k <= cap; ++k) {
            const auto kk = static_cast<std::uint8_t>(k);
            for (Index yy : {y - k, y + k}) {
                if (yy < 0 || yy >= ny || !rowHasNear[yy]) continue;
                any = true;
                lowerByRow(o, rowDistance.data() + yy * nx, kk, nx);
            }
        }
        rowNear({0, y, z}) =
            static_cast<std::uint8_t>((any ? kRowInReach : 0) | (rowHasNear[y] ? kRowHasNear : 0));
    }
}

void bandDistanceInto(const BoxArray<std::uint8_t>& planeDistance,
                      const BoxArray<std::uint8_t>& rowNear, const GridGeometry& geom,
                      const Box& box, int cap, BoxArray<std::uint8_t>& band) {
    const Index w = box.hi.x - box.lo.x;
    auto inReach = [&](Index y, Index zz) {
        return zz >= 0 && zz < geom.dims.z && (rowNear({0, y, zz}) & kRowInReach);
    };
    auto distances = [&](Index y, Index zz) {
        return planeDistance.data() + planeDistance.offset({box.lo.x, y, zz});
    };
    for (Index z = box.lo.z; z < box.hi.z; ++z) {
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            std::uint8_t* o = band.data() + band.offset({box.lo.x, y, z});
            std::copy_n(distances(y, z), w, o);
            // Both sides of step k in one loop where both rows are in reach (a row out of
            // reach is all `far` and cannot lower anything).
            for (int k = 1; k <= cap; ++k) {
                const auto kk = static_cast<std::uint8_t>(k);
                const bool below = inReach(y, z - k), above = inReach(y, z + k);
                if (below && above)
                    lowerByPair(o, distances(y, z - k), distances(y, z + k), kk, w);
                else if (below || above)
                    lowerByRow(o, distances(y, below ? z - k : z + k), kk, w);
            }
        }
    }
}

BoxArray<std::uint8_t> rowFlagArray(const GridGeometry& geom, Index ringPlanes) {
    const Box rows{{0, 0, 0}, {1, geom.dims.y, geom.dims.z}};
    return ringPlanes > 0 ? BoxArray<std::uint8_t>(rows, ringPlanes, 0) : BoxArray<std::uint8_t>(rows, 0);
}

BoxArray<std::uint8_t> computeBand(const BoxArray<std::uint8_t>& flags, const GridGeometry& geom,
                                   int cap) {
    const Box all = geom.vertexBox();
    BoxArray<std::uint8_t> planes(all), band(all), rows = rowFlagArray(geom);
    oneapi::tbb::parallel_for(Index(0), geom.dims.z,
                              [&](Index z) { planeDistanceInto(flags, geom, z, cap, planes, rows); });
    oneapi::tbb::parallel_for(Index(0), geom.dims.z, [&](Index z) {
        bandDistanceInto(planes, rows, geom, {{0, 0, z}, {geom.dims.x, geom.dims.y, z + 1}}, cap,
                         band);
    });
    return band;
}

#define SHARPCT_INSTANTIATE(T)                                                              \
    template void classifyInto<T>(const BoxView<T>&, const GridGeometry&, const Box&, double, \
                                  BoxArray<std::uint8_t>&);
SHARPCT_FOR_EACH_SCALAR_TYPE(SHARPCT_INSTANTIATE)
#undef SHARPCT_INSTANTIATE

}  // namespace sharpct
