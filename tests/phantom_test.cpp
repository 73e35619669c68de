// Tests of phantom.hpp: the CT phantoms' samples (exact partial volume, PSF, noise) and their
// ground truth (edges, corners, fillets), checked against what the CSG parts are by design.
#include "sharpct/phantom.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <map>
#include <numeric>

using namespace sharpct;

namespace {

double norm(const Vec3d& a) { return std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]); }
Vec3d sub(const Vec3d& a, const Vec3d& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }

double edgeLength(const TruthEdge& e) {
    double len = 0.0;
    for (std::size_t i = 0; i + 1 < e.pointsMm.size(); ++i) len += norm(sub(e.pointsMm[i + 1], e.pointsMm[i]));
    if (e.closed) len += norm(sub(e.pointsMm.front(), e.pointsMm.back()));
    return len;
}

PhantomSpec cleanBox() {
    PhantomSpec s;
    s.part = "box";
    s.dims = {48, 44, 40};
    s.spacingMm = {0.1, 0.1, 0.1};
    s.rotationAxis = {1, 2, 3};
    s.rotationDeg = 37.0;
    s.offsetVoxels = {0.3, -0.2, 0.45};
    s.psfSigmaVoxels = {0.0, 0.0, 0.0};
    s.noise = 0.0;
    s.type = ScalarType::Float32;
    return s;
}

}  // namespace

TEST(PhantomTruth, BoxHasTwelveRightAngledEdgesMeetingAtEightCorners) {
    const PhantomSpec spec = cleanBox();
    const PhantomTruth t = phantomTruth(spec);
    ASSERT_EQ(t.edges.size(), 12u);
    ASSERT_EQ(t.corners.size(), 8u);
    std::map<long, int> lengths;  // edge length in micrometres -> count
    for (const TruthEdge& e : t.edges) {
        EXPECT_TRUE(e.convex);
        EXPECT_FALSE(e.closed);
        EXPECT_NEAR(e.dihedralDeg, 90.0, 1e-9);
        ++lengths[std::lround(edgeLength(e) * 1000.0)];
        // Both ends are corners, within the bisection's precision.
        for (const Vec3d& end : {e.pointsMm.front(), e.pointsMm.back()}) {
            double nearest = 1e9;
            for (const TruthCorner& c : t.corners) nearest = std::min(nearest, norm(sub(c.positionMm, end)));
            EXPECT_LT(nearest, 1e-6);
        }
        // Densely sampled: a tenth of the smallest spacing at most.
        for (std::size_t i = 0; i + 1 < e.pointsMm.size(); ++i)
            EXPECT_LE(norm(sub(e.pointsMm[i + 1], e.pointsMm[i])), 0.1 / 8 + 1e-12);
    }
    // Three lengths in the box's proportions 1 : 0.7 : 0.5, four edges each.
    ASSERT_EQ(lengths.size(), 3u);
    std::vector<double> l;
    for (const auto& [um, n] : lengths) {
        EXPECT_EQ(n, 4);
        l.push_back(static_cast<double>(um));
    }
    EXPECT_NEAR(l[0] / l[2], 0.5, 1e-3);
    EXPECT_NEAR(l[1] / l[2], 0.7, 1e-3);
    for (const TruthCorner& c : t.corners) {
        EXPECT_EQ(c.convexEdges, 3);
        EXPECT_EQ(c.concaveEdges, 0);
    }
}

TEST(PhantomTruth, BlockHasEveryMachinedFeature) {
    PhantomSpec spec;  // the default: the block, 160^3
    spec.rotationAxis = {2, -1, 1};
    spec.rotationDeg = 50.0;
    const PhantomTruth t = phantomTruth(spec);
    // Counted from the design (phantom.cpp): 20 corners of the box, step, chamfer and pocket;
    // 38 edges, of which the chamfer's two are 135 degrees, the hole's rims and the boss's top
    // are closed convex circles and its foot a closed concave one.
    EXPECT_EQ(t.corners.size(), 20u);
    ASSERT_EQ(t.edges.size(), 38u);
    std::map<std::string, int> kinds;
    for (const TruthEdge& e : t.edges) {
        const std::string kind = std::string(e.convex ? "convex" : "concave") + (e.closed ? "-closed" : "") +
                                 (std::fabs(e.dihedralDeg - 135.0) < 1e-6 ? "-135" : "");
        ++kinds[kind];
        EXPECT_TRUE(std::fabs(e.dihedralDeg - 90.0) < 1e-6 || std::fabs(e.dihedralDeg - 135.0) < 1e-6)
            << e.dihedralDeg;
    }
    EXPECT_EQ(kinds["convex-135"], 2);
    EXPECT_EQ(kinds["convex-closed"], 3);
    EXPECT_EQ(kinds["concave-closed"], 1);
    EXPECT_EQ(kinds["concave"], 9);
    EXPECT_EQ(kinds["convex"], 23);
    // The fillet is smooth: no edge runs along it, only its two end arcs touch it.
    ASSERT_EQ(t.fillets.size(), 1u);
    const TruthFillet& f = t.fillets[0];
    const Vec3d axis = sub(f.axisToMm, f.axisFromMm);
    const double len = norm(axis);
    for (const TruthEdge& e : t.edges)
        for (const Vec3d& p : e.pointsMm) {
            const Vec3d d = sub(p, f.axisFromMm);
            const double along = (d[0] * axis[0] + d[1] * axis[1] + d[2] * axis[2]) / len;
            if (along < 0.05 || along > len - 0.05) continue;  // the end arcs
            const double radial = std::sqrt(std::max(0.0, norm(d) * norm(d) - along * along));
            EXPECT_GT(std::fabs(radial - f.radiusMm), 0.05) << "an edge runs along the fillet";
        }
}

TEST(PhantomTruth, BracketHasItsConcaveFilletAndSlot) {
    PhantomSpec spec;
    spec.part = "bracket";
    const PhantomTruth t = phantomTruth(spec);
    EXPECT_EQ(t.corners.size(), 20u);
    EXPECT_EQ(t.fillets.size(), 1u);
    int concave = 0, closed = 0, chamfer = 0;
    for (const TruthEdge& e : t.edges) {
        concave += !e.convex;
        closed += e.closed;
        chamfer += std::fabs(e.dihedralDeg - 135.0) < 1e-6;
    }
    EXPECT_EQ(concave, 2);  // the slot's inner edges
    EXPECT_EQ(closed, 6);   // three through-holes, two rims each
    EXPECT_EQ(chamfer, 2);
}

TEST(Phantom, PartialVolumeIsExactForTheBox) {
    // Without blur the samples are each voxel's share inside the part, closed form where one
    // face crosses the voxel: their sum is the box's volume, known from its edges.
    const PhantomSpec spec = cleanBox();
    const Volume v = makePhantom(spec);
    const float* s = v.data<float>();
    double sum = 0.0;
    for (Index i = 0; i < spec.dims.volume(); ++i) {
        ASSERT_GE(s[i], 0.0f);
        ASSERT_LE(s[i], 1.0f);
        sum += s[i];
    }
    const PhantomTruth t = phantomTruth(spec);
    std::vector<double> l;
    for (const TruthEdge& e : t.edges) l.push_back(edgeLength(e));
    std::sort(l.begin(), l.end());
    const double volumeMm3 = l[0] * l[4] * l[8];
    // Voxels cut by an edge are integrated on an eighth-voxel grid: far below 1e-4.
    EXPECT_NEAR(sum * 1e-3, volumeMm3, 1e-4 * volumeMm3);
}

TEST(Phantom, BlurredFaceIsTheBoxFractionUnderTheSampledGaussian) {
    // An unrotated box, PSF 1 voxel along x only, no noise: along x through a face each sample is the
    // voxels' partial volumes (clamp(j + 1/2 - face, 0, 1), face in grid units) under the
    // normalised Gaussian taps exp(-k^2 / 2) for |k| <= 4; half the contrast at the face.
    PhantomSpec spec = cleanBox();
    spec.rotationDeg = 0.0;
    spec.offsetVoxels = {0.3, 0.0, 0.0};
    spec.psfSigmaVoxels = {1.0, 0.0, 0.0};
    const Volume v = makePhantom(spec);
    const PhantomTruth t = phantomTruth(spec);
    double faceX = 1e9;  // the face at the smallest x, in grid units
    for (const TruthCorner& c : t.corners) faceX = std::min(faceX, c.positionMm[0] / 0.1);
    std::vector<double> w;
    for (int k = -4; k <= 4; ++k) w.push_back(std::exp(-0.5 * k * k));
    const double wsum = std::accumulate(w.begin(), w.end(), 0.0);
    const Index y = spec.dims.y / 2, z = spec.dims.z / 2;
    for (Index x = 2; x < spec.dims.x / 2; ++x) {
        double expected = 0.0;
        for (int k = -4; k <= 4; ++k)
            expected += w[static_cast<std::size_t>(k + 4)] / wsum *
                        std::clamp(static_cast<double>(x + k) + 0.5 - faceX, 0.0, 1.0);
        EXPECT_NEAR(v.valueAt({x, y, z}), expected, 1e-5) << x;
    }
}

TEST(Phantom, NoiseHasTheAskedDeviationWhiteOrCorrelated) {
    for (double correlation : {0.0, 0.8}) {
        PhantomSpec spec = cleanBox();
        spec.type = ScalarType::UInt16;
        spec.noise = 0.02;
        spec.noiseCorrelationVoxels = correlation;
        const Volume v = makePhantom(spec);
        // Air in the grid's eight corner blocks, clear of the grid's faces (where the blur of
        // correlated noise repeats edge samples): mean 10000, deviation 0.02 * 30000 = 600.
        double sum = 0.0, sum2 = 0.0;
        Index n = 0;
        for (int corner = 0; corner < 8; ++corner)
            for (Index z = 4; z < 10; ++z)
                for (Index y = 4; y < 10; ++y)
                    for (Index x = 4; x < 10; ++x) {
                        const Index3 p{corner & 1 ? spec.dims.x - 1 - x : x, corner & 2 ? spec.dims.y - 1 - y : y,
                                       corner & 4 ? spec.dims.z - 1 - z : z};
                        const double s = v.valueAt(p);
                        sum += s;
                        sum2 += s * s;
                        ++n;
                    }
        const double mean = sum / static_cast<double>(n);
        const double sd = std::sqrt(sum2 / static_cast<double>(n) - mean * mean);
        EXPECT_NEAR(mean, 10000.0, 30.0) << correlation;
        EXPECT_NEAR(sd, 600.0, correlation > 0 ? 60.0 : 30.0) << correlation;
    }
}

TEST(Phantom, SamplesDependOnlyOnTheSpec) {
    PhantomSpec spec = cleanBox();
    spec.type = ScalarType::UInt16;
    spec.noise = 0.015;
    spec.psfSigmaVoxels = {0.8, 0.8, 1.2};
    spec.cupping = 0.1;
    spec.rings = 0.02;
    const Volume a = makePhantom(spec), b = makePhantom(spec);
    ASSERT_EQ(a.byteCount(), b.byteCount());
    EXPECT_EQ(std::memcmp(a.bytes(), b.bytes(), a.byteCount()), 0);
    spec.seed = 2;
    const Volume c = makePhantom(spec);
    EXPECT_NE(std::memcmp(a.bytes(), c.bytes(), a.byteCount()), 0);
}

TEST(Phantom, CuppingDarkensTheMaterialTowardsTheScanAxis) {
    PhantomSpec spec = cleanBox();
    spec.dims = {64, 64, 64};
    spec.rotationDeg = 0.0;
    spec.offsetVoxels = {0.0, 0.0, 0.0};
    spec.cupping = 0.2;
    const Volume v = makePhantom(spec);
    // The material reads 1 - 0.2 (1 - rho^2 / R^2) at rho from the scan axis (the grid's z axis
    // through its centre), R the part's bounding radius: the box's half-diagonal.
    const PhantomTruth t = phantomTruth(spec);
    const double mid = 0.5 * 63 * 0.1;
    const double r = norm(sub(t.corners[0].positionMm, {mid, mid, mid}));
    for (Index dx : {0, 4, 8}) {
        const double rho = (32 + dx) * 0.1 - mid;
        EXPECT_NEAR(v.valueAt({32 + dx, 31, 31}), 1.0 - 0.2 * (1.0 - (rho * rho + 0.05 * 0.05) / (r * r)), 1e-5);
    }
}

TEST(Phantom, TruthRoundTripsThroughJson) {
    const PhantomTruth t = phantomTruth(cleanBox());
    const PhantomTruth u = truthFromJson(truthToJson(t), "mem");
    ASSERT_EQ(u.edges.size(), t.edges.size());
    ASSERT_EQ(u.corners.size(), t.corners.size());
    EXPECT_EQ(u.geometry.dims, t.geometry.dims);
    EXPECT_EQ(u.geometry.spacingMm, t.geometry.spacingMm);
    for (std::size_t i = 0; i < t.edges.size(); ++i) {
        EXPECT_EQ(u.edges[i].pointsMm, t.edges[i].pointsMm);
        EXPECT_EQ(u.edges[i].dihedralDeg, t.edges[i].dihedralDeg);
    }
    EXPECT_EQ(u.spec["part"], "box");
}

TEST(Phantom, BadTruthAndBadSpecsAreRefusedByName) {
    try {
        truthFromJson(nlohmann::json{{"format", "other"}}, "x.json");
        FAIL();
    } catch (const FormatError& e) {
        EXPECT_NE(std::string(e.what()).find("x.json"), std::string::npos);
    }
    nlohmann::json j = truthToJson(phantomTruth(cleanBox()));
    j["edges"][0].erase("points");
    EXPECT_THROW(truthFromJson(j, "y.json"), FormatError);
    PhantomSpec s = cleanBox();
    s.part = "teapot";
    EXPECT_THROW(validatePhantomSpec(s), ValueError);
    s = cleanBox();
    s.noise = -0.1;
    EXPECT_THROW(validatePhantomSpec(s), ValueError);
    s = cleanBox();
    s.psfSigmaVoxels = {2.0, 2.0, 2.0};
    EXPECT_THROW(validatePhantomSpec(s), ValueError);
    s = cleanBox();
    s.dims = {24, 24, 24};  // the 10-voxel margin leaves no room
    EXPECT_THROW(validatePhantomSpec(s), ValueError);
    s = cleanBox();
    s.rotationAxis = {0, 0, 0};
    EXPECT_THROW(validatePhantomSpec(s), ValueError);
}
