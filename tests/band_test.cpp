// Tests of band.hpp: the distance transform against brute force, and band-limited work giving
// exactly the vertices and features of the full computation (the dependency cone is right).
#include "sharpct/band.hpp"

#include "sharpct/pipeline.hpp"
#include "sharpct/synth.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <vector>

using namespace sharpct;

namespace {

/// 1 where the Chebyshev distance to S (kNearIsosurface) is at most r: S dilated by r along x,
/// then y, then z (the L-infinity ball is the product of the three intervals).
BoxArray<std::uint8_t> withinDistance(const BoxArray<std::uint8_t>& flags, const GridGeometry& geom,
                                      int r) {
    const Box grid = geom.vertexBox();
    BoxArray<std::uint8_t> in(grid, 0);
    forEach(grid, [&](const Index3& v) { in(v) = (flags(v) & kNearIsosurface) ? 1 : 0; });
    for (int axis = 0; axis < 3; ++axis) {
        BoxArray<std::uint8_t> out(grid, 0);
        forEach(grid, [&](const Index3& v) {
            for (Index k = -r; k <= r && !out(v); ++k) {
                Index3 u = v;
                u[axis] += k;
                if (grid.contains(u) && in(u)) out(v) = 1;
            }
        });
        in = std::move(out);
    }
    return in;
}

bool sameVertex(const IsoVertex& a, const IsoVertex& b) {
    return a.cube == b.cube && a.type == b.type && a.selectedCount == b.selectedCount &&
           a.fallback == b.fallback &&
           std::memcmp(a.positionMm.data(), b.positionMm.data(), sizeof(Vec3d)) == 0 &&
           std::memcmp(a.direction.data(), b.direction.data(), sizeof(a.direction)) == 0;
}

}  // namespace

TEST(Band, RadiiFollowTheDependencyCone) {
    const BandRadii r(4, 2);  // the paper's defaults
    EXPECT_EQ(r.feature, 5);
    EXPECT_EQ(r.extend(2), 5);
    EXPECT_EQ(r.extend(1), 8);
    EXPECT_EQ(r.findReliable, 11);
    EXPECT_EQ(r.normals, 14);
    EXPECT_EQ(r.cap(), 14);
    EXPECT_EQ(r.levels(), (std::vector<int>{5, 8, 11, 14}));
    const BandRadii none(3, 0);
    EXPECT_EQ(none.findReliable, 4);
    EXPECT_EQ(none.normals, 7);
    EXPECT_EQ(none.levels(), (std::vector<int>{4, 7}));
}

namespace {

/// Every row's span for every level against brute force: the hull of the row's vertices whose
/// Chebyshev distance to the nearest of `near` is at most the level.
void expectSpansAreRowHulls(const GridGeometry& geom, const std::vector<Index3>& near,
                            const std::vector<int>& levels) {
    BoxArray<std::uint8_t> flags(geom.vertexBox(), 0);
    for (const Index3& p : near) flags(p) = kNearIsosurface;
    flags({3, 3, 3}) |= kBelowIsovalue;  // other bits do not count
    const BandSpans band = computeBand(flags, geom, levels);
    ASSERT_EQ(band.levels(), levels);
    for (Index z = 0; z < geom.dims.z; ++z)
        for (Index y = 0; y < geom.dims.y; ++y)
            for (std::size_t l = 0; l < levels.size(); ++l) {
                Index lo = geom.dims.x, hi = 0;
                for (Index x = 0; x < geom.dims.x; ++x) {
                    Index d = 1000;
                    for (const Index3& p : near)
                        d = std::min(d, std::max({std::abs(x - p.x), std::abs(y - p.y), std::abs(z - p.z)}));
                    if (d <= levels[l]) {
                        lo = std::min(lo, x);
                        hi = x + 1;
                    }
                }
                const RowSpan& s = band.span(static_cast<int>(l), y, z);
                if (hi == 0) {
                    ASSERT_TRUE(s.empty()) << "level " << levels[l] << " row " << y << "," << z;
                } else {
                    ASSERT_EQ(s.lo, lo) << "level " << levels[l] << " row " << y << "," << z;
                    ASSERT_EQ(s.hi, hi) << "level " << levels[l] << " row " << y << "," << z;
                }
            }
}

}  // namespace

TEST(Band, SpansAreTheRowHullsOfTheChebyshevBand) {
    const GridGeometry geom{{23, 19, 17}, {1, 1, 1}, {0, 0, 0}};
    const std::vector<Index3> near = {{0, 0, 0}, {11, 9, 8}, {22, 3, 16}, {5, 18, 2}, {12, 10, 9}};
    expectSpansAreRowHulls(geom, near, {1});
    expectSpansAreRowHulls(geom, near, {0, 2, 5, 9});
    expectSpansAreRowHulls(geom, near, BandRadii(4, 2).levels());
    // Wider than the grid: every row within reach spans it all.
    expectSpansAreRowHulls(geom, near, {30});
}

TEST(Band, DenseSetsAgreeToo) {
    // Rows with many vertices of S and rows with a few, across word boundaries of the row scan.
    for (const Index nx : {Index(41), Index(130)}) {  // whole 8-byte words and tails
        const GridGeometry geom{{nx, 13, 11}, {1, 1, 1}, {0, 0, 0}};
        std::vector<Index3> near;
        std::uint32_t state = 12345;
        forEach(geom.vertexBox(), [&](const Index3& p) {
            state = state * 1664525u + 1013904223u;
            const bool denseRow = p.y % 3 == 0;  // every third row dense, the others sparse
            if ((state >> 24) < (denseRow ? 100u : 3u)) near.push_back(p);
        });
        expectSpansAreRowHulls(geom, near, {0, 3, 9});
    }
}

TEST(Band, EmptySetHasEmptySpans) {
    const GridGeometry geom{{9, 8, 7}, {1, 1, 1}, {0, 0, 0}};
    const BoxArray<std::uint8_t> flags(geom.vertexBox(), 0);
    const BandSpans band = computeBand(flags, geom, {2, 6});
    for (Index z = 0; z < 7; ++z)
        for (Index y = 0; y < 8; ++y)
            for (int l = 0; l < 2; ++l) EXPECT_TRUE(band.span(l, y, z).empty());
}

TEST(Band, ClassifyMarksBipolarEdgeEndpoints) {
    // f = x, isovalue 4.5: the bipolar edges are x = 4 .. 5 only.
    const GridGeometry geom{{10, 6, 5}, {1, 1, 1}, {0, 0, 0}};
    std::vector<float> s(static_cast<std::size_t>(geom.vertexCount()));
    forEach(geom.vertexBox(), [&](const Index3& p) { s[geom.linearVertex(p)] = float(p.x); });
    const BoxView<float> view(s.data(), geom.vertexBox());
    BoxArray<std::uint8_t> flags(geom.vertexBox(), 0xff);
    classifyInto(view, geom, geom.vertexBox(), 4.5, flags);
    forEach(geom.vertexBox(), [&](const Index3& p) {
        const std::uint8_t want = static_cast<std::uint8_t>((p.x <= 4 ? kBelowIsovalue : 0) |
                                                            (p.x == 4 || p.x == 5 ? kNearIsosurface : 0));
        ASSERT_EQ(int(flags(p)), int(want)) << p.x;
    });
}

// The claim band limiting rests on: skipping every vertex outside the band changes no vertex,
// no feature and no near-isosurface count, for the Table 1 fields, noisy input and other
// region radii and iteration counts (which move the radii). The radii are worst-case bounds
// that real fields rarely need in full, so the outputs alone miss a cone too narrow by one;
// the marks checked within each radius catch it (checked by mutation: FINDRELIABLE run to
// radius 10).
TEST(Band, BandLimitedWorkGivesIdenticalResults) {
    struct Case {
        const char* name;
        double noise;
        int regionRadius, iterations;
        double alpha2 = 20.0;  // small: few reliable gradients, G' spreads to the region's edge
    };
    for (const Case& c : {Case{"cube", 0.0, 4, 2}, Case{"twocube", 0.0, 4, 2},
                          Case{"flange", 0.0, 4, 2}, Case{"cone", 0.0, 4, 2},
                          Case{"cannon", 0.0, 4, 2}, Case{"annulus", 0.0, 4, 2},
                          Case{"cube", 0.1, 4, 2}, Case{"twocube", 0.0, 2, 0},
                          Case{"flange", 0.05, 3, 3}, Case{"flange", 0.0, 4, 2, 3.0},
                          Case{"cone", 0.02, 4, 2, 4.0}, Case{"annulus", 0.0, 4, 1, 2.0}}) {
        SynthSpec spec = defaultSynthSpec(c.name);
        spec.dims = {61, 53, 67};
        spec.noise = c.noise;
        const SynthField f = synthesize(spec);
        Parameters p;
        p.isovalue = f.isovalue;
        p.minGradient = 1e-3;
        p.features.select.regionRadius = c.regionRadius;
        p.reliable.extendIterations = c.iterations;
        p.reliable.alpha2Deg = c.alpha2;
        p.bandLimited = false;
        const RunResult full = runInCore(f.scalar, p);
        p.bandLimited = true;
        const RunResult band = runInCore(f.scalar, p);
        const std::string what = std::string(c.name) + " noise " + std::to_string(c.noise);
        ASSERT_GT(full.vertices.size(), 100u) << what;
        ASSERT_EQ(full.vertices.size(), band.vertices.size()) << what;
        for (std::size_t i = 0; i < full.vertices.size(); ++i)
            ASSERT_TRUE(sameVertex(full.vertices[i], band.vertices[i])) << what << " vertex " << i;
        ASSERT_EQ(full.features.size(), band.features.size()) << what;
        for (std::size_t i = 0; i < full.features.size(); ++i)
            ASSERT_TRUE(sameVertex(full.features[i], band.features[i])) << what << " feature " << i;
        EXPECT_EQ(full.nearIsosurface.vertices, band.nearIsosurface.vertices) << what;
        EXPECT_EQ(full.nearIsosurface.findReliable, band.nearIsosurface.findReliable) << what;
        EXPECT_EQ(full.nearIsosurface.reliable, band.nearIsosurface.reliable) << what;
        // Each stage's marks are exact within its radius (the induction the band rests on),
        // whatever it computed beyond.
        const BandRadii radii(c.regionRadius, c.iterations);
        const BoxArray<std::uint8_t> nearFR = withinDistance(full.gradients.flags, f.scalar.geometry(), radii.findReliable);
        const BoxArray<std::uint8_t> nearFeature = withinDistance(full.gradients.flags, f.scalar.geometry(), radii.feature);
        Index checked = 0;
        forEach(f.scalar.geometry().vertexBox(), [&](const Index3& v) {
            if (nearFR(v)) {
                ASSERT_EQ(band.findReliable(v), full.findReliable(v)) << what << " FINDRELIABLE";
                ++checked;
            }
            if (nearFeature(v)) ASSERT_EQ(band.reliable(v), full.reliable(v)) << what << " final";
        });
        EXPECT_GT(checked, 10000) << what;
        // And the work really was skipped somewhere: fewer marks overall.
        const auto marked = [](const BoxArray<std::uint8_t>& m) {
            return std::count(m.data(), m.data() + m.size(), 1);
        };
        EXPECT_LT(marked(band.findReliable), marked(full.findReliable)) << what;
    }
}

TEST(Band, IntegerClassifyMatchesTheExactComparison) {
    // uint16 samples f = 1000 x: the integer fast path must agree with double(v) < sigma for
    // fractional, integral and out-of-range isovalues.
    const GridGeometry geom{{12, 5, 5}, {1, 1, 1}, {0, 0, 0}};
    std::vector<std::uint16_t> s(static_cast<std::size_t>(geom.vertexCount()));
    forEach(geom.vertexBox(), [&](const Index3& p) {
        s[geom.linearVertex(p)] = static_cast<std::uint16_t>(p.x == 11 ? 65535 : 1000 * p.x);
    });
    const BoxView<std::uint16_t> view(s.data(), geom.vertexBox());
    for (double iso : {4500.5, 5000.0, 4999.999, 0.0, -3.0, 65535.0, 65535.5, 1e9}) {
        BoxArray<std::uint8_t> flags(geom.vertexBox(), 0);
        classifyInto(view, geom, geom.vertexBox(), iso, flags);
        forEach(geom.vertexBox(), [&](const Index3& p) {
            const bool below = double(view(p)) < iso;
            ASSERT_EQ(bool(flags(p) & kBelowIsovalue), below) << "iso " << iso << " x " << p.x;
        });
    }
}

TEST(Band, FloatClassifyMatchesTheExactComparison) {
    // Float samples straddling isovalues that are not floats (0.1), are floats, or lie beyond
    // the float range: the float-domain compare must agree with double(v) < sigma.
    const GridGeometry geom{{9, 3, 3}, {1, 1, 1}, {0, 0, 0}};
    const float p01 = 0.1f;  // > 0.1 as a double
    const float below01 = std::nextafter(p01, 0.0f);
    const float values[9] = {below01, p01, std::nextafter(p01, 1.0f), -1e30f, 1e30f,
                             0.0f, 1.0f, -0.0f, 3.5f};
    std::vector<float> s(static_cast<std::size_t>(geom.vertexCount()));
    forEach(geom.vertexBox(), [&](const Index3& p) { s[geom.linearVertex(p)] = values[p.x]; });
    const BoxView<float> view(s.data(), geom.vertexBox());
    for (double iso : {0.1, double(p01), double(below01), 3.5, 0.0, -1e300, 1e300, 1e38 * 10}) {
        BoxArray<std::uint8_t> flags(geom.vertexBox(), 0);
        classifyInto(view, geom, geom.vertexBox(), iso, flags);
        forEach(geom.vertexBox(), [&](const Index3& p) {
            ASSERT_EQ(bool(flags(p) & kBelowIsovalue), double(view(p)) < iso)
                << "iso " << iso << " x " << p.x;
        });
    }
}
