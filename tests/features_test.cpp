// Tests of features.hpp: per-cube vertices, classification and the documented fallbacks.
#include "sharpct/features.hpp"
#include "sharpct/pipeline.hpp"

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

namespace {

/// An analytic field on a grid of spacing 1 mm, with its gradients and every vertex
/// reliable, for the feature stage alone.
struct Analytic {
    GridGeometry geom;
    Volume volume;
    GradientField gradients;
    BoxArray<std::uint8_t> reliable;
    template <class F>
    Analytic(Index n, F&& f) : geom{{n, n, n}, {1, 1, 1}, {0, 0, 0}}, volume(geom, ScalarType::Float32) {
        forEach(geom.vertexBox(), [&](const Index3& p) { volume.setValueAt(p, f(Vec3d{double(p.x), double(p.y), double(p.z)})); });
        gradients = computeGradients(volume, geom.vertexBox(), 0.5, 1e-6);
        reliable = BoxArray<std::uint8_t>(geom.vertexBox(), 1);
    }
    std::vector<IsoVertex> vertices(const FeatureParams& p, FeatureCounts& counts) const {
        return computeIsoVertices(volume, gradients, reliable, geom.cubeBox(), 0.5, p, counts);
    }
};

double gauss(double u) { return 0.5 * std::erfc(-u / std::sqrt(2.0)); }

}  // namespace

TEST(Features, CrossingAnchorsPutPlanesOnABlurredStep) {
    // A tilted planar step blurred by sigma 1.2 voxels: its half level is the plane n.x = c.
    // First-order planes g.(x - p) + s = 0.5 from vertices up to a voxel off it miss it by a
    // few tenths of a voxel, inside and outside vertices the opposite ways (their solves
    // average out to about 0.02, measured); planes through the bipolar edges' crossings miss
    // it by the linear interpolation's error alone (0.002).
    const Vec3d n = [] {
        const Vec3d v{0.62, 0.51, 0.6};
        const double l = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        return Vec3d{v[0] / l, v[1] / l, v[2] / l};
    }();
    const double c = 0.5 * (n[0] + n[1] + n[2]) * 23.0 + 0.31;
    auto signedDistance = [&](const Vec3d& x) { return n[0] * x[0] + n[1] * x[1] + n[2] * x[2] - c; };
    const Analytic f(24, [&](const Vec3d& x) { return gauss(signedDistance(x) / 1.2); });
    auto worst = [&](bool crossing) {
        FeatureParams p;
        p.crossingAnchors = crossing;
        FeatureCounts counts;
        double w = 0.0;
        for (const IsoVertex& v : f.vertices(p, counts))
            if (v.cube.x > 5 && v.cube.x < 18 && v.cube.y > 5 && v.cube.y < 18 && v.cube.z > 5 && v.cube.z < 18)
                w = std::max(w, std::fabs(signedDistance(v.positionGrid)));
        return w;
    };
    const double firstOrder = worst(false), crossing = worst(true);
    std::printf("blurred step: vertices off the plane by %.3f (first order) and %.3f (crossings) voxel\n",
                firstOrder, crossing);
    EXPECT_LT(crossing, 0.25 * firstOrder);
    EXPECT_LT(crossing, 0.005);
}

/// A test that tells a curved surface from an edge: without it (`off`) more than
/// `cylinderEdges` of the cylinder's cubes pass for edges; with it (`on`) none does, and the
/// wedge keeps every edge it had.
void expectDropsTheCylinderOnly(const Analytic& cyl, const Analytic& wedge, const FeatureParams& off,
                                const FeatureParams& on, Index cylinderEdges) {
    FeatureCounts c0, c1, w0, w1;
    cyl.vertices(off, c0);
    wedge.vertices(off, w0);
    cyl.vertices(on, c1);
    wedge.vertices(on, w1);
    EXPECT_GT(c0.edge, cylinderEdges);
    EXPECT_EQ(c1.edge + c1.corner, 0);
    EXPECT_GT(w0.edge, 20);
    EXPECT_EQ(w1.edge, w0.edge);
}

TEST(Features, TheGapTestTellsACurvedSurfaceFromAnEdge) {
    // A cylinder of radius 7 (every vertex reliable, so its planes turn continuously around
    // it) and a 90-degree wedge (two planes). At a low eigen threshold the cylinder's cubes
    // pass for edges; the gap test keeps the wedge's edges and drops the cylinder's.
    const Vec3d axis{0.8, 0.36, 0.48};
    const Analytic cyl(28, [&](const Vec3d& x) {
        const Vec3d d{x[0] - 13.6, x[1] - 14.2, x[2] - 13.9};
        const double t = d[0] * axis[0] + d[1] * axis[1] + d[2] * axis[2];
        return 0.5 + (7.0 - std::sqrt(std::max(0.0, d[0] * d[0] + d[1] * d[1] + d[2] * d[2] - t * t)));
    });
    const Analytic wedge(28, [&](const Vec3d& x) {
        return 0.5 - std::max(0.8 * (x[0] - 13.3) + 0.6 * (x[1] - 14.1), -0.6 * (x[0] - 13.3) + 0.8 * (x[1] - 14.1));
    });
    FeatureParams off;
    off.eigenThreshold = 0.02;
    FeatureParams on = off;
    on.edgeGapDeg = 15.0;
    expectDropsTheCylinderOnly(cyl, wedge, off, on, 50);  // without the test the continuum passes
}

TEST(Features, TheTurnTestTellsASplitCylinderFromAnEdge) {
    // A cylinder of radius 8 whose vertices within 25 degrees of one side are unreliable (as
    // where its curvature sits at the reliability bound): its normals leave a gap of about
    // 50 degrees, wider than either side's spread, so the gap test alone takes the band's
    // cubes for edges. Its normals turn with their position at the same rate across the gap
    // as within each side; a 135-degree wedge with an unreliable band of the same width
    // around its crease keeps constant normals on each side and keeps its edges.
    const Vec3d c{13.6, 14.2, 13.9};
    auto around = [&](const Vec3d& x) { return std::atan2(x[1] - c[1], x[0] - c[0]); };
    Analytic cyl(28, [&](const Vec3d& x) { return 0.5 + 8.0 - std::hypot(x[0] - c[0], x[1] - c[1]); });
    Analytic wedge(28, [&](const Vec3d& x) {
        const double a = std::cos(M_PI / 8), b = std::sin(M_PI / 8);  // normals 45 degrees apart
        return 0.5 - std::max(a * (x[0] - c[0]) + b * (x[1] - c[1]), a * (x[0] - c[0]) - b * (x[1] - c[1]));
    });
    forEach(cyl.geom.vertexBox(), [&](const Index3& p) {
        const Vec3d x{double(p.x), double(p.y), double(p.z)};
        if (std::fabs(around(x)) < 25.0 * M_PI / 180.0) cyl.reliable(p) = 0;
        if (std::fabs(x[1] - c[1]) < 3.5) wedge.reliable(p) = 0;
    });
    FeatureParams on = Parameters().features;  // the CT defaults: selection, weights, gap
    on.edgeTurnRatio = 1.25;
    FeatureParams off = on;
    off.edgeTurnRatio = 0.0;
    expectDropsTheCylinderOnly(cyl, wedge, off, on, 20);  // the gap alone: the band passes
}

TEST(Features, TheCornerThresholdTurnsWeakCornersIntoEdges) {
    Field f = make("corner", 32);
    const Box cubes = f.synth.scalar.geometry().cubeBox();
    FeatureParams p;
    FeatureCounts a, b;
    computeIsoVertices(f.synth.scalar, f.gradients, f.reliable, cubes, f.synth.isovalue, p, a);
    p.cornerThreshold = 0.99;  // no third value is that large: every corner becomes an edge
    computeIsoVertices(f.synth.scalar, f.gradients, f.reliable, cubes, f.synth.isovalue, p, b);
    ASSERT_GT(a.corner, 0);
    EXPECT_EQ(b.corner, 0);
    EXPECT_EQ(b.edge, a.edge + a.corner);
}
