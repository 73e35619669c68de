// Tests for synth.hpp: analytic gradients, placement, noise, uint16 mapping and the true
// sharp features of the Table 1 fields (Section 7.1) and the two test fields.
#include "sharpct/synth.hpp"

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <random>
#include <string>
#include <vector>

namespace sharpct {
namespace {

using V3 = Eigen::Vector3d;

constexpr double kPi = 3.14159265358979323846;

const std::vector<std::string> kTable1{"cube", "annulus", "twocube", "flange", "cone", "cannon"};

V3 toEigen(const Vec3d& p) { return {p[0], p[1], p[2]}; }
Vec3d fromEigen(const V3& p) { return {p.x(), p.y(), p.z()}; }

// Own uniform mapping: std::uniform_real_distribution differs between standard libraries.
class Uniform {
  public:
    explicit Uniform(std::uint64_t seed) : mEngine(seed) {}
    double operator()(double lo, double hi) {
        return lo + (hi - lo) * static_cast<double>(mEngine() >> 11) * 0x1.0p-53;
    }

  private:
    std::mt19937_64 mEngine;
};

V3 extentMm(const SynthSpec& s) {
    return {static_cast<double>(s.dims.x - 1) * s.spacingMm[0],
            static_cast<double>(s.dims.y - 1) * s.spacingMm[1],
            static_cast<double>(s.dims.z - 1) * s.spacingMm[2]};
}

SynthSpec smallSpec(const std::string& name, Index n = 48) {
    SynthSpec s = defaultSynthSpec(name);
    s.dims = {n, n, n};
    return s;
}

// Distinct unit gradient directions on a small sphere around p: 2 at a point of a sharp edge,
// at least 3 at a corner, 1 on a smooth part. Zero gradients (ties) are skipped.
std::vector<V3> gradientClusters(const SynthFunction& fn, const V3& p, double radiusMm,
                                 double clusterDeg = 1.0) {
    std::vector<V3> reps;
    const int n = 400;
    const double golden = kPi * (3.0 - std::sqrt(5.0));
    for (int i = 0; i < n; ++i) {
        const double z = 1.0 - 2.0 * (i + 0.5) / n;
        const double rr = std::sqrt(1.0 - z * z);
        const V3 d(rr * std::cos(golden * i), rr * std::sin(golden * i), z);
        const V3 g = toEigen(fn.gradient(fromEigen(p + radiusMm * d)));
        if (g.norm() == 0.0) continue;
        const V3 u = g.normalized();
        bool found = false;
        for (const V3& r : reps)
            if (std::acos(std::clamp(r.dot(u), -1.0, 1.0)) < clusterDeg * kPi / 180.0) found = true;
        if (!found) reps.push_back(u);
    }
    return reps;
}

double angleDeg(const V3& a, const V3& b) {
    return std::acos(std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0)) * 180.0 / kPi;
}

TEST(Synth, UnknownNameThrowsValueErrorListingNames) {
    try {
        defaultSynthSpec("sphere");
        FAIL() << "expected ValueError";
    } catch (const ValueError& e) {
        const std::string msg = e.what();
        EXPECT_NE(msg.find("'sphere'"), std::string::npos) << msg;
        for (const std::string& n : synthNames()) EXPECT_NE(msg.find(n), std::string::npos) << n;
    }
    SynthSpec s = defaultSynthSpec("cube");
    s.name = "Cube";
    EXPECT_THROW(synthesize(s), ValueError);
    EXPECT_THROW(sharpFeatures(s), ValueError);
}

TEST(Synth, DefaultsAreTable1) {
    const auto names = synthNames();
    ASSERT_EQ(names.size(), 8u);
    EXPECT_EQ(names.front(), "cube");
    struct Row {
        const char* name;
        Index size;
        Vec3d spacing, axis;
    };
    const Row rows[] = {{"cube", 100, {1, 1, 1}, {1, 1, 1}},
                        {"annulus", 100, {1, 1, 1}, {1, 0, 0}},
                        {"twocube", 150, {0.2, 0.2, 0.4}, {1.732, 0.577, 0}},
                        {"flange", 150, {0.2, 0.2, 0.4}, {1.732, 0.577, 0}},
                        {"cone", 100, {1, 1, 1}, {-1, 1, 1}},
                        {"cannon", 100, {1, 1, 1}, {-1, 1, 1}}};
    for (const Row& r : rows) {
        const SynthSpec s = defaultSynthSpec(r.name);
        EXPECT_EQ(s.name, r.name);
        EXPECT_EQ(s.dims, (Index3{r.size, r.size, r.size})) << r.name;
        EXPECT_EQ(s.spacingMm, r.spacing) << r.name;
        EXPECT_EQ(s.axis, r.axis) << r.name;
        EXPECT_EQ(s.noise, 0.0);
        EXPECT_EQ(s.type, ScalarType::Float32);
    }
}

TEST(Synth, RejectsBadSpecsWithClearMessages) {
    auto expectError = [](SynthSpec s, const std::string& part) {
        try {
            validateSynthSpec(s);
            ADD_FAILURE() << "expected ValueError mentioning " << part;
        } catch (const ValueError& e) {
            EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
        }
    };
    SynthSpec s = defaultSynthSpec("cube");
    s.dims.z = 10;
    expectError(s, "dims");
    s = defaultSynthSpec("cube");
    s.spacingMm[1] = 0.0;
    expectError(s, "spacing");
    s = defaultSynthSpec("cube");
    s.axis = {0, 0, 0};
    expectError(s, "axis");
    s = defaultSynthSpec("cube");
    s.noise = -1;
    expectError(s, "noise");
    s = defaultSynthSpec("cube");
    s.type = ScalarType::Int16;
    expectError(s, "int16");
    s = defaultSynthSpec("planeedge");
    s.edgeAngleDeg = 180;
    expectError(s, "angle");
    EXPECT_THROW(edgeSamplePointsMm(defaultSynthSpec("cube"), 0.0), ValueError);
    EXPECT_THROW(synthesizeSlab(defaultSynthSpec("cube"), 5, 200, nullptr, nullptr), ValueError);
}

// Central differences of value() with step h = 1e-5 mm against gradient(). Error budget:
// truncation h^2/6 |f'''| <= 1e-10 / r^2 for curvature radius r (skipped near r -> 0 by the
// stencil check below) and rounding eps*|value|/h <= 2e-16 * 4e4 / 1e-5 ~ 1e-6 absolute on a
// uint16 gradient of ~1500 per mm, i.e. < 1e-9 relative. 1e-6 relative leaves a wide margin.
// Points whose stencil straddles a crease (a neighbour's gradient differs) are skipped.
TEST(Synth, AnalyticGradientMatchesFiniteDifferences) {
    const double h = 1e-5;
    for (const std::string& name : synthNames()) {
        for (ScalarType type : {ScalarType::Float32, ScalarType::UInt16}) {
            SynthSpec spec = defaultSynthSpec(name);
            spec.type = type;
            const SynthFunction fn(spec);
            const V3 ext = extentMm(spec);
            double maxSpacing = 0;
            for (double s : spec.spacingMm) maxSpacing = std::max(maxSpacing, s);
            const double rampMm = kSynthUInt16RampVoxels * maxSpacing;
            const double slope = type == ScalarType::UInt16 ? kSynthUInt16Contrast / rampMm : 1;
            Uniform rnd(7);
            int considered = 0, compared = 0;
            while (considered < 2000) {
                const V3 p(rnd(0, ext.x()), rnd(0, ext.y()), rnd(0, ext.z()));
                // uint16 is flat (zero gradient) beyond the ramp: only test inside it.
                if (type == ScalarType::UInt16 && std::abs(fn.fieldMm(fromEigen(p))) > 0.9 * rampMm)
                    continue;
                ++considered;
                const V3 g = toEigen(fn.gradient(fromEigen(p)));
                if (g.norm() == 0.0) continue;
                EXPECT_NEAR(g.norm(), slope, 1e-9 * slope) << name << " " << p.transpose();
                V3 fd;
                bool straddles = false;
                for (int k = 0; k < 3; ++k) {
                    const V3 e = h * V3::Unit(k);
                    const V3 gp = toEigen(fn.gradient(fromEigen(p + e)));
                    const V3 gm = toEigen(fn.gradient(fromEigen(p - e)));
                    if ((gp - g).norm() > 1e-4 * slope || (gm - g).norm() > 1e-4 * slope)
                        straddles = true;
                    fd[k] = (fn.value(fromEigen(p + e)) - fn.value(fromEigen(p - e))) / (2 * h);
                }
                if (straddles) continue;
                ++compared;
                EXPECT_LE((fd - g).norm(), 1e-6 * slope)
                    << name << " " << scalarTypeName(type) << " at " << p.transpose();
            }
            EXPECT_GE(compared, considered * 9 / 10) << name << " " << scalarTypeName(type);
        }
    }
}

// Every Table 1 default: no inside sample within 6 voxels of a grid face (so every bipolar
// edge keeps >= 6 voxels from the border), a non-empty isosurface, and no sample exactly on it.
TEST(Synth, Table1IsosurfacesAreInsideTheGridWithMargin) {
    const Index margin = 6;
    for (const std::string& name : kTable1) {
        const SynthSpec spec = defaultSynthSpec(name);
        const Index nx = spec.dims.x, ny = spec.dims.y, nz = spec.dims.z;
        std::vector<float> v(static_cast<std::size_t>(nx * ny * nz));
        synthesizeSlab(spec, 0, nz, v.data(), nullptr);
        auto at = [&](Index x, Index y, Index z) {
            return v[static_cast<std::size_t>(x + nx * (y + ny * z))];
        };
        Index inside = 0, bipolar = 0, insideNearBorder = 0, onIso = 0;
        for (Index z = 0; z < nz; ++z)
            for (Index y = 0; y < ny; ++y)
                for (Index x = 0; x < nx; ++x) {
                    const float f = at(x, y, z);
                    const bool in = f < 0.0f;
                    onIso += std::abs(f) < 1e-9f;
                    inside += in;
                    const Index border = std::min({x, y, z, nx - 1 - x, ny - 1 - y, nz - 1 - z});
                    if (in && border <= margin) ++insideNearBorder;
                    if (x + 1 < nx && in != (at(x + 1, y, z) < 0.0f)) ++bipolar;
                }
        EXPECT_EQ(insideNearBorder, 0) << name;
        // No grid vertex exactly on the isosurface (degenerate for marching-cubes codes).
        EXPECT_EQ(onIso, 0) << name;
        EXPECT_GT(inside, 1000) << name;
        EXPECT_GT(bipolar, 1000) << name;
    }
}

TEST(Synth, NoiseIsBoundedAndDeterministic) {
    for (ScalarType type : {ScalarType::Float32, ScalarType::UInt16}) {
        SynthSpec spec = smallSpec("cube", 32);
        spec.type = type;
        spec.noise = type == ScalarType::UInt16 ? 100.0 : 0.1;
        spec.seed = 42;
        const SynthField a = synthesize(spec);
        const SynthField b = synthesize(spec);
        ASSERT_EQ(a.scalar.byteCount(), b.scalar.byteCount());
        EXPECT_EQ(std::memcmp(a.scalar.bytes(), b.scalar.bytes(), a.scalar.byteCount()), 0);
        spec.seed = 43;
        const SynthField c = synthesize(spec);
        EXPECT_NE(std::memcmp(a.scalar.bytes(), c.scalar.bytes(), a.scalar.byteCount()), 0);

        spec.seed = 42;
        const SynthFunction fn(spec);
        // float: noise plus float rounding of |f| < 40 mm; uint16: noise plus rounding to 1.
        const double bound = type == ScalarType::UInt16 ? spec.noise + 0.5 : spec.noise + 1e-5;
        double maxDev = 0;
        forEach(a.scalar.geometry().vertexBox(), [&](const Index3& p) {
            const Vec3d w = a.scalar.geometry().worldFromGrid(
                {static_cast<double>(p.x), static_cast<double>(p.y), static_cast<double>(p.z)});
            maxDev = std::max(maxDev, std::abs(a.scalar.valueAt(p) - fn.value(w)));
        });
        EXPECT_LE(maxDev, bound) << scalarTypeName(type);
        EXPECT_GT(maxDev, 0.9 * spec.noise) << scalarTypeName(type);
        EXPECT_EQ(a.scalar.keyValues.at("noise"), type == ScalarType::UInt16 ? "100" : "0.1");
        EXPECT_EQ(a.scalar.keyValues.at("seed"), "42");
    }
}

TEST(Synth, SlabsAreIndependentOfTheCut) {
    for (const char* name : {"flange", "cannon"}) {
        SynthSpec spec = smallSpec(name, 40);
        spec.type = ScalarType::UInt16;
        spec.noise = 50;
        const std::size_t slice = static_cast<std::size_t>(spec.dims.x * spec.dims.y);
        const SynthField whole = synthesize(spec);
        std::vector<std::uint16_t> v(slice * 40);
        std::vector<float> g(slice * 40 * 3);
        synthesizeSlab(spec, 0, 17, v.data(), g.data());
        synthesizeSlab(spec, 17, 23, v.data() + 17 * slice, g.data() + 17 * slice * 3);
        synthesizeSlab(spec, 23, 40, v.data() + 23 * slice, g.data() + 23 * slice * 3);
        EXPECT_EQ(std::memcmp(v.data(), whole.scalar.bytes(), whole.scalar.byteCount()), 0);
        EXPECT_EQ(std::memcmp(g.data(), whole.gradient.bytes(), whole.gradient.byteCount()), 0);
    }
}

TEST(Synth, UInt16MapsTheFloatFieldAndItsIsovalue) {
    SynthSpec spec = smallSpec("annulus", 40);
    const SynthField f = synthesize(spec);
    spec.type = ScalarType::UInt16;
    const SynthField u = synthesize(spec);
    EXPECT_EQ(f.isovalue, 0.0);
    EXPECT_EQ(*f.scalar.isovalueHint, 0.0);
    EXPECT_EQ(u.isovalue, kSynthUInt16Isovalue);
    EXPECT_EQ(*u.scalar.isovalueHint, kSynthUInt16Isovalue);
    EXPECT_EQ(u.scalar.scalarType(), ScalarType::UInt16);
    EXPECT_EQ(u.scalar.keyValues.at("synth"), "annulus");
    EXPECT_EQ(u.scalar.keyValues.at("axis"), "1 0 0");

    const double rampMm = kSynthUInt16RampVoxels * 1.0;
    const double slope = kSynthUInt16Contrast / rampMm;
    // The isovalue maps back to the float isovalue 0.
    EXPECT_EQ((kSynthUInt16Isovalue - u.isovalue) / slope, f.isovalue);
    Index near = 0;
    forEach(f.scalar.geometry().vertexBox(), [&](const Index3& p) {
        const double d = f.scalar.valueAt(p), s = u.scalar.valueAt(p);
        // Exact mapping up to rounding to integers (and float rounding of d).
        EXPECT_NEAR(s, kSynthUInt16Isovalue - slope * std::clamp(d, -rampMm, rampMm), 0.51);
        // Inside (float below 0) is bright (uint16 above 25000), away from rounding ties.
        if (std::abs(d) > 1.0 / slope) {
            const bool insideFloat = d<f.isovalue, insideU16 = s> u.isovalue;
            EXPECT_EQ(insideFloat, insideU16);
        }
        if (std::abs(d) < rampMm - 1e-3) {
            ++near;
            for (int c = 0; c < 3; ++c)
                EXPECT_NEAR(u.gradient.valueAt(p, c), -slope * f.gradient.valueAt(p, c), 1e-3);
        } else if (std::abs(d) > rampMm + 1e-3) {
            for (int c = 0; c < 3; ++c) EXPECT_EQ(u.gradient.valueAt(p, c), 0.0);
        }
    });
    EXPECT_GT(near, 1000);
    EXPECT_EQ(f.scalar.valueAt({0, 0, 0}) > 0, true);
    EXPECT_EQ(u.scalar.valueAt({0, 0, 0}), kSynthUInt16Isovalue - kSynthUInt16Contrast);
}

TEST(Synth, FullCubeVolumeMatchesTheAnalyticField) {
    const SynthSpec spec = defaultSynthSpec("cube");
    const SynthField f = synthesize(spec);
    const SynthFunction fn(spec);
    EXPECT_EQ(f.scalar.dims(), (Index3{100, 100, 100}));
    EXPECT_EQ(f.gradient.components(), 3);
    EXPECT_EQ(f.gradient.scalarType(), ScalarType::Float32);
    EXPECT_EQ(f.scalar.keyValues.at("synth"), "cube");
    Uniform rnd(3);
    Index zeros = 0;
    for (int i = 0; i < 5000; ++i) {
        const Index3 p{static_cast<Index>(rnd(0, 100)), static_cast<Index>(rnd(0, 100)),
                       static_cast<Index>(rnd(0, 100))};
        const Vec3d w = {static_cast<double>(p.x), static_cast<double>(p.y),
                         static_cast<double>(p.z)};
        EXPECT_NEAR(f.scalar.valueAt(p), fn.value(w), 1e-5);
        const Vec3d g = fn.gradient(w);
        zeros += g == Vec3d{0, 0, 0};
        for (int c = 0; c < 3; ++c) EXPECT_NEAR(f.gradient.valueAt(p, c), g[c], 1e-7);
    }
    // The medial planes of the L-infinity distance are measure zero: almost no voxel on them.
    EXPECT_LT(zeros, 50);
}

TEST(Synth, CubeCornersLieOnTheIsosurfaceAtEdgeLength) {
    const SynthSpec spec = defaultSynthSpec("cube");
    const SharpFeatures sf = sharpFeatures(spec);
    ASSERT_EQ(sf.cornersMm.size(), 8u);
    // Edge length 2 * 0.55 S, S = 99/2 - 8 (file comment).
    const double edge = 2.0 * 0.55 * (49.5 - kSynthMarginVoxels);
    for (ScalarType type : {ScalarType::Float32, ScalarType::UInt16}) {
        SynthSpec s = spec;
        s.type = type;
        const SynthFunction fn(s);
        for (const Vec3d& c : sf.cornersMm) EXPECT_NEAR(fn.value(c), fn.isovalue(), 1e-9);
    }
    const V3 w = toEigen(spec.axis).normalized();
    int parallelToAxis = 0;
    for (std::size_t i = 0; i < 8; ++i) {
        int atEdge = 0, atFace = 0, atBody = 0;
        for (std::size_t j = 0; j < 8; ++j) {
            if (i == j) continue;
            const V3 d = toEigen(sf.cornersMm[j]) - toEigen(sf.cornersMm[i]);
            const double len = d.norm();
            atEdge += std::abs(len - edge) < 1e-9;
            atFace += std::abs(len - edge * std::sqrt(2.0)) < 1e-9;
            atBody += std::abs(len - edge * std::sqrt(3.0)) < 1e-9;
            if (std::abs(len - edge) < 1e-9 && std::abs(std::abs(d.dot(w)) - len) < 1e-9)
                ++parallelToAxis;
        }
        EXPECT_EQ(atEdge, 3);
        EXPECT_EQ(atFace, 3);
        EXPECT_EQ(atBody, 1);
        EXPECT_NEAR(sf.distanceToEdgeMm(sf.cornersMm[i]), 0.0, 1e-9);
        EXPECT_NEAR(sf.distanceToCornerMm(sf.cornersMm[i]), 0.0, 1e-12);
    }
    // Faces orthogonal or parallel to the axis: 4 edges (8 ordered pairs) run along it.
    EXPECT_EQ(parallelToAxis, 8);
    // The centre of a face is half an edge from the nearest edges.
    const V3 centre = extentMm(spec) / 2.0;
    EXPECT_NEAR(sf.distanceToEdgeMm(fromEigen(centre + w * edge / 2.0)), edge / 2.0, 1e-9);
}

// Every listed edge point lies on the isosurface and is a genuine crease (exactly two
// distinct gradient directions around it); every listed corner lies on it with at least three.
TEST(Synth, FeaturesAreCreasesOnTheIsosurface) {
    for (const std::string& name : synthNames()) {
        const SynthSpec spec = smallSpec(name, 64);
        const SynthFunction fn(spec);
        const SharpFeatures sf = sharpFeatures(spec);
        const std::vector<Vec3d> pts = edgeSamplePointsMm(spec, 1.0);
        ASSERT_FALSE(pts.empty()) << name;
        for (const Vec3d& c : sf.cornersMm) {
            EXPECT_NEAR(fn.fieldMm(c), 0.0, 1e-9) << name;
            EXPECT_GE(gradientClusters(fn, toEigen(c), 1e-4).size(), 3u) << name;
        }
        int checked = 0;
        for (const Vec3d& p : pts) {
            EXPECT_NEAR(fn.fieldMm(p), 0.0, 1e-9) << name;
            EXPECT_NEAR(sf.distanceToEdgeMm(p), 0.0, 1e-9) << name;
            if (sf.distanceToCornerMm(p) < 1e-2) continue;
            ++checked;
            EXPECT_EQ(gradientClusters(fn, toEigen(p), 1e-4).size(), 2u)
                << name << " at " << toEigen(p).transpose();
        }
        EXPECT_GT(checked, 20) << name;
    }
}

TEST(Synth, FeatureCounts) {
    auto corners = [](const std::string& n) {
        return sharpFeatures(smallSpec(n)).cornersMm.size();
    };
    EXPECT_EQ(corners("cube"), 8u);
    EXPECT_EQ(corners("twocube"), 20u);  // 14 convex + 6 saddle
    EXPECT_EQ(corners("corner"), 1u);
    for (const char* n : {"annulus", "flange", "cone", "cannon", "planeedge"}) {
        EXPECT_EQ(corners(n), 0u) << n;
        EXPECT_TRUE(std::isinf(sharpFeatures(smallSpec(n)).distanceToCornerMm({1, 2, 3})));
    }
    // Circle lengths: samples per circle >= 2 pi r / step, so the count grows with 1/step.
    const auto coarse = edgeSamplePointsMm(defaultSynthSpec("flange"), 0.4).size();
    const auto fine = edgeSamplePointsMm(defaultSynthSpec("flange"), 0.1).size();
    EXPECT_GT(fine, 3 * coarse);
    // Coverage: every sample has a neighbour sample within the step.
    const auto pts = edgeSamplePointsMm(defaultSynthSpec("twocube"), 0.25);
    for (std::size_t i = 0; i < pts.size(); ++i) {
        double nearest = 1e300;
        for (std::size_t j = 0; j < pts.size(); ++j)
            if (j != i) nearest = std::min(nearest, (toEigen(pts[i]) - toEigen(pts[j])).norm());
        EXPECT_LE(nearest, 0.25 + 1e-9);
    }
}

// Dihedral angle from the two gradient directions across the edge: 180 - angle(n1, n2).
double dihedralDeg(const SynthFunction& fn, const Vec3d& p) {
    const auto c = gradientClusters(fn, toEigen(p), 1e-4);
    EXPECT_EQ(c.size(), 2u);
    return c.size() == 2 ? 180.0 - angleDeg(c[0], c[1]) : 0.0;
}

TEST(Synth, ConeIs60DegreesCannonIs120) {
    for (const auto& [name, expected] :
         std::vector<std::pair<std::string, double>>{{"cone", 60.0}, {"cannon", 120.0}}) {
        const SynthSpec spec = defaultSynthSpec(name);
        const SynthFunction fn(spec);
        const auto pts = edgeSamplePointsMm(spec, 5.0);
        ASSERT_GT(pts.size(), 4u);
        for (const Vec3d& p : pts) EXPECT_NEAR(dihedralDeg(fn, p), expected, 0.01) << name;

        // Convex: the material lies on the side both outward gradients point away from.
        const V3 p = toEigen(pts[0]);
        const auto c = gradientClusters(fn, p, 1e-4);
        ASSERT_EQ(c.size(), 2u);
        EXPECT_LT(fn.fieldMm(fromEigen(p - 1e-3 * (c[0] + c[1]))), 0.0);
    }
}

TEST(Synth, ConeTipIsSmooth) {
    const SynthSpec spec = defaultSynthSpec("cone");
    const SynthFunction fn(spec);
    const double s = 49.5 - kSynthMarginVoxels;
    // Apex at -S/2 on the axis, tip sphere of radius 0.1 S behind it.
    const V3 w = toEigen(spec.axis).normalized();
    const V3 tip = extentMm(spec) / 2.0 - (0.5 + 0.1) * s * w;
    EXPECT_NEAR(fn.fieldMm(fromEigen(tip)), 0.0, 1e-9);
    EXPECT_EQ(gradientClusters(fn, tip, 1e-2).size(), 1u);
    EXPECT_GT(sharpFeatures(spec).distanceToEdgeMm(fromEigen(tip)), 10.0);
}

TEST(Synth, PlaneEdgeAngleOption) {
    for (double angle : {90.0, 60.0, 135.0}) {
        SynthSpec spec = defaultSynthSpec("planeedge");
        spec.edgeAngleDeg = angle;
        const SynthFunction fn(spec);
        const V3 centre = extentMm(spec) / 2.0;
        EXPECT_NEAR(fn.fieldMm(fromEigen(centre)), 0.0, 1e-12);
        EXPECT_NEAR(sharpFeatures(spec).distanceToEdgeMm(fromEigen(centre)), 0.0, 1e-12);
        const V3 w = toEigen(spec.axis).normalized();
        EXPECT_NEAR(fn.fieldMm(fromEigen(centre + 10.0 * w)), 0.0, 1e-9);  // edge along axis
        EXPECT_NEAR(dihedralDeg(fn, fromEigen(centre + 7.0 * w)), angle, 1e-6);
        // The edge line is clipped to the grid box and spans it through the centre.
        const auto pts = edgeSamplePointsMm(spec, 0.5);
        for (const Vec3d& p : pts)
            for (int d = 0; d < 3; ++d) {
                EXPECT_GE(p[d], -1e-9);
                EXPECT_LE(p[d], 63.0 + 1e-9);
            }
    }
}

TEST(Synth, CornerHasThreeOrthogonalEdges) {
    const SynthSpec spec = defaultSynthSpec("corner");
    const SynthFunction fn(spec);
    const SharpFeatures sf = sharpFeatures(spec);
    ASSERT_EQ(sf.cornersMm.size(), 1u);
    const V3 c = toEigen(sf.cornersMm[0]);
    EXPECT_NEAR((c - extentMm(spec) / 2.0).norm(), 0.0, 1e-12);
    const auto normals = gradientClusters(fn, c, 1e-4);
    ASSERT_EQ(normals.size(), 3u);
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(angleDeg(normals[i], normals[(i + 1) % 3]), 90, 1e-6);
    // The tip points along +axis: the material is on the -axis side.
    const V3 w = toEigen(spec.axis).normalized();
    EXPECT_LT(fn.fieldMm(fromEigen(c - w)), 0.0);
    EXPECT_GT(fn.fieldMm(fromEigen(c + w)), 0.0);
}

}  // namespace
}  // namespace sharpct
