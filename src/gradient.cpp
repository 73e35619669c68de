#include "sharpct/gradient.hpp"

#include <algorithm>
#include <cmath>

namespace sharpct {

GradientField makeGradientField(const Box& box, Index ringPlanes) {
    if (ringPlanes <= 0)
        return {BoxArray<Vec3f>(box), BoxArray<Vec3f>(box), BoxArray<std::uint8_t>(box)};
    return {BoxArray<Vec3f>(box, ringPlanes, Vec3f{}), BoxArray<Vec3f>(box, ringPlanes, Vec3f{}),
            BoxArray<std::uint8_t>(box, ringPlanes, 0)};
}

template <class T>
GradientField computeGradients(const BoxView<T>& s, const GridGeometry& geom, const Box& outBox,
                               double isovalue, double minMagnitude) {
    GradientField out = makeGradientField(outBox);
    computeGradientsInto(s, geom, outBox, isovalue, minMagnitude, out);
    return out;
}

template <class T>
void computeGradientsInto(const BoxView<T>& s, const GridGeometry& geom, const Box& outBox,
                          double isovalue, double minMagnitude, GradientField& out) {
    const Index3 n = geom.dims;
    const double minMag2 = minMagnitude * minMagnitude;
    for (Index z = outBox.lo.z; z < outBox.hi.z; ++z) {
        for (Index y = outBox.lo.y; y < outBox.hi.y; ++y) {
            const bool rowInterior = z > 0 && z < n.z - 1 && y > 0 && y < n.y - 1;
            for (Index x = outBox.lo.x; x < outBox.hi.x; ++x) {
                const Index3 p{x, y, z};
                const double sv = static_cast<double>(s(p));
                const bool below = sv < isovalue;
                std::uint8_t flags = below ? kBelowIsovalue : 0;
                // Bipolar-edge endpoint: any grid neighbour on the other side of sigma.
                for (int d = 0; d < 3 && !(flags & kNearIsosurface); ++d) {
                    for (int step : {-1, 1}) {
                        Index3 q = p;
                        q[d] += step;
                        if (q[d] < 0 || q[d] >= n[d]) continue;
                        if ((static_cast<double>(s(q)) < isovalue) != below) {
                            flags |= kNearIsosurface;
                            break;
                        }
                    }
                }
                // Ring slots are reused: every output value is written, defined or not.
                out.gradient(p) = Vec3f{};
                out.normal(p) = Vec3f{};
                if (rowInterior && x > 0 && x < n.x - 1) {
                    const Vec3d g = centralDifference(s, geom, p);
                    const double mag2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
                    out.gradient(p) = {static_cast<float>(g[0]), static_cast<float>(g[1]),
                                       static_cast<float>(g[2])};
                    if (mag2 > 0.0 && mag2 >= minMag2) {
                        const double inv = 1.0 / std::sqrt(mag2);
                        out.normal(p) = {static_cast<float>(g[0] * inv),
                                         static_cast<float>(g[1] * inv),
                                         static_cast<float>(g[2] * inv)};
                        flags |= kGradientDefined;
                    }
                }
                out.flags(p) = flags;
            }
        }
    }
}

#define SHARPCT_INSTANTIATE(T)                                                              \
    template GradientField computeGradients<T>(const BoxView<T>&, const GridGeometry&,      \
                                               const Box&, double, double);                 \
    template void computeGradientsInto<T>(const BoxView<T>&, const GridGeometry&, const Box&, \
                                          double, double, GradientField&);
SHARPCT_INSTANTIATE(std::uint8_t)
SHARPCT_INSTANTIATE(std::int8_t)
SHARPCT_INSTANTIATE(std::uint16_t)
SHARPCT_INSTANTIATE(std::int16_t)
SHARPCT_INSTANTIATE(std::uint32_t)
SHARPCT_INSTANTIATE(std::int32_t)
SHARPCT_INSTANTIATE(float)
SHARPCT_INSTANTIATE(double)
#undef SHARPCT_INSTANTIATE

GradientField computeGradients(const Volume& volume, const Box& outBox, double isovalue,
                               double minMagnitude) {
    if (volume.components() != 1) throw ValueError("gradients need a scalar volume");
    return visitScalarType(volume.scalarType(), [&](auto tag) {
        using T = decltype(tag);
        const BoxView<T> view(volume.data<T>(), volume.geometry().vertexBox());
        return computeGradients(view, volume.geometry(), outBox, isovalue, minMagnitude);
    });
}

double defaultMinGradient(double minValue, double maxValue, const GridGeometry& geom) {
    const double maxSpacing =
        std::max({geom.spacingMm[0], geom.spacingMm[1], geom.spacingMm[2]});
    return 1e-3 * (maxValue - minValue) / maxSpacing;
}

}  // namespace sharpct
