// Tests of vertex.hpp: the Appendix B solve and its classification.
#include "sharpct/vertex.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

using namespace sharpct;

namespace {

// A sample of the plane {x : n.(x - c) = 0} seen as the level set sigma of the linear field
// f(x) = sigma + k n.(x - c), sampled at p (so s = f(p), g = k n).
PlaneSample sampleOfPlane(const Vec3d& n, const Vec3d& c, const Vec3d& p, double k,
                          double sigma) {
    double dist = 0;
    for (int d = 0; d < 3; ++d) dist += n[d] * (p[d] - c[d]);
    return {p, {k * n[0], k * n[1], k * n[2]}, sigma + k * dist};
}

double dot(const Vec3d& a, const Vec3d& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

Vec3d unit(Vec3d v) {
    const double l = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    return {v[0] / l, v[1] / l, v[2] / l};
}

}  // namespace

TEST(Vertex, RecoversTheCornerOfThreePlanes) {
    const double sigma = 7.5;
    const Vec3d corner{0.31, -0.12, 0.27};
    const Vec3d n1 = unit({1, 0.2, -0.1}), n2 = unit({-0.3, 1, 0.25}), n3 = unit({0.1, -0.2, 1});
    // Several samples per plane at different points and gradient magnitudes.
    std::vector<PlaneSample> s;
    s.push_back(sampleOfPlane(n1, corner, {1.0, 0.5, 0.3}, 2.0, sigma));
    s.push_back(sampleOfPlane(n1, corner, {1.2, -0.5, -0.3}, 0.5, sigma));
    s.push_back(sampleOfPlane(n2, corner, {0.2, 1.3, 0.1}, 3.0, sigma));
    s.push_back(sampleOfPlane(n2, corner, {-0.4, 0.9, 0.6}, 1.0, sigma));
    s.push_back(sampleOfPlane(n3, corner, {0.1, 0.2, 1.4}, 1.5, sigma));
    const VertexSolve r = solveVertex(s.data(), s.size(), sigma, {0, 0, 0}, 0.1);
    EXPECT_EQ(r.largeValues, 3);
    for (int d = 0; d < 3; ++d) EXPECT_NEAR(r.x[d], corner[d], 1e-6);
    EXPECT_GE(r.singularValues[0], r.singularValues[1]);
    EXPECT_GE(r.singularValues[1], r.singularValues[2]);
}

TEST(Vertex, TwoPlanesGiveThePointOfTheirLineNearestQ) {
    const double sigma = -2.0;
    const Vec3d c{0.1, 0.2, -0.3};
    const Vec3d n1 = unit({1, 0, 0.3}), n2 = unit({0, 1, -0.2});
    std::vector<PlaneSample> s{sampleOfPlane(n1, c, {1, 0, 0}, 1.0, sigma),
                               sampleOfPlane(n1, c, {1, 1, 1}, 2.0, sigma),
                               sampleOfPlane(n2, c, {0, 1, 0}, 4.0, sigma)};
    const Vec3d q{0.4, -0.25, 0.35};
    const VertexSolve r = solveVertex(s.data(), s.size(), sigma, q, 0.1);
    EXPECT_EQ(r.largeValues, 2);
    // Expected: line point = c + t e, e = n1 x n2, nearest q: t = e.(q - c) / e.e.
    const Vec3d e{n1[1] * n2[2] - n1[2] * n2[1], n1[2] * n2[0] - n1[0] * n2[2],
                  n1[0] * n2[1] - n1[1] * n2[0]};
    double t = 0, ee = 0;
    for (int d = 0; d < 3; ++d) {
        t += e[d] * (q[d] - c[d]);
        ee += e[d] * e[d];
    }
    t /= ee;
    for (int d = 0; d < 3; ++d) EXPECT_NEAR(r.x[d], c[d] + t * e[d], 1e-6);
    // The reported edge direction is the line's (up to sign, fixed: largest component > 0).
    const Vec3d eu = unit(e);
    const double cosine = std::fabs(r.edgeDirection[0] * eu[0] + r.edgeDirection[1] * eu[1] +
                                    r.edgeDirection[2] * eu[2]);
    EXPECT_NEAR(cosine, 1.0, 1e-9);
}

TEST(Vertex, OnePlaneGivesTheNearestPointOnIt) {
    const Vec3d n = unit({0.2, 0.3, 1.0}), c{0, 0, 0.5};
    std::vector<PlaneSample> s{sampleOfPlane(n, c, {0, 0, 0}, 1.0, 1.0),
                               sampleOfPlane(n, c, {1, 0, 0}, 1.0, 1.0)};
    const Vec3d q{0.1, 0.1, 0.1};
    const VertexSolve r = solveVertex(s.data(), s.size(), 1.0, q, 0.1);
    EXPECT_EQ(r.largeValues, 1);
    double dist = 0;
    for (int d = 0; d < 3; ++d) dist += n[d] * (q[d] - c[d]);
    for (int d = 0; d < 3; ++d) EXPECT_NEAR(r.x[d], q[d] - dist * n[d], 1e-9);
}

TEST(Vertex, NearlyParallelPlanesCountAsOneUnderTheThreshold) {
    // Two planes 3 degrees apart: sigma_2 / sigma_1 = tan^2-ish small (< 0.1), so smooth.
    const double a = 3.0 * M_PI / 180.0;
    const Vec3d n1{0, 0, 1}, n2{std::sin(a), 0, std::cos(a)};
    std::vector<PlaneSample> s{sampleOfPlane(n1, {0, 0, 0}, {0, 0, 1}, 1, 0),
                               sampleOfPlane(n2, {0, 0, 0}, {1, 0, 1}, 1, 0)};
    EXPECT_EQ(solveVertex(s.data(), s.size(), 0.0, {0, 0, 0}, 0.1).largeValues, 1);
    EXPECT_EQ(solveVertex(s.data(), s.size(), 0.0, {0, 0, 0}, 1e-4).largeValues, 2);
}

TEST(Vertex, NoSamplesReturnsQ) {
    const VertexSolve r = solveVertex(nullptr, 0, 0.0, {0.25, 0.5, 0.75}, 0.1);
    EXPECT_EQ(r.largeValues, 0);
    EXPECT_EQ(r.x, (Vec3d{0.25, 0.5, 0.75}));
}

// The shortcut may only settle a solve the full solve classifies smooth with x within reach of
// q. Random bundles of planes from almost parallel to a real edge, at random offsets and
// magnitudes: every settled one is checked against solveVertex, and both outcomes occur.
TEST(Vertex, TheSmoothShortcutSettlesOnlyWhatTheSolveWouldCallSmoothAndNear) {
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(-1.0, 1.0), mag(0.2, 5.0);
    const Vec3d reach{0.2, 0.2, 0.4};
    int settled = 0, solved = 0;
    for (int trial = 0; trial < 20000; ++trial) {
        const double spread = std::pow(10.0, -3.0 + 3.0 * (u(rng) + 1.0) / 2.0);  // 1e-3 .. 1
        const Vec3d axis = unit({u(rng), u(rng), u(rng)});
        const double offsetScale = std::pow(10.0, -2.0 + 2.0 * (u(rng) + 1.0) / 2.0);  // .01 .. 1
        const double eps = trial % 3 == 0 ? 0.02 : 0.1;
        std::vector<PlaneSample> s;
        const int n = 1 + static_cast<int>(trial % 24);
        for (int i = 0; i < n; ++i) {
            const Vec3d nrm = unit(
                {axis[0] + spread * u(rng), axis[1] + spread * u(rng), axis[2] + spread * u(rng)});
            const Vec3d c{offsetScale * u(rng), offsetScale * u(rng), offsetScale * u(rng)};
            const Vec3d p{0.3 * u(rng), 0.3 * u(rng), 0.6 * u(rng)};
            s.push_back(sampleOfPlane(nrm, c, p, mag(rng), 1.5));
        }
        const Vec3d q{0.05 * u(rng), 0.05 * u(rng), 0.1 * u(rng)};
        const VertexSolve quick = solveVertexUnlessSmooth(s.data(), s.size(), 1.5, q, eps, reach);
        const VertexSolve full = solveVertex(s.data(), s.size(), 1.5, q, eps);
        if (quick.solved) {
            ++solved;
            EXPECT_EQ(quick.largeValues, full.largeValues);
            EXPECT_EQ(quick.x, full.x);  // the same solve, bit for bit
            continue;
        }
        ++settled;
        EXPECT_EQ(quick.largeValues, 1);
        EXPECT_EQ(quick.x, q);
        ASSERT_EQ(full.largeValues, 1) << "trial " << trial << " spread " << spread;
        for (int d = 0; d < 3; ++d) EXPECT_LE(std::fabs(full.x[d] - q[d]), reach[d]) << trial;
    }
    EXPECT_GT(settled, 2000);
    EXPECT_GT(solved, 2000);
}

TEST(Vertex, TheSmoothShortcutLeavesEdgesFarSolutionsAndTinyThresholdsToTheSolve) {
    const double a = 3.0 * M_PI / 180.0;
    const Vec3d n1{0, 0, 1}, n2{std::sin(a), 0, std::cos(a)};
    // Planes 3 degrees apart through the origin, q on them: smooth and near, settled.
    std::vector<PlaneSample> s{sampleOfPlane(n1, {0, 0, 0}, {0, 0, 1}, 1, 0),
                               sampleOfPlane(n2, {0, 0, 0}, {1, 0, 1}, 1, 0)};
    const Vec3d reach{0.2, 0.2, 0.4};
    EXPECT_FALSE(solveVertexUnlessSmooth(s.data(), s.size(), 0.0, {0, 0, 0}, 0.1, reach).solved);
    // Below the smallest threshold it takes: solved (and an edge, as solveVertex says).
    const VertexSolve tiny =
        solveVertexUnlessSmooth(s.data(), s.size(), 0.0, {0, 0, 0}, 1e-5, reach);
    EXPECT_TRUE(tiny.solved);
    EXPECT_EQ(tiny.largeValues, 2);
    // The same planes 1 mm from q: smooth, but x may be beyond reach, so solved.
    const VertexSolve far =
        solveVertexUnlessSmooth(s.data(), s.size(), 0.0, {0, 0, -1.0}, 0.1, reach);
    EXPECT_TRUE(far.solved);
    EXPECT_EQ(far.largeValues, 1);
    // Two planes at right angles: an edge, solved.
    std::vector<PlaneSample> e{sampleOfPlane({1, 0, 0}, {0, 0, 0}, {0.1, 0, 0}, 1, 0),
                               sampleOfPlane({0, 1, 0}, {0, 0, 0}, {0, 0.1, 0}, 1, 0)};
    const VertexSolve edge =
        solveVertexUnlessSmooth(e.data(), e.size(), 0.0, {0, 0, 0}, 0.1, reach);
    EXPECT_TRUE(edge.solved);
    EXPECT_EQ(edge.largeValues, 2);
}

// smoothCone's promise: planes inside the cone and near q give, whatever subset of them is
// solved, one large value and x within reach. Bundles are drawn around the cone's edges (up
// to about 20 degrees and 0.3 mm), and every subset that passes is checked by solveVertex.
// (With m one of the planes the cone bound is about twice what the worst bundle reaches: this
// catches a cone 2.5 times too wide, and a distance 1.5 times too large.)
TEST(Vertex, PlanesInsideTheSmoothConeSolveSmoothAndNear) {
    const Vec3d reach{0.2, 0.2, 0.4};
    for (const double eps : {0.1, 0.02}) {
        const SmoothCone cone = smoothCone(eps, reach);
        ASSERT_TRUE(cone.usable);
        std::mt19937 rng(11);
        std::uniform_real_distribution<double> u(-1.0, 1.0), mag(0.2, 5.0);
        int inside = 0;
        for (int trial = 0; trial < 20000; ++trial) {
            const double spread = 0.4 * (u(rng) + 1.0) / 2.0;  // normal tilt up to ~22 deg
            const double offset = 0.3 * (u(rng) + 1.0) / 2.0;  // plane offsets up to 0.3 mm
            const Vec3d axis = unit({u(rng), u(rng), u(rng)});
            const Vec3d q{0.05 * u(rng), 0.05 * u(rng), 0.1 * u(rng)};
            std::vector<PlaneSample> s;
            const int n = 1 + static_cast<int>(trial % 12);
            for (int i = 0; i < n; ++i) {
                const Vec3d nrm = unit({axis[0] + spread * u(rng), axis[1] + spread * u(rng),
                                        axis[2] + spread * u(rng)});
                const double h = offset * u(rng);
                const Vec3d c{q[0] + h * nrm[0], q[1] + h * nrm[1], q[2] + h * nrm[2]};
                const Vec3d p{0.3 * u(rng), 0.3 * u(rng), 0.6 * u(rng)};
                s.push_back(sampleOfPlane(nrm, c, p, mag(rng), 1.5));
            }
            // The cone test as the feature stage makes it: m the first plane's gradient, the
            // distance from g.(q - p) + s - sigma.
            const Vec3d& m = s[0].gradient;
            bool ok = true;
            for (const PlaneSample& p : s) {
                const Vec3d& g = p.gradient;
                const double gm = dot(g, m), gg = dot(g, g), mm = dot(m, m);
                const double h = p.scalar - 1.5 + g[0] * (q[0] - p.pointMm[0]) +
                                 g[1] * (q[1] - p.pointMm[1]) + g[2] * (q[2] - p.pointMm[2]);
                ok = ok && gm * gm >= cone.minCos2 * gg * mm &&
                     h * h <= cone.maxDistanceMm * cone.maxDistanceMm * gg;
            }
            if (!ok) continue;
            ++inside;
            const VertexSolve full = solveVertex(s.data(), s.size(), 1.5, q, eps);
            ASSERT_EQ(full.largeValues, 1) << "trial " << trial << " eps " << eps;
            for (int d = 0; d < 3; ++d) EXPECT_LE(std::fabs(full.x[d] - q[d]), reach[d]) << trial;
        }
        EXPECT_GT(inside, 2000) << eps;
    }
}
