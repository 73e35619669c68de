// Tests of pipeline.hpp: the whole method on the paper's synthetic fields, checked against
// their true sharp features (synth.hpp knows them exactly).
#include "sharpct/pipeline.hpp"

#include "sharpct/job.hpp"
#include "sharpct/phantom.hpp"
#include "sharpct/score.hpp"
#include "sharpct/stats.hpp"
#include "sharpct/synth.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>

using namespace sharpct;

namespace {

Parameters defaultParameters(const SynthField& f) {
    Parameters p;
    p.isovalue = f.isovalue;
    p.minGradient = 1e-3;
    return p;
}

/// The defaults as a job sets them for a volume: the smoothing chosen from its sample planes.
Parameters jobDefaults(const SynthField& f) {
    Parameters p = defaultParameters(f);
    p.smoothSigmaVoxels = chooseSmoothing(samplePlanes(f.scalar, f.isovalue));
    return p;
}

Parameters paperParameters(const SynthField& f) {
    Parameters p = Parameters::paper();
    p.isovalue = f.isovalue;
    p.minGradient = 1e-3;
    return p;
}

/// The CT defaults' sparsification: kept sharp points at least 1.25 smallest spacings apart.
void expectFeaturesApart(const std::vector<IsoVertex>& features, double minDistanceMm) {
    for (std::size_t i = 0; i < features.size(); ++i)
        for (std::size_t j = i + 1; j < features.size(); ++j) {
            const Vec3d& a = features[i].positionMm;
            const Vec3d& b = features[j].positionMm;
            const double d = std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                                       (a[2] - b[2]) * (a[2] - b[2]));
            EXPECT_GE(d, minDistanceMm - 1e-9) << "features " << i << " and " << j;
        }
}

double dist(const Vec3d& a, const Vec3d& b) {
    return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                     (a[2] - b[2]) * (a[2] - b[2]));
}

void expectNoNeighbouringFeatures(const std::vector<IsoVertex>& features) {
    for (std::size_t i = 0; i < features.size(); ++i)
        for (std::size_t j = i + 1; j < features.size(); ++j) {
            const Index3 a = containingCube(features[i]), b = containingCube(features[j]);
            EXPECT_FALSE(std::abs(a.x - b.x) <= 1 && std::abs(a.y - b.y) <= 1 &&
                         std::abs(a.z - b.z) <= 1)
                << "features " << i << " and " << j << " are in neighbouring cubes";
        }
}

/// Largest distance (mm) from a point on a true edge to the nearest kept sharp feature.
double largestGapAlongTrueEdges(const SynthSpec& spec, const std::vector<IsoVertex>& features,
                                double stepMm) {
    double worst = 0.0;
    for (const Vec3d& p : edgeSamplePointsMm(spec, stepMm)) {
        double nearest = 1e300;
        for (const IsoVertex& v : features) nearest = std::min(nearest, dist(p, v.positionMm));
        worst = std::max(worst, nearest);
    }
    return worst;
}

}  // namespace

TEST(Pipeline, TiltedCubeWithTheDefaultsHasEightExactCornersAndEdgesOnTheTrueEdges) {
    // Table 1 row "Cube": 100^3, spacing 1, faces orthogonal/parallel to (1,1,1). A distance
    // field: linear across its isosurface, so a run's default is no smoothing (job.hpp,
    // chooseSmoothing), and the reliable planes are the faces' exactly.
    const SynthSpec spec = defaultSynthSpec("cube");
    const SynthField field = synthesize(spec);
    const SharpFeatures truth = sharpFeatures(spec);
    const Parameters p = jobDefaults(field);
    EXPECT_EQ(p.smoothSigmaVoxels, (Vec3d{0.0, 0.0, 0.0}));
    const RunResult r = runInCore(field.scalar, p);
    int corners = 0;
    double worstCorner = 0.0, worstEdge = 0.0;
    for (const IsoVertex& v : r.features) {
        if (v.type == VertexType::Corner) {
            ++corners;
            worstCorner = std::max(worstCorner, truth.distanceToCornerMm(v.positionMm));
        } else {
            worstEdge = std::max(worstEdge, truth.distanceToEdgeMm(v.positionMm));
        }
    }
    std::printf("tilted cube, defaults: %d corners, worst %.2g voxel; worst edge point %.2g voxel\n",
                corners, worstCorner, worstEdge);
    EXPECT_EQ(corners, 8);
    EXPECT_LT(worstCorner, 0.01);
    EXPECT_LT(worstEdge, 0.05);
    const double apart = Parameters().sparsify.minDistanceVoxels;
    expectFeaturesApart(r.features, apart);
    // Kept points lie within `apart` of each other's neighbours along an edge (sparsify.hpp),
    // and a fraction of a voxel off it: every point of the edges has one within 1.75 voxels
    // (1.50 measured, the same at apart 1.25 and 0.75: the vertices found, not the
    // sparsification, leave the largest gap).
    EXPECT_LT(largestGapAlongTrueEdges(spec, r.features, 0.25), 1.75);
    EXPECT_EQ(r.counts.fallbackNoGradient, 0);
}

TEST(Pipeline, TiltedCubeWithThePaperHasExactlyEightAccurateCornersAndEdgesOnTheTrueEdges) {
    const SynthSpec spec = defaultSynthSpec("cube");
    const SynthField field = synthesize(spec);
    const SharpFeatures truth = sharpFeatures(spec);
    const RunResult r = runInCore(field.scalar, paperParameters(field));

    int corners = 0;
    for (const IsoVertex& v : r.features) {
        if (v.type == VertexType::Corner) {
            ++corners;
            // The field is piecewise linear, so reliable gradients are exact and the three
            // planes meet at the true corner up to float storage of the gradients: 0.05 voxel.
            EXPECT_LT(truth.distanceToCornerMm(v.positionMm), 0.05);
        } else {
            // Two exact planes give the exact edge line; the point nearest q lies on it.
            EXPECT_LT(truth.distanceToEdgeMm(v.positionMm), 0.1);
        }
    }
    EXPECT_EQ(corners, 8);
    expectNoNeighbouringFeatures(r.features);
    // Every true edge is covered: no point of it is farther than 3 cube widths from a kept
    // feature (sparsification deletes within the 27 cubes around a kept one).
    EXPECT_LT(largestGapAlongTrueEdges(spec, r.features, 0.5), 3.0);
    EXPECT_EQ(r.counts.fallbackNoGradient, 0);
}

TEST(Pipeline, AnisotropicTwoCubeAndFlangeFindEveryTrueEdgeWithThePaper) {
    // Table 1 rows TwoCube and Flange: 150^3, spacing (0.2, 0.2, 0.4), axis (1.732, 0.577, 0).
    for (const char* name : {"twocube", "flange"}) {
        const SynthSpec spec = defaultSynthSpec(name);
        const SynthField field = synthesize(spec);
        const SharpFeatures truth = sharpFeatures(spec);
        const RunResult r = runInCore(field.scalar, paperParameters(field));
        ASSERT_GT(r.features.size(), 100u) << name;
        // Cube diagonal: sqrt(0.2^2 + 0.2^2 + 0.4^2) = 0.49 mm.
        const double cubeDiagonalMm = std::sqrt(0.2 * 0.2 + 0.2 * 0.2 + 0.4 * 0.4);
        // Kept features lie on the true edges. Straight edges (twocube) are met almost exactly;
        // the flange's circular edges (radii 13-57 voxels) are fitted with planes gathered over
        // the 9x9x9-cube region, whose normals turn along the circle, so the two-plane line is
        // off the curve by up to about a cube diagonal. Measured here (median / 90% / max):
        // flange 0.07 / 0.27 / 1.3 cube diagonals. Bounds: 85% within 0.3 diagonal, all within
        // 1.5 diagonals.
        int onEdge = 0;
        for (const IsoVertex& v : r.features) {
            const double d = truth.distanceToEdgeMm(v.positionMm);
            onEdge += d < 0.3 * cubeDiagonalMm ? 1 : 0;
            EXPECT_LT(d, 1.5 * cubeDiagonalMm) << name;
        }
        EXPECT_GT(onEdge, 0.85 * r.features.size()) << name;
        // Coverage: every true edge has a kept feature within 3 cube diagonals of each of its
        // points (kept features are 1-2 cubes apart by construction of the sparsification).
        const double gap = largestGapAlongTrueEdges(spec, r.features, 0.1);
        std::printf("%s: %zu features, %d on a true edge, largest gap %.3f mm\n", name,
                    r.features.size(), onEdge, gap);
        EXPECT_LT(gap, 3.0 * cubeDiagonalMm) << name;
        expectNoNeighbouringFeatures(r.features);
    }
}

TEST(Pipeline, AnisotropicTwoCubeWithTheDefaultsKeepsEveryCornerSaddlesIncluded) {
    // The demo volume: z twice as coarse. Its 6 saddle corners have a third face only a few
    // z samples wide; the curvature test's reach (two x steps, one z step: the same 0.4 mm)
    // leaves its normals reliable. All 20 corners are kept, each within 0.05 voxel.
    const SynthSpec spec = defaultSynthSpec("twocube");
    const SynthField field = synthesize(spec);
    const SharpFeatures truth = sharpFeatures(spec);
    const RunResult r = runInCore(field.scalar, jobDefaults(field));
    ASSERT_EQ(truth.cornersMm.size(), 20u);
    int found = 0, corners = 0;
    for (const Vec3d& c : truth.cornersMm) {
        bool hit = false;
        for (const IsoVertex& v : r.features)
            hit = hit || (v.type == VertexType::Corner && dist(v.positionMm, c) < 0.05 * 0.2);
        found += hit ? 1 : 0;
    }
    double worstEdge = 0.0;
    for (const IsoVertex& v : r.features) {
        corners += v.type == VertexType::Corner ? 1 : 0;
        if (v.type == VertexType::Edge) worstEdge = std::max(worstEdge, truth.distanceToEdgeMm(v.positionMm));
    }
    std::printf("twocube, defaults: %d of 20 corners found, %d corner points, worst edge point %.2g mm\n",
                found, corners, worstEdge);
    EXPECT_EQ(found, 20);
    EXPECT_EQ(corners, 20);
    EXPECT_LT(worstEdge, 0.05 * 0.2);
}

TEST(Pipeline, ResultsDoNotDependOnTheThreadCount) {
    SynthSpec spec = defaultSynthSpec("flange");
    spec.dims = {70, 64, 60};
    const SynthField field = synthesize(spec);
    Parameters p = defaultParameters(field);
    p.threads = 1;
    const RunResult a = runInCore(field.scalar, p);
    p.threads = 2;
    const RunResult b = runInCore(field.scalar, p);
    ASSERT_EQ(a.vertices.size(), b.vertices.size());
    ASSERT_EQ(a.features.size(), b.features.size());
    for (std::size_t i = 0; i < a.vertices.size(); ++i) {
        EXPECT_EQ(std::memcmp(a.vertices[i].positionMm.data(), b.vertices[i].positionMm.data(),
                              sizeof(Vec3d)),
                  0);
        EXPECT_EQ(a.vertices[i].type, b.vertices[i].type);
    }
    EXPECT_EQ(std::memcmp(a.reliable.data(), b.reliable.data(), a.reliable.size()), 0);
}

TEST(Pipeline, UInt16CtLikeVolumeGivesTheSameFeaturesAsFloat) {
    // The uint16 field is an affine map of the float one (rounded): the same edges and
    // corners must come out, in the same cubes up to the rounding's effect on a few.
    SynthSpec spec = defaultSynthSpec("cube");
    spec.dims = {60, 60, 60};
    const SynthField f = synthesize(spec);
    spec.type = ScalarType::UInt16;
    const SynthField u = synthesize(spec);
    Parameters pf = defaultParameters(f), pu = defaultParameters(u);
    pu.minGradient = 1.0;
    const RunResult rf = runInCore(f.scalar, pf), ru = runInCore(u.scalar, pu);
    auto cornerCount = [](const RunResult& r) {
        return std::count_if(r.features.begin(), r.features.end(),
                             [](const IsoVertex& v) { return v.type == VertexType::Corner; });
    };
    EXPECT_EQ(cornerCount(rf), 8);
    EXPECT_EQ(cornerCount(ru), 8);
    const SharpFeatures truth = sharpFeatures(spec);
    for (const IsoVertex& v : ru.features) {
        if (v.type == VertexType::Corner) {
            EXPECT_LT(truth.distanceToCornerMm(v.positionMm), 0.05);
        }
    }
}

namespace {

/// A run's policy on an in-memory volume: ISO-50, the default minimum gradient and smoothing
/// from the sample planes.
RunResult runLikeTheTool(const Volume& v, const Parameters& base) {
    Parameters p = base;
    p.isovalue = computeStats(v).iso50;
    const SampledPlanes s = samplePlanes(v, p.isovalue);
    p.minGradient = defaultMinGradient(s.minValue, s.maxValue, v.geometry());
    if (base.smoothSigmaVoxels != Vec3d{0.0, 0.0, 0.0}) p.smoothSigmaVoxels = chooseSmoothing(s);
    return runInCore(v, p);
}

}  // namespace

TEST(Pipeline, CtPhantomsMeetTheTargetsWithTheDefaultsAndDefeatThePaper) {
    // Two of bench/ct_suite.py's cases (160^3): parts off every grid axis, blurred and noisy;
    // one with cupping and rings.
    struct Case {
        const char* part;
        Vec3d axis;
        double angle, psf, noise, cupping, rings;
    };
    for (const Case& c : {Case{"block", {1, 2, 3}, 37.0, 0.8, 0.015, 0.0, 0.0},
                          Case{"bracket", {-1, 2, 1}, 65.0, 0.9, 0.02, 0.15, 0.01}}) {
        PhantomSpec spec;
        spec.part = c.part;
        spec.rotationAxis = c.axis;
        spec.rotationDeg = c.angle;
        spec.offsetVoxels = {0.3, 0.2, 0.1};
        spec.psfSigmaVoxels = {c.psf, c.psf, c.psf};
        spec.noise = c.noise;
        spec.cupping = c.cupping;
        spec.rings = c.rings;
        const Volume v = makePhantom(spec);
        const PhantomTruth truth = phantomTruth(spec);
        const FeatureScore ct = scoreFeatures(truth, runLikeTheTool(v, Parameters()).features);
        std::printf("%s defaults: edge P %.3f R %.3f, corner P %.3f R %.3f, fillet %ld\n", c.part,
                    ct.edgePrecision, ct.edgeRecall, ct.cornerPrecision, ct.cornerRecall,
                    static_cast<long>(ct.filletFeatures));
        EXPECT_GE(ct.edgePrecision, 0.95) << c.part;
        EXPECT_GE(ct.edgeRecall, 0.95) << c.part;
        EXPECT_GE(ct.cornerRecall, 0.90) << c.part;
        EXPECT_EQ(ct.filletFeatures, 0) << c.part;
        // The paper's algorithm, exactly: noise and blur leave it almost nothing reliable.
        const FeatureScore paper = scoreFeatures(truth, runLikeTheTool(v, Parameters::paper()).features);
        std::printf("%s paper: edge P %.3f R %.3f, corner R %.3f\n", c.part, paper.edgePrecision,
                    paper.edgeRecall, paper.cornerRecall);
        EXPECT_LT(paper.edgeRecall, 0.5) << c.part;
    }
}
