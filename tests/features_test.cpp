// Tests of features.hpp: per-cube vertices, classification and the documented fallbacks.
#include "sharpct/features.hpp"

#include "sharpct/reliable.hpp"
#include "sharpct/synth.hpp"
#include "sharpct/volume.hpp"

#include <gtest/gtest.h>

using namespace sharpct;

namespace {

struct Field {
    SynthField synth;
    GradientField gradients;
    BoxArray<std::uint8_t> reliable;
};

Field make(const char* name, Index n) {
    SynthSpec spec = defaultSynthSpec(name);
    spec.dims = {n, n, n};
    Field f{synthesize(spec), {}, {}};
    const GridGeometry& g = f.synth.scalar.geometry();
    f.gradients = computeGradients(f.synth.scalar, g.vertexBox(), f.synth.isovalue, 1e-3);
    f.reliable = religrad(f.gradients, g, ReliableParams{}).reliable;
    return f;
}

}  // namespace

TEST(Features, NoReliableGradientFallsBackToQAsSmooth) {
    Field f = make("corner", 32);
    const BoxArray<std::uint8_t> none(f.synth.scalar.geometry().vertexBox(), 0);
    FeatureCounts counts;
    const auto v = computeIsoVertices(f.synth.scalar, f.gradients, none,
                                      f.synth.scalar.geometry().cubeBox(), f.synth.isovalue,
                                      FeatureParams{}, counts);
    ASSERT_GT(counts.activeCubes, 100);
    EXPECT_EQ(counts.fallbackNoGradient, counts.activeCubes);
    EXPECT_EQ(counts.smooth, counts.activeCubes);
    for (const IsoVertex& x : v) {
        EXPECT_TRUE(x.fallback);
        EXPECT_EQ(x.type, VertexType::Smooth);
        EXPECT_EQ(x.selectedCount, 0);
        // q is an average of edge points of the cube: inside it.
        for (int d = 0; d < 3; ++d) {
            EXPECT_GE(x.positionGrid[d], double(x.cube[d]));
            EXPECT_LE(x.positionGrid[d], double(x.cube[d] + 1));
        }
    }
}

TEST(Features, FarSolutionsFallBackAndTheLimitIsAnOption) {
    // Near a sharp corner, cubes that see all three faces solve to the corner, which for the
    // cubes around it lies outside them. With a zero limit those fall back; with the default
    // one-cube limit (L-inf, grid units) the cubes next to the corner keep the corner.
    Field f = make("corner", 32);
    const Box cubes = f.synth.scalar.geometry().cubeBox();
    FeatureParams strict;
    strict.farLimitCubes = 0.0;
    FeatureCounts cs, cd;
    const auto vs = computeIsoVertices(f.synth.scalar, f.gradients, f.reliable, cubes,
                                       f.synth.isovalue, strict, cs);
    const auto vd = computeIsoVertices(f.synth.scalar, f.gradients, f.reliable, cubes,
                                       f.synth.isovalue, FeatureParams{}, cd);
    EXPECT_GT(cs.fallbackFar, cd.fallbackFar);
    EXPECT_GT(cd.corner, cs.corner);
    for (const IsoVertex& x : vs) {
        if (!x.fallback) {
            for (int d = 0; d < 3; ++d) {
                EXPECT_GE(x.positionGrid[d], double(x.cube[d]) - 1e-9);
                EXPECT_LE(x.positionGrid[d], double(x.cube[d] + 1) + 1e-9);
            }
        }
    }
    for (const IsoVertex& x : vd) {
        if (!x.fallback) {
            for (int d = 0; d < 3; ++d) {
                EXPECT_GE(x.positionGrid[d], double(x.cube[d]) - 1.0 - 1e-9);
                EXPECT_LE(x.positionGrid[d], double(x.cube[d] + 2) + 1e-9);
            }
        }
    }
}

TEST(Features, EdgesCarryTheirDirectionAndBricksMatchTheWhole) {
    Field f = make("planeedge", 40);
    const GridGeometry& g = f.synth.scalar.geometry();
    FeatureCounts c1, c2;
    const auto whole = computeIsoVertices(f.synth.scalar, f.gradients, f.reliable, g.cubeBox(),
                                          f.synth.isovalue, FeatureParams{}, c1);
    int edges = 0;
    const Vec3d axis = [] {
        Vec3d a = defaultSynthSpec("planeedge").axis;
        const double l = std::sqrt(dot(a, a));
        return Vec3d{a[0] / l, a[1] / l, a[2] / l};
    }();
    for (const IsoVertex& v : whole) {
        if (v.type != VertexType::Edge) continue;
        ++edges;
        const Vec3d d{v.direction[0], v.direction[1], v.direction[2]};
        EXPECT_NEAR(std::fabs(dot(d, axis)), 1.0, 1e-4);  // the edge line runs along the axis
    }
    EXPECT_GT(edges, 20);
    // A sub-box of cubes gives exactly the whole run's vertices for those cubes.
    const Box part{{5, 7, 9}, {30, 25, 33}};
    const auto sub = computeIsoVertices(f.synth.scalar, f.gradients, f.reliable, part,
                                        f.synth.isovalue, FeatureParams{}, c2);
    std::size_t k = 0;
    for (const IsoVertex& v : whole) {
        if (!part.contains(v.cube)) continue;
        ASSERT_LT(k, sub.size());
        EXPECT_EQ(sub[k].cube, v.cube);
        EXPECT_EQ(sub[k].positionMm, v.positionMm);
        EXPECT_EQ(sub[k].type, v.type);
        ++k;
    }
    EXPECT_EQ(k, sub.size());
}

// A run that writes no vertices.ply keeps only the sharp vertices and settles most smooth
// cubes without the eigensolve: the sharp vertices and every count must not change.
TEST(Features, WithoutSmoothVerticesTheSharpOnesAndTheCountsAreTheSame) {
    for (const char* name : {"flange", "planeedge", "corner"}) {
        Field f = make(name, 48);
        const GridGeometry& g = f.synth.scalar.geometry();
        FeatureCounts all, sharpOnly;
        const auto full = computeIsoVertices(f.synth.scalar, f.gradients, f.reliable, g.cubeBox(),
                                             f.synth.isovalue, FeatureParams{}, all);
        FeatureParams params;
        params.smoothVertices = false;
        const auto sharp = computeIsoVertices(f.synth.scalar, f.gradients, f.reliable, g.cubeBox(),
                                              f.synth.isovalue, params, sharpOnly);
        std::vector<IsoVertex> expected;
        for (const IsoVertex& v : full)
            if (v.type != VertexType::Smooth) expected.push_back(v);
        ASSERT_EQ(sharp.size(), expected.size()) << name;
        EXPECT_GT(expected.size(), 0u) << name;
        for (std::size_t i = 0; i < sharp.size(); ++i) {
            EXPECT_EQ(sharp[i].cube, expected[i].cube) << name;
            EXPECT_EQ(sharp[i].positionMm, expected[i].positionMm) << name;
            EXPECT_EQ(sharp[i].type, expected[i].type) << name;
        }
        EXPECT_EQ(sharpOnly.activeCubes, all.activeCubes) << name;
        EXPECT_EQ(sharpOnly.smooth, all.smooth) << name;
        EXPECT_EQ(sharpOnly.edge, all.edge) << name;
        EXPECT_EQ(sharpOnly.corner, all.corner) << name;
        EXPECT_EQ(sharpOnly.fallbackFar, all.fallbackFar) << name;
        EXPECT_EQ(sharpOnly.fallbackNoGradient, all.fallbackNoGradient) << name;
    }
}

// Active cubes are found from the below-isovalue bits a 64-cube word at a time. For rows of
// cubes crossing the surface, boxes of one row that start and end at each active cube (and
// one off it), on word edges and at the grid's faces must find exactly the cubes with a
// bipolar edge (isActiveCube), in memory order.
TEST(Features, ActiveCubesAreFoundWordByWordForAnyBox) {
    Field f = make("flange", 140);
    const GridGeometry& g = f.synth.scalar.geometry();
    MarkBits bits(g);
    markBitsInto(f.gradients.flags, f.reliable, g.vertexBox(), bits);
    const Index nx = g.cubeBox().hi.x;
    int rowsTried = 0, boxesWithCubes = 0;
    for (Index z = 20; z < g.cubeBox().hi.z && rowsTried < 4; z += 23)
        for (Index y = 20; y < g.cubeBox().hi.y && rowsTried < 4; y += 17) {
            std::vector<Index> active;
            for (Index x = 0; x < nx; ++x)
                if (isActiveCube(f.gradients, {x, y, z})) active.push_back(x);
            if (active.size() < 4) continue;
            ++rowsTried;
            std::vector<Index> edges{0, 1, 62, 63, 64, 65, 127, 128, 129, nx - 1, nx};
            for (const Index x : active)
                for (const Index e : {x - 1, x, x + 1, x + 2})
                    if (e >= 0 && e <= nx) edges.push_back(e);
            for (const Index lo : edges)
                for (const Index hi : edges) {
                    if (hi <= lo) continue;
                    const Box box{{lo, y, z}, {hi, y + 1, z + 1}};
                    FeatureCounts counts;
                    const auto v = computeIsoVertices(f.synth.scalar, bits, box, f.synth.isovalue,
                                                      FeatureParams{}, counts);
                    std::vector<Index> expected;
                    for (const Index x : active)
                        if (x >= lo && x < hi) expected.push_back(x);
                    ASSERT_EQ(v.size(), expected.size()) << y << " " << z << " " << lo << ".." << hi;
                    for (std::size_t i = 0; i < v.size(); ++i) EXPECT_EQ(v[i].cube.x, expected[i]);
                    boxesWithCubes += expected.empty() ? 0 : 1;
                }
        }
    EXPECT_EQ(rowsTried, 4);
    EXPECT_GT(boxesWithCubes, 100);
}

// A cube's corner x + 1 lies in the next word for x = 63 mod 64: a wall of the isosurface
// between vertex columns 63 | 64 (and 127 | 128) makes those cubes active through that corner
// alone.
TEST(Features, ActiveCubesSeeTheCornerInTheNextWord) {
    for (const double wall : {63.5, 127.5, 64.5}) {
        const GridGeometry g{{200, 6, 5}, {1, 1, 1}, {0, 0, 0}};
        Volume v(g, ScalarType::Float32);
        forEach(g.vertexBox(), [&](const Index3& p) { v.setValueAt(p, double(p.x) - wall); });
        const GradientField grads = computeGradients(v, g.vertexBox(), 0.0, 1e-3);
        const BoxArray<std::uint8_t> none(g.vertexBox(), 0);
        FeatureCounts counts;
        const auto vertices =
            computeIsoVertices(v, grads, none, g.cubeBox(), 0.0, FeatureParams{}, counts);
        const Index wallCube = static_cast<Index>(wall);  // the cube between the two columns
        const Index cubesPerColumn = (g.dims.y - 1) * (g.dims.z - 1);
        ASSERT_EQ(counts.activeCubes, cubesPerColumn) << wall;
        for (const IsoVertex& iv : vertices) EXPECT_EQ(iv.cube.x, wallCube) << wall;
    }
}
