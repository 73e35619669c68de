#include "sharpct/smooth.hpp"

#include "sharpct/detail/vector_clones.hpp"
#include "sharpct/error.hpp"

#include <oneapi/tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

namespace sharpct {

namespace {

/// out[i] = w[0] src[0][i] + w[1] src[1][i] + ... + w[k-1] src[k-1][i], summed in that order:
/// the one accumulation every pass uses, so the sums are the same in every path. The tap count
/// is a template argument where it is one of the common ones, so the sum stays in registers.
template <int K>
SHARPCT_VECTOR_CLONES void sumTapsFixed(float* __restrict out, const float* const* src,
                                        const float* w, Index n) {
    const float* s[K];
    float c[K];
    for (int t = 0; t < K; ++t) {
        s[t] = src[t];
        c[t] = w[t];
    }
    for (Index i = 0; i < n; ++i) {
        float a = c[0] * s[0][i];
        for (int t = 1; t < K; ++t) a += c[t] * s[t][i];
        out[i] = a;
    }
}

void sumTaps(float* out, const float* const* src, const std::vector<float>& w, Index n) {
    switch (w.size()) {
        case 1: sumTapsFixed<1>(out, src, w.data(), n); return;
        case 3: sumTapsFixed<3>(out, src, w.data(), n); return;
        case 5: sumTapsFixed<5>(out, src, w.data(), n); return;
        case 7: sumTapsFixed<7>(out, src, w.data(), n); return;
        case 9: sumTapsFixed<9>(out, src, w.data(), n); return;
        case 11: sumTapsFixed<11>(out, src, w.data(), n); return;
        case 13: sumTapsFixed<13>(out, src, w.data(), n); return;
        default: break;
    }
    for (Index i = 0; i < n; ++i) {
        float a = w[0] * src[0][i];
        for (std::size_t t = 1; t < w.size(); ++t) a += w[t] * src[t][i];
        out[i] = a;
    }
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
    const Index rx = kernel.radius(0), ry = kernel.radius(1), window = 2 * ry + 1;
    // scratch: a ring of the 2 ry + 1 x-smoothed rows the y pass reads (row y in slot
    // y mod window), then one padded input row (nx + 2 rx): the plane stays in cache.
    scratch.resize(static_cast<std::size_t>(window * nx + nx + 2 * rx));
    float* rows = scratch.data();
    float* padded = rows + window * nx;
    const std::vector<float>& wx = kernel.taps(0);
    const std::vector<float>& wy = kernel.taps(1);
    std::vector<const float*> src(std::max(wx.size(), wy.size()));
    auto xPass = [&](Index y) {  // x-smoothed row y into its slot
        const T* row = in.data() + in.offset({0, y, z});
        for (Index i = -rx; i < nx + rx; ++i) padded[i + rx] = static_cast<float>(row[std::clamp<Index>(i, 0, nx - 1)]);
        for (std::size_t t = 0; t < wx.size(); ++t) src[t] = padded + t;
        sumTaps(rows + (y % window) * nx, src.data(), wx, nx);
    };
    for (Index y = 0; y < std::min(ny, ry); ++y) xPass(y);
    for (Index y = 0; y < ny; ++y) {
        if (y + ry < ny) xPass(y + ry);
        for (std::size_t t = 0; t < wy.size(); ++t)
            src[t] = rows + (std::clamp<Index>(y + static_cast<Index>(t) - ry, 0, ny - 1) % window) * nx;
        sumTaps(out.data() + out.offset({0, y, z}), src.data(), wy, nx);
    }
}

void smoothPlanesZInto(const BoxView<float>& xy, const GridGeometry& geom, Index z0, Index z1,
                       Index y0, Index y1, const SmoothKernel& kernel, BoxArray<float>& out) {
    const Index nx = geom.dims.x, nz = geom.dims.z, rz = kernel.radius(2);
    const std::vector<float>& wz = kernel.taps(2);
    // Row by row, every plane of the range: the 2 rz + (z1 - z0) input rows of a row stay in
    // cache while its output rows are made.
    std::vector<const float*> src(wz.size());
    for (Index y = y0; y < y1; ++y)
        for (Index z = z0; z < z1; ++z) {
            for (std::size_t t = 0; t < wz.size(); ++t)
                src[t] = xy.data() + xy.offset({0, y, std::clamp<Index>(z + static_cast<Index>(t) - rz, 0, nz - 1)});
            sumTaps(out.data() + out.offset({0, y, z}), src.data(), wz, nx);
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
        smoothPlanesZInto(xy.view(), geom, z, z + 1, 0, geom.dims.y, kernel, result);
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
