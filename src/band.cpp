#include "sharpct/band.hpp"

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

template <class T>
void classifyInto(const BoxView<T>& s, const GridGeometry& geom, const Box& box, double isovalue,
                  BoxArray<std::uint8_t>& flags) {
    const Index3 n = geom.dims;
    const Index w = box.hi.x - box.lo.x;
    // For integer samples, v < sigma exactly when v < ceil(sigma): an integer compare the
    // compiler vectorises. The threshold is clamped to T's range (+1), so it fits in int64.
    [[maybe_unused]] std::int64_t threshold = 0;
    if constexpr (std::is_integral_v<T>) {
        const double t = std::ceil(isovalue);
        const double lo = static_cast<double>(std::numeric_limits<T>::min());
        const double hi = static_cast<double>(std::numeric_limits<T>::max()) + 1.0;
        threshold = static_cast<std::int64_t>(std::clamp(t, lo, hi));
    }
    auto below = [isovalue, threshold](T v) {
        if constexpr (std::is_integral_v<T>)
            return static_cast<std::int64_t>(v) < threshold;
        else
            return static_cast<double>(v) < isovalue;
    };
    for (Index z = box.lo.z; z < box.hi.z; ++z) {
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            const T* c = s.data() + s.offset({box.lo.x, y, z});
            // Neighbour rows; a missing one (grid boundary) points at the row itself, which
            // never differs from it.
            const T* rows[4] = {y > 0 ? s.data() + s.offset({box.lo.x, y - 1, z}) : c,
                                y < n.y - 1 ? s.data() + s.offset({box.lo.x, y + 1, z}) : c,
                                z > 0 ? s.data() + s.offset({box.lo.x, y, z - 1}) : c,
                                z < n.z - 1 ? s.data() + s.offset({box.lo.x, y, z + 1}) : c};
            std::uint8_t* out = flags.data() + flags.offset({box.lo.x, y, z});
            auto classify = [&](Index i, bool left, bool right) {
                const bool b = below(c[i]);
                bool near = (below(rows[0][i]) != b) | (below(rows[1][i]) != b) |
                            (below(rows[2][i]) != b) | (below(rows[3][i]) != b);
                if (left) near |= below(c[i - 1]) != b;
                if (right) near |= below(c[i + 1]) != b;
                out[i] = static_cast<std::uint8_t>((b ? kBelowIsovalue : 0) |
                                                   (near ? kNearIsosurface : 0));
            };
            // Vertices with both x neighbours in the grid: one branch-free (vectorised) loop.
            const Index i0 = std::min<Index>(w, std::max<Index>(0, 1 - box.lo.x));
            const Index i1 = std::max<Index>(i0, std::min<Index>(w, n.x - 1 - box.lo.x));
            for (Index i = 0; i < i0; ++i) classify(i, box.lo.x + i > 0, box.lo.x + i < n.x - 1);
            for (Index i = i0; i < i1; ++i) classify(i, true, true);
            for (Index i = i1; i < w; ++i) classify(i, box.lo.x + i > 0, box.lo.x + i < n.x - 1);
        }
    }
}

void planeDistanceInto(const BoxArray<std::uint8_t>& flags, const GridGeometry& geom, Index z,
                       int cap, BoxArray<std::uint8_t>& out, BoxArray<std::uint8_t>& rowNear) {
    const Index nx = geom.dims.x, ny = geom.dims.y;
    const auto far = static_cast<std::uint8_t>(cap + 1);
    std::vector<std::uint8_t> rowDistance(static_cast<std::size_t>(nx * ny));
    std::vector<std::uint8_t> rowHasNear(static_cast<std::size_t>(ny), 0);
    // x: distance along the row, two sweeps.
    for (Index y = 0; y < ny; ++y) {
        const std::uint8_t* f = flags.data() + flags.offset({0, y, z});
        std::uint8_t* d = rowDistance.data() + y * nx;
        bool any = false;
        for (Index x = 0; x < nx; ++x) any |= (f[x] & kNearIsosurface) != 0;
        rowHasNear[y] = any;
        if (!any) {
            std::fill_n(d, nx, far);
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
                const std::uint8_t* r = rowDistance.data() + yy * nx;
                for (Index x = 0; x < nx; ++x) o[x] = std::min(o[x], std::max(kk, r[x]));
            }
        }
        rowNear({0, y, z}) = any ? 1 : 0;
    }
}

void bandDistanceInto(const BoxArray<std::uint8_t>& planeDistance,
                      const BoxArray<std::uint8_t>& rowNear, const GridGeometry& geom,
                      const Box& box, int cap, BoxArray<std::uint8_t>& band) {
    const Index w = box.hi.x - box.lo.x;
    for (Index z = box.lo.z; z < box.hi.z; ++z) {
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            std::uint8_t* o = band.data() + band.offset({box.lo.x, y, z});
            std::copy_n(planeDistance.data() + planeDistance.offset({box.lo.x, y, z}), w, o);
            for (int k = 1; k <= cap; ++k) {
                const auto kk = static_cast<std::uint8_t>(k);
                for (Index zz : {z - k, z + k}) {
                    if (zz < 0 || zz >= geom.dims.z || !rowNear({0, y, zz})) continue;
                    const std::uint8_t* r =
                        planeDistance.data() + planeDistance.offset({box.lo.x, y, zz});
                    for (Index i = 0; i < w; ++i) o[i] = std::min(o[i], std::max(kk, r[i]));
                }
            }
        }
    }
}

BoxArray<std::uint8_t> rowNearArray(const GridGeometry& geom, Index ringPlanes) {
    const Box rows{{0, 0, 0}, {1, geom.dims.y, geom.dims.z}};
    return ringPlanes > 0 ? BoxArray<std::uint8_t>(rows, ringPlanes, 0) : BoxArray<std::uint8_t>(rows, 0);
}

BoxArray<std::uint8_t> computeBand(const BoxArray<std::uint8_t>& flags, const GridGeometry& geom,
                                   int cap) {
    const Box all = geom.vertexBox();
    BoxArray<std::uint8_t> planes(all), band(all), rows = rowNearArray(geom);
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
SHARPCT_INSTANTIATE(std::uint8_t)
SHARPCT_INSTANTIATE(std::int8_t)
SHARPCT_INSTANTIATE(std::uint16_t)
SHARPCT_INSTANTIATE(std::int16_t)
SHARPCT_INSTANTIATE(std::uint32_t)
SHARPCT_INSTANTIATE(std::int32_t)
SHARPCT_INSTANTIATE(float)
SHARPCT_INSTANTIATE(double)
#undef SHARPCT_INSTANTIATE

}  // namespace sharpct
