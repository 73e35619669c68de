#include "sharpct/io/resample_z.hpp"

#include "sharpct/error.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

namespace sharpct::io {

namespace {

/// Keys' cubic convolution kernel with a = -1/2 (interpolating, exact for quadratics).
double keys(double t) {
    t = std::abs(t);
    if (t < 1.0) return (1.5 * t - 2.5) * t * t + 1.0;
    if (t < 2.0) return ((-0.5 * t + 2.5) * t - 4.0) * t + 2.0;
    return 0.0;
}

class ResampledZReader final : public VolumeReader {
public:
    ResampledZReader(std::unique_ptr<VolumeReader> source, double factor, const ZSharpen& sharpen)
        : mSource(std::move(source)), mFactor(factor) {
        mInfo = resampledZInfo(mSource->info(), factor);
        if (sharpen.active()) {  // the mask's taps: (1 + a) at 0, minus a times the Gaussian's
            const int r = static_cast<int>(std::ceil(3.0 * sharpen.sigma));
            double sum = 0.0;
            for (int k = -r; k <= r; ++k) sum += std::exp(-0.5 * k * k / (sharpen.sigma * sharpen.sigma));
            for (int k = -r; k <= r; ++k)
                mTaps.push_back(static_cast<float>((k == 0 ? 1.0 + sharpen.amount : 0.0) -
                                                   sharpen.amount *
                                                       std::exp(-0.5 * k * k / (sharpen.sigma * sharpen.sigma)) / sum));
        }
    }

    void readBox(const Box& box, void* out) override {
        if (!mInfo.geometry.vertexBox().contains(box) || box.empty())
            throw ValueError(mInfo.sourcePath + ": box outside the volume");
        const Index srcZ = mSource->info().geometry.dims.z;
        const Index z0 = std::max<Index>(0, tap(box.lo.z).first - 1);
        const Index z1 = std::min<Index>(srcZ, tap(box.hi.z - 1).first + 3);
        const std::size_t plane = static_cast<std::size_t>((box.hi.x - box.lo.x) * (box.hi.y - box.lo.y));
        if (mTaps.empty()) {
            readAsFloat({{box.lo.x, box.lo.y, z0}, {box.hi.x, box.hi.y, z1}}, plane);
        } else {
            sharpened(box, z0, z1, plane);
        }
        float* dst = static_cast<float*>(out);
        for (Index z = box.lo.z; z < box.hi.z; ++z, dst += plane) {
            const auto [base, t] = tap(z);
            const float* at[4];
            float w[4];
            for (int j = 0; j < 4; ++j) {
                const Index s = std::clamp<Index>(base - 1 + j, 0, srcZ - 1);
                at[j] = mPlanes.data() + static_cast<std::size_t>(s - z0) * plane;
                w[j] = static_cast<float>(keys(t - (j - 1)));
            }
            if (t == 0.0) {
                std::copy(at[1], at[1] + plane, dst);
                continue;
            }
            for (std::size_t i = 0; i < plane; ++i)
                dst[i] = ((w[0] * at[0][i] + w[1] * at[1][i]) + w[2] * at[2][i]) + w[3] * at[3][i];
        }
        mBytesRead = mSource->bytesRead();
    }

private:
    /// Source plane at or below output plane z, and the fraction beyond it (0 on a plane).
    std::pair<Index, double> tap(Index z) const {
        const double s = static_cast<double>(z) / mFactor;
        Index base = static_cast<Index>(std::floor(s));
        double t = s - static_cast<double>(base);
        if (t < 1e-9) t = 0.0;
        if (t > 1.0 - 1e-9) {
            ++base;
            t = 0.0;
        }
        return {base, t};
    }

    /// Source planes [z0, z1) of the box's x, y, sharpened along z, into mPlanes: the planes
    /// the mask reaches are read, and each output plane is a sum of taps in a fixed order, so
    /// every box decomposition gives the same values.
    void sharpened(const Box& box, Index z0, Index z1, std::size_t plane) {
        const Index srcZ = mSource->info().geometry.dims.z;
        const Index r = static_cast<Index>(mTaps.size() / 2);
        const Index r0 = std::max<Index>(0, z0 - r), r1 = std::min<Index>(srcZ, z1 + r);
        readAsFloat({{box.lo.x, box.lo.y, r0}, {box.hi.x, box.hi.y, r1}}, plane);
        mSharp.assign(plane * static_cast<std::size_t>(z1 - z0), 0.0f);
        for (Index z = z0; z < z1; ++z) {
            float* out = mSharp.data() + static_cast<std::size_t>(z - z0) * plane;
            for (Index k = -r; k <= r; ++k) {
                const Index s = std::clamp<Index>(z + k, 0, srcZ - 1);
                const float w = mTaps[static_cast<std::size_t>(k + r)];
                const float* in = mPlanes.data() + static_cast<std::size_t>(s - r0) * plane;
                for (std::size_t i = 0; i < plane; ++i) out[i] += w * in[i];
            }
        }
        mPlanes.swap(mSharp);
    }

    /// The source's samples of `box` as floats in mPlanes.
    void readAsFloat(const Box& box, std::size_t plane) {
        const std::size_t count = plane * static_cast<std::size_t>(box.hi.z - box.lo.z);
        mPlanes.resize(count);
        visitScalarType(mSource->info().type, [&](auto tag) {
            using T = decltype(tag);
            if constexpr (std::is_same_v<T, float>) {
                mSource->readBox(box, mPlanes.data());
            } else {
                mRaw.resize(count * sizeof(T));
                mSource->readBox(box, mRaw.data());
                const T* v = reinterpret_cast<const T*>(mRaw.data());
                for (std::size_t i = 0; i < count; ++i) mPlanes[i] = static_cast<float>(v[i]);
            }
        });
    }

    std::unique_ptr<VolumeReader> mSource;
    double mFactor;
    std::vector<float> mPlanes, mSharp;
    std::vector<float> mTaps;  // the unsharp mask along z, -r .. r (empty: none)
    std::vector<unsigned char> mRaw;
};

}  // namespace

VolumeInfo resampledZInfo(const VolumeInfo& source, double factor) {
    VolumeInfo info = source;
    const Index nz = info.geometry.dims.z;
    info.geometry.dims.z = static_cast<Index>(std::floor(static_cast<double>(nz - 1) * factor + 1e-9)) + 1;
    info.geometry.spacingMm[2] /= factor;
    info.type = ScalarType::Float32;
    return info;
}

double isotropicZFactor(const GridGeometry& geometry) {
    const Vec3d& h = geometry.spacingMm;
    const double f = h[2] / std::min(h[0], h[1]);
    return f > 1.05 ? f : 1.0;
}

std::unique_ptr<VolumeReader> resampleZ(std::unique_ptr<VolumeReader> source, double factor,
                                        const ZSharpen& sharpen) {
    if (!(factor > 1.0 && factor <= 64.0))
        throw ValueError("resampleZ: factor must be in (1, 64], got " + std::to_string(factor));
    return std::make_unique<ResampledZReader>(std::move(source), factor, sharpen);
}

}  // namespace sharpct::io
