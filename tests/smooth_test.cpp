// Tests of smooth.hpp: the Gaussian pre-smoothing, its separable passes and their bits.
#include "sharpct/smooth.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>

using namespace sharpct;

namespace {

Volume randomVolume(const Index3& dims, std::uint32_t seed) {
    Volume v({dims, {0.5, 0.5, 1.25}, {0, 0, 0}}, ScalarType::UInt16);
    std::mt19937 rng(seed);
    for (Index i = 0; i < dims.volume(); ++i) v.data<std::uint16_t>()[i] = static_cast<std::uint16_t>(rng() % 60000);
    return v;
}

}  // namespace

TEST(Smooth, KernelIsANormalisedGaussianAndZeroMeansOff) {
    const SmoothKernel k({0.8, 0.0, 1.5});
    EXPECT_TRUE(k.active());
    EXPECT_EQ(k.radius(0), 3);
    EXPECT_EQ(k.radius(1), 0);
    EXPECT_EQ(k.radius(2), 5);
    for (int d = 0; d < 3; ++d) {
        double sum = 0.0;
        for (float w : k.taps(d)) sum += w;
        EXPECT_NEAR(sum, 1.0, 1e-6) << d;
    }
    EXPECT_NEAR(k.taps(0)[4] / k.taps(0)[3], std::exp(-0.5 / (0.8 * 0.8)), 1e-6);
    EXPECT_FALSE(SmoothKernel({0.0, 0.0, 0.0}).active());
    EXPECT_THROW(SmoothKernel({0.1, 0.1, 0.1}), ValueError);
    EXPECT_THROW(SmoothKernel({5.0, 0.0, 0.0}), ValueError);
}

TEST(Smooth, ImpulseSpreadsAsTheProductOfTheTaps) {
    Volume v({{21, 19, 17}, {1, 1, 1}, {0, 0, 0}}, ScalarType::Float32);
    v.setValueAt({10, 9, 8}, 1.0);
    const SmoothKernel k({0.8, 1.0, 0.6});
    const Volume s = smoothVolume(v, k);
    double sum = 0.0;
    forEach(v.geometry().vertexBox(), [&](const Index3& p) {
        const double expected = (std::abs(p.x - 10) <= 3 && std::abs(p.y - 9) <= 3 && std::abs(p.z - 8) <= 2)
                                    ? double(k.taps(0)[p.x - 10 + 3]) * k.taps(1)[p.y - 9 + 3] * k.taps(2)[p.z - 8 + 2]
                                    : 0.0;
        EXPECT_NEAR(s.valueAt(p), expected, 1e-7);
        sum += s.valueAt(p);
    });
    EXPECT_NEAR(sum, 1.0, 1e-5);
}

TEST(Smooth, LinearFieldsAreUnchangedAwayFromTheGridFaces) {
    // The Gaussian is symmetric: a linear field comes back as it was, exactly but for float
    // rounding, wherever the taps stay in the grid (near the faces the edge samples repeat).
    Volume v({{24, 22, 20}, {1, 1, 1}, {0, 0, 0}}, ScalarType::Float32);
    forEach(v.geometry().vertexBox(), [&](const Index3& p) { v.setValueAt(p, 3.0 * p.x - 2.0 * p.y + 0.5 * p.z + 7.0); });
    const Volume s = smoothVolume(v, SmoothKernel({0.8, 0.8, 0.8}));
    forEach(v.geometry().vertexBox().expanded(-3), [&](const Index3& p) {
        EXPECT_NEAR(s.valueAt(p), v.valueAt(p), 1e-4) << p.x << "," << p.y << "," << p.z;
    });
}

TEST(Smooth, PlanesThroughRingsEqualTheWholeVolumeBitForBit) {
    // The streaming engine's order: x and y passes as planes arrive (into a ring of xy
    // planes), the z pass once the planes it reads are there. Same bits as smoothVolume.
    const Volume v = randomVolume({23, 17, 30}, 3);
    const SmoothKernel k({0.8, 0.8, 1.1});
    const Volume whole = smoothVolume(v, k);
    const GridGeometry& g = v.geometry();
    const Box all = g.vertexBox();
    const Index r = k.radius(2), ring = 2 * r + 3;
    BoxArray<float> xy(all, ring, 0.0f), out(all, 4, 0.0f);
    const BoxView<std::uint16_t> in(v.data<std::uint16_t>(), all);
    std::vector<float> scratch;
    for (Index z = 0; z < g.dims.z + r; ++z) {
        if (z < g.dims.z) smoothPlaneXYInto(in, g, z, k, xy, scratch);
        const Index done = z - r;  // every xy plane it reads is in the ring
        if (done < 0) continue;
        smoothPlanesZInto(xy.view(), g, done, done + 1, 0, g.dims.y, k, out);
        const float* a = out.data() + out.offset({0, 0, done});
        const float* b = whole.data<float>() + static_cast<std::size_t>(done * g.dims.x * g.dims.y);
        EXPECT_EQ(std::memcmp(a, b, sizeof(float) * static_cast<std::size_t>(g.dims.x * g.dims.y)), 0) << done;
    }
}
