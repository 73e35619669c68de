// Tests of gradient.hpp: central differences (eq. 1) and the vertex flags.
#include "sharpct/gradient.hpp"

#include "sharpct/band.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <utility>
#include <vector>

using namespace sharpct;

namespace {

// f = quadratic with all second derivatives constant (Proposition 10 applies).
double quadratic(double x, double y, double z) {
    return 0.7 * x * x - 0.3 * y * y + 0.2 * z * z + 0.5 * x * y - 0.4 * y * z + 0.1 * x * z +
           2.0 * x - 1.0 * y + 0.5 * z + 3.0;
}
Vec3d quadraticGradient(double x, double y, double z) {
    return {1.4 * x + 0.5 * y + 0.1 * z + 2.0, -0.6 * y + 0.5 * x - 0.4 * z - 1.0,
            0.4 * z - 0.4 * y + 0.1 * x + 0.5};
}

Volume makeVolume(const GridGeometry& g, ScalarType t, double (*f)(double, double, double)) {
    Volume v(g, t);
    forEach(g.vertexBox(), [&](const Index3& p) {
        const Vec3d w = g.worldFromGrid({double(p.x), double(p.y), double(p.z)});
        v.setValueAt(p, f(w[0], w[1], w[2]));
    });
    return v;
}

}  // namespace

TEST(Gradient, CentralDifferenceExactOnQuadraticWithAnisotropicSpacing) {
    // Proposition 10: with constant second derivatives the central difference is exact, for
    // any spacing per axis. Tolerance: double rounding of values ~1e2 divided by 2*0.2 mm.
    GridGeometry g{{9, 8, 7}, {0.2, 0.35, 0.8}, {-1.0, 0.5, 2.0}};
    const Volume v = makeVolume(g, ScalarType::Float64, quadratic);
    const BoxView<double> view(v.data<double>(), g.vertexBox());
    forEach(Box{{1, 1, 1}, {8, 7, 6}}, [&](const Index3& p) {
        const Vec3d w = g.worldFromGrid({double(p.x), double(p.y), double(p.z)});
        const Vec3d exact = quadraticGradient(w[0], w[1], w[2]);
        const Vec3d cd = centralDifference(view, g, p);
        for (int d = 0; d < 3; ++d) EXPECT_NEAR(cd[d], exact[d], 1e-12);
    });
    // The stage stores float32: relative error ~6e-8.
    const GradientField f = computeGradients(v, g.vertexBox(), 0.0, 1e-9);
    forEach(Box{{1, 1, 1}, {8, 7, 6}}, [&](const Index3& p) {
        const Vec3d w = g.worldFromGrid({double(p.x), double(p.y), double(p.z)});
        const Vec3d exact = quadraticGradient(w[0], w[1], w[2]);
        ASSERT_TRUE(f.defined(p));
        for (int d = 0; d < 3; ++d)
            EXPECT_NEAR(f.gradient(p)[d], exact[d], 1e-6 * (1.0 + std::fabs(exact[d])));
        double n2 = 0;
        for (int d = 0; d < 3; ++d) n2 += double(f.normal(p)[d]) * f.normal(p)[d];
        EXPECT_NEAR(n2, 1.0, 1e-6);
    });
}

TEST(Gradient, BoundaryVerticesHaveNoGradient) {
    GridGeometry g{{5, 6, 7}, {1, 1, 1}, {0, 0, 0}};
    const Volume v = makeVolume(g, ScalarType::Float32, quadratic);
    const GradientField f = computeGradients(v, g.vertexBox(), 0.0, 1e-9);
    forEach(g.vertexBox(), [&](const Index3& p) {
        const bool boundary = p.x == 0 || p.y == 0 || p.z == 0 || p.x == 4 || p.y == 5 || p.z == 6;
        EXPECT_EQ(f.defined(p), !boundary) << p.x << "," << p.y << "," << p.z;
        if (boundary) {
            EXPECT_EQ(f.gradient(p), (Vec3f{0, 0, 0}));
        }
    });
}

TEST(Gradient, SmallGradientsAreUndefinedAndEveryTypeGivesTheSameResult) {
    GridGeometry g{{6, 6, 6}, {0.5, 0.5, 1.0}, {0, 0, 0}};
    // f = 10 x (world mm) on every dtype: exact in all of them for these values.
    auto linear = [](double x, double, double) { return 10.0 * x; };
    const ScalarType types[] = {ScalarType::UInt8,  ScalarType::Int8,    ScalarType::UInt16,
                                ScalarType::Int16,  ScalarType::UInt32,  ScalarType::Int32,
                                ScalarType::Float32, ScalarType::Float64};
    for (ScalarType t : types) {
        const Volume v = makeVolume(g, t, +linear);
        const GradientField f = computeGradients(v, g.vertexBox(), 12.0, 1.0);
        EXPECT_TRUE(f.defined({2, 2, 2})) << scalarTypeName(t);
        EXPECT_FLOAT_EQ(f.gradient({2, 2, 2})[0], 10.0f) << scalarTypeName(t);
        EXPECT_FLOAT_EQ(f.gradient({2, 2, 2})[2], 0.0f) << scalarTypeName(t);
        // The isosurface x = 1.2 mm crosses the edge between i = 2 and i = 3.
        EXPECT_TRUE(f.flags({2, 3, 3}) & kNearIsosurface);
        EXPECT_TRUE(f.flags({3, 3, 3}) & kNearIsosurface);
        EXPECT_FALSE(f.flags({1, 3, 3}) & kNearIsosurface);
        EXPECT_TRUE(f.flags({2, 3, 3}) & kBelowIsovalue);
        EXPECT_FALSE(f.flags({3, 3, 3}) & kBelowIsovalue);
        // |g| = 10 is below a minimum of 11: undefined.
        const GradientField strict = computeGradients(v, g.vertexBox(), 12.0, 11.0);
        EXPECT_FALSE(strict.defined({2, 2, 2}));
    }
}

TEST(Gradient, DefaultMinimumScalesWithTheData) {
    GridGeometry g{{2, 2, 2}, {0.2, 0.2, 0.4}, {0, 0, 0}};
    EXPECT_DOUBLE_EQ(defaultMinGradient(0.0, 40000.0, g), 1e-3 * 40000.0 / 0.4);
    EXPECT_DOUBLE_EQ(defaultMinGradient(-5.0, 5.0, g), 1e-3 * 10.0 / 0.4);
}

TEST(Gradient, BrickResultsEqualWholeVolumeResults) {
    GridGeometry g{{11, 9, 10}, {0.3, 0.3, 0.7}, {0, 0, 0}};
    const Volume v = makeVolume(g, ScalarType::Float32, quadratic);
    const GradientField whole = computeGradients(v, g.vertexBox(), 5.0, 1e-3);
    const Box brick{{3, 2, 4}, {8, 9, 10}};
    const GradientField part = computeGradients(v, brick, 5.0, 1e-3);
    forEach(brick, [&](const Index3& p) {
        EXPECT_EQ(part.gradient(p), whole.gradient(p));
        EXPECT_EQ(part.normal(p), whole.normal(p));
        EXPECT_EQ(part.flags(p), whole.flags(p));
    });
}

TEST(Gradient, BandLimitedNormalsAreTheFullNormalsInsideTheBand) {
    // The streaming normals (a vector kernel over each row's band span) against the stored-
    // gradient path, bit for bit, for float and uint16 samples; outside the spans: undefined.
    const GridGeometry g{{85, 17, 13}, {0.4, 0.5, 0.7}, {0, 0, 0}};
    for (const ScalarType t : {ScalarType::Float32, ScalarType::UInt16}) {
        const Volume v = makeVolume(g, t, [](double x, double y, double z) {
            return 100.0 * std::sin(0.4 * x + 0.1 * y * y) + 30.0 * z + 200.0;
        });
        const double iso = 250.0, minMag = 1.0;
        const GradientField full = computeGradients(v, g.vertexBox(), iso, minMag);
        // Spans of every kind: empty, short, from the row's start, to its end, the whole row.
        BandSpans band(g, {4});
        for (Index z = 0; z < g.dims.z; ++z)
            for (Index y = 0; y < g.dims.y; ++y) {
                const auto lo = static_cast<std::int32_t>((y * 13 + z * 7) % 60);
                const std::int32_t hi[] = {lo, lo + 5, 85, lo + 25, 85};
                band.span(0, y, z) = {(y + z) % 5 == 4 ? 0 : lo, hi[(y + z) % 5]};
            }
        auto inSpan = [&](const Index3& p) {
            const RowSpan& s = band.span(0, p.y, p.z);
            return p.x >= s.lo && p.x < s.hi;
        };
        GradientField banded;
        banded.flags = BoxArray<std::uint8_t>(g.vertexBox(), 0);
        banded.normal = NormalArray(g.vertexBox());
        visitScalarType(t, [&](auto tag) {
            using T = decltype(tag);
            const BoxView<T> view(v.data<T>(), g.vertexBox());
            computeNormalsInto(view, g, g.vertexBox(), minMag, &band, 4, banded);
            return 0;
        });
        Index inside = 0;
        forEach(g.vertexBox(), [&](const Index3& p) {
            if (!inSpan(p)) {
                EXPECT_FALSE(banded.defined(p));
                return;
            }
            EXPECT_EQ(banded.defined(p), full.defined(p));
            if (!full.defined(p)) return;
            ++inside;
            EXPECT_EQ(banded.normal(p), full.normal(p));
        });
        EXPECT_GT(inside, 1000);
    }
}

TEST(Gradient, BandRingKeepsEveryLivePlanesRowsApartWithinItsBound) {
    // Planes of random row spans (empty, whole, clipped, tiny next to whole rows: the most
    // blocks) placed one after another; after each, every value written into the planes still
    // in the ring must be there. A row overlapping another, or a block reused too early,
    // overwrites one; a plane needing more blocks than the bound trips an assertion.
    const Index nx = 37, ny = 23, planes = 5;
    NormalArray ring = NormalArray::bandRing({{0, 0, 0}, {nx, ny, 60}}, planes);
    std::uint32_t seed = 12345;
    auto next = [&] { return seed = seed * 1664525u + 1013904223u; };
    std::vector<std::vector<std::pair<Index, Index>>> spans(60);
    auto value = [](int d, Index x, Index y, Index z) {
        return float(d + 4 * (x + 64 * (y + 64 * z)));
    };
    auto check = [&](const NormalArray& a, Index z) {
        for (Index y = 0; y < ny; ++y) {
            const auto [lo, hi] = spans[static_cast<std::size_t>(z)][static_cast<std::size_t>(y)];
            for (int d = 0; d < 3; ++d)
                for (Index x = std::max<Index>(lo, 0); x < std::min(hi, nx); ++x)
                    ASSERT_EQ(a.rowPointer(d, {x, y, z})[0], value(d, x, y, z))
                        << x << " " << y << " " << z;
        }
    };
    for (Index z = 0; z < 60; ++z) {
        auto& s = spans[static_cast<std::size_t>(z)];
        for (Index y = 0; y < ny; ++y) {
            const std::uint32_t kind = z >= 40 && z < 50 ? 1 : next() % 5;  // whole planes too
            const Index a = Index(next() % nx), b = Index(next() % nx);
            s.emplace_back(kind == 0   ? std::pair<Index, Index>(0, 0)
                           : kind == 1 ? std::pair<Index, Index>(-3, nx + 5)
                           : kind == 2
                               ? std::pair<Index, Index>(a, a + 1)
                               : std::pair<Index, Index>(std::min(a, b), std::max(a, b) + 1));
        }
        ring.placePlane(z, [&](Index y) { return s[static_cast<std::size_t>(y)]; });
        for (Index y = 0; y < ny; ++y)
            for (int d = 0; d < 3; ++d)
                for (Index x = std::max<Index>(s[static_cast<std::size_t>(y)].first, 0);
                     x < std::min(s[static_cast<std::size_t>(y)].second, nx); ++x)
                    ring.rowPointer(d, {x, y, z})[0] = value(d, x, y, z);
        for (Index live = std::max<Index>(0, z - planes + 1); live <= z; ++live) check(ring, live);
    }
    // A copy holds the same values in storage of its own.
    NormalArray copy = ring;
    for (Index live = 60 - planes; live < 60; ++live) check(copy, live);
    for (Index y = 0; y < ny; ++y) {
        const auto [lo, hi] = spans[59][static_cast<std::size_t>(y)];
        if (std::max<Index>(lo, 0) < std::min(hi, nx))
            for (int d = 0; d < 3; ++d)
                copy.rowPointer(d, {std::max<Index>(lo, 0), y, 59})[0] = -1.0f;
    }
    for (Index live = 60 - planes; live < 60; ++live) check(ring, live);
}
