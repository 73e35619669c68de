#include "sharpct/smooth.hpp"

#include "sharpct/detail/vector_clones.hpp"
#include "sharpct/error.hpp"

#include <oneapi/tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

namespace sharpct {

namespace {

/// acc[i] = w * src[i] (first tap) or acc[i] += w * src[i]: the one accumulation every pass
/// uses, so the order of the sums is the same in every path.
SHARPCT_VECTOR_CLONES void tap(float* __restrict acc, const float* __restrict src, float w, Index n,
                               bool first) {
    if (first)
        for (Index i = 0; i < n; ++i) acc[i] = w * src[i];
    else
        for (Index i = 0; i < n; ++i) acc[i] += w * src[i];
}

}  // namespace

SmoothKernel::SmoothKernel(const Vec3d& sigmaVoxels) : mSigma(sigmaVoxels) {
    for (std::size_t d = 0; d < 3; ++d) {
        const double s = sigmaVoxels[d];
        if (s == 0.0) {
            mTaps[d] = {1.0f};
            continue;
        }
        if (!(s >= 0.25 && s <= 4.0))
            throw ValueError("--smooth: sigma must be 0 (off) or in [0.25, 4] voxels");
        const int r = static_cast<int>(std::ceil(3.0 * s));
        std::vector<double> w(static_cast<std::size_t>(2 * r + 1));
        double sum = 0.0;
        for (int i = -r; i <= r; ++i) sum += w[static_cast<std::size_t>(i + r)] = std::exp(-0.5 * i * i / (s * s));
        for (double v : w) mTaps[d].push_back(static_cast<float>(v / sum));
        mRadius[d] = r;
    }
}

template <class T>
void smoothPlaneXYInto(const BoxView<T>& in, const GridGeometry& geom, Index z,
                       const SmoothKernel& kernel, BoxArray<float>& out,
                       std::vector<float>& scratch) {
    const Index nx = geom.dims.x, ny = geom.dims.y;
    const Index rx = kernel.radius(0), ry = kernel.radius(1);
    // scratch: the x-smoothed plane (nx * ny), then one padded input row (nx + 2 rx).
    scratch.resize(static_cast<std::size_t>(nx * ny + nx + 2 * rx));
    float* plane = scratch.data();
    float* row = plane + nx * ny;
    const std::vector<float>& wx = kernel.taps(0);
    for (Index y = 0; y < ny; ++y) {
        const T* src = in.data() + in.offset({0, y, z});
        for (Index i = -rx; i < nx + rx; ++i) row[i + rx] = static_cast<float>(src[std::clamp<Index>(i, 0, nx - 1)]);
        for (std::size_t t = 0; t < wx.size(); ++t) tap(plane + y * nx, row + t, wx[t], nx, t == 0);
    }
    const std::vector<float>& wy = kernel.taps(1);
    for (Index y = 0; y < ny; ++y) {
        float* dst = out.data() + out.offset({0, y, z});
        for (std::size_t t = 0; t < wy.size(); ++t) {
            const Index ys = std::clamp<Index>(y + static_cast<Index>(t) - ry, 0, ny - 1);
            tap(dst, plane + ys * nx, wy[t], nx, t == 0);
        }
    }
}

void smoothPlaneZInto(const BoxView<float>& xy, const GridGeometry& geom, Index z, Index y0,
                      Index y1, const SmoothKernel& kernel, BoxArray<float>& out) {
    const Index nx = geom.dims.x, nz = geom.dims.z, rz = kernel.radius(2);
    const std::vector<float>& wz = kernel.taps(2);
    for (Index y = y0; y < y1; ++y) {
        float* dst = out.data() + out.offset({0, y, z});
        for (std::size_t t = 0; t < wz.size(); ++t) {
            const Index zs = std::clamp<Index>(z + static_cast<Index>(t) - rz, 0, nz - 1);
            tap(dst, xy.data() + xy.offset({0, y, zs}), wz[t], nx, t == 0);
        }
    }
}

Volume smoothVolume(const Volume& volume, const SmoothKernel& kernel) {
    if (volume.components() != 1) throw ValueError(volume.sourcePath + ": not a scalar volume");
    const GridGeometry& geom = volume.geometry();
    const Box all = geom.vertexBox();
    BoxArray<float> xy(all);
    visitScalarType(volume.scalarType(), [&](auto tag) {
        using T = decltype(tag);
        const BoxView<T> in(volume.data<T>(), all);
        tbb::parallel_for(Index(0), geom.dims.z, [&](Index z) {
            std::vector<float> scratch;
            smoothPlaneXYInto(in, geom, z, kernel, xy, scratch);
        });
        return 0;
    });
    Volume out(geom, ScalarType::Float32);
    BoxArray<float> result(all);
    tbb::parallel_for(Index(0), geom.dims.z, [&](Index z) {
        smoothPlaneZInto(xy.view(), geom, z, 0, geom.dims.y, kernel, result);
    });
    std::copy_n(result.data(), result.size(), out.data<float>());
    out.sourcePath = volume.sourcePath;
    out.isovalueHint = volume.isovalueHint;
    out.keyValues = volume.keyValues;
    return out;
}

#define SHARPCT_INSTANTIATE(T)                                                                 \
    template void smoothPlaneXYInto<T>(const BoxView<T>&, const GridGeometry&, Index,         \
                                       const SmoothKernel&, BoxArray<float>&, std::vector<float>&);
SHARPCT_FOR_EACH_SCALAR_TYPE(SHARPCT_INSTANTIATE)
#undef SHARPCT_INSTANTIATE

}  // namespace sharpct
