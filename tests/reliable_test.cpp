// Tests of reliable.hpp: phi identities (Lemmas 4, 5) and FINDRELIABLE / EXTENDRELIABLE on
// analytic fields whose exact gradients are known.
#include "sharpct/reliable.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

using namespace sharpct;

namespace {

Vec3d unit(Vec3d v) {
    const double l = std::sqrt(dot(v, v));
    return {v[0] / l, v[1] / l, v[2] / l};
}

Vec3d sub3(const Vec3d& a, const Vec3d& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }

Vec3d randomUnit(std::mt19937& rng) {
    std::normal_distribution<double> g;
    return unit({g(rng), g(rng), g(rng)});
}

// phi_k by the paper's recursion: phi_0 = n', phi_1 = phi, phi_k = phi(phi_{k-2}, phi_{k-1}).
Vec3d phiK(const Vec3d& n, const Vec3d& np, int k) {
    Vec3d a = np, b = phi(n, np);
    if (k == 0) return a;
    for (int i = 1; i < k; ++i) {
        const Vec3d c = phi(a, b);
        a = b;
        b = c;
    }
    return b;
}

// Rotation of v about unit axis a by angle t (Rodrigues).
Vec3d rotate(const Vec3d& v, const Vec3d& a, double t) {
    const Vec3d c{a[1] * v[2] - a[2] * v[1], a[2] * v[0] - a[0] * v[2], a[0] * v[1] - a[1] * v[0]};
    const double d = dot(a, v);
    Vec3d r;
    for (int i = 0; i < 3; ++i)
        r[i] = v[i] * std::cos(t) + c[i] * std::sin(t) + a[i] * d * (1 - std::cos(t));
    return r;
}

}  // namespace

TEST(Phi, Lemma4And5IdentitiesHoldForRandomUnitVectors) {
    // Tolerance 1e-9 degrees: double rounding of a few dot products, amplified near 0/180
    // only through atan2, which stays well-conditioned.
    std::mt19937 rng(42);
    for (int i = 0; i < 2000; ++i) {
        const Vec3d n = randomUnit(rng), n1 = randomUnit(rng), n2 = randomUnit(rng);
        EXPECT_NEAR(std::sqrt(dot(phi(n, n1), phi(n, n1))), 1.0, 1e-12);
        // angle(phi(n,n'), n') = angle(n, n')
        EXPECT_NEAR(angleDeg(phi(n, n1), n1), angleDeg(n, n1), 1e-9);
        // Lemma 4.1: Lambda(n,n',n'') = Lambda(n'',n',n)
        EXPECT_NEAR(angleDeg(phi(n, n1), n2), angleDeg(phi(n2, n1), n), 1e-9);
        // Lemma 4.2: angle(n,n'') = angle(phi(n,n'), phi(n'',n'))
        EXPECT_NEAR(angleDeg(n, n2), angleDeg(phi(n, n1), phi(n2, n1)), 1e-9);
        // Lemma 5.1: phi_2(n,n') = phi_1(n', phi_1(n,n')), and it is the recursion's phi_2.
        const Vec3d p2 = phi2(n, n1), viaLemma = phi(n1, phi(n, n1)), viaRecursion = phiK(n, n1, 2);
        for (int d = 0; d < 3; ++d) {
            EXPECT_NEAR(p2[d], viaLemma[d], 1e-12);
            EXPECT_NEAR(p2[d], viaRecursion[d], 1e-12);
        }
        // Lemma 5.2: Lambda_2(n,n',n'') = Lambda_1(n', phi_1(n,n'), n'')
        EXPECT_NEAR(angleDeg(phi2(n, n1), n2), angleDeg(phi(phi(n, n1), n1), n2) * 0 +
                                                   angleDeg(phi(n1, phi(n, n1)), n2),
                    1e-9);
    }
}

TEST(Phi, PredictsGradientsThatTurnAtAConstantRate) {
    // n_k = R^k n_0 turning in one plane through n_0 (Section 3.3: constant rate along a
    // line): phi(n_0, n_1) = n_2 and phi_2(n_0, n_1) = n_3. Tolerance: double rounding.
    std::mt19937 rng(3);
    for (int i = 0; i < 200; ++i) {
        const Vec3d n0 = randomUnit(rng), r = randomUnit(rng);
        const Vec3d axis = unit({n0[1] * r[2] - n0[2] * r[1], n0[2] * r[0] - n0[0] * r[2],
                                 n0[0] * r[1] - n0[1] * r[0]});
        const double t = 0.3 * (i + 1) / 200.0;
        const Vec3d n1 = rotate(n0, axis, t), n2 = rotate(n0, axis, 2 * t), n3 = rotate(n0, axis, 3 * t);
        EXPECT_LT(angleDeg(phi(n0, n1), n2), 1e-6);
        EXPECT_LT(angleDeg(phi2(n0, n1), n3), 1e-6);
    }
}

namespace {

struct AnalyticVolume {
    Volume volume;
    GradientField gradients;
};

template <class F>
AnalyticVolume sample(const GridGeometry& g, F&& f) {
    AnalyticVolume a{Volume(g, ScalarType::Float64), {}};
    forEach(g.vertexBox(), [&](const Index3& p) {
        a.volume.setValueAt(p, f(g.worldFromGrid({double(p.x), double(p.y), double(p.z)})));
    });
    a.gradients = computeGradients(a.volume, g.vertexBox(), 0.0, 1e-9);
    return a;
}

}  // namespace

TEST(FindReliable, LinearFieldIsReliableWhereverTheSequencesFitInTheGrid) {
    // n = (0.88, 0.44, 0.18): no axis within 20 degrees, so all six neighbours are tangent and
    // need v +- 3 e_d defined: 4 <= i <= n-5 on every axis.
    const GridGeometry g{{14, 13, 12}, {0.3, 0.5, 0.9}, {0, 0, 0}};
    const Vec3d a{1.0, 0.5, 0.2};
    const AnalyticVolume f = sample(g, [&](const Vec3d& x) { return dot(a, x); });
    const auto marks = findReliable(f.gradients, g, g.vertexBox(), ReliableParams{});
    forEach(g.vertexBox(), [&](const Index3& p) {
        bool expected = true;
        for (int d = 0; d < 3; ++d) expected = expected && p[d] >= 4 && p[d] <= g.dims[d] - 5;
        EXPECT_EQ(marks(p) != 0, expected) << p.x << "," << p.y << "," << p.z;
    });
}

TEST(FindReliable, AxisAlignedGradientUsesTheOrthogonalNeighbours) {
    // n = +z: z-neighbours are in N_O, x/y neighbours in N_T. The tangent sequences need
    // v +- 3 e_x, e_y defined: 4 <= i, j <= n-5. On z, DOESORTHMATCHA needs v +- 1, 2 defined,
    // but DOESORTHMATCHB accepts one agreeing z-neighbour: every defined z, 1 <= k <= n-2.
    const GridGeometry g{{12, 12, 12}, {1, 1, 1}, {0, 0, 0}};
    const AnalyticVolume f = sample(g, [](const Vec3d& x) { return 2.0 * x[2]; });
    const auto marks = findReliable(f.gradients, g, g.vertexBox(), ReliableParams{});
    forEach(g.vertexBox(), [&](const Index3& p) {
        const bool xy = p.x >= 4 && p.x <= 7 && p.y >= 4 && p.y <= 7;
        const bool z = p.z >= 1 && p.z <= 10;
        EXPECT_EQ(marks(p) != 0, xy && z) << p.x << "," << p.y << "," << p.z;
    });
}

TEST(FindReliable, WedgeEdgeGradientsAreRejectedAndFarOnesAccepted) {
    // f = max(n1.x, n2.x) - two linear pieces meeting along a line (a 90-degree edge,
    // rotated off the axes). Central differences are wrong next to the edge. Proposition 3:
    // when N_4(v) lies in one piece (and in the grid) v is reliable; every reliable gradient
    // must equal the exact one (lambda = mu = 0 here), up to float storage (1e-3 degrees).
    const GridGeometry g{{24, 24, 24}, {1, 1, 1}, {0, 0, 0}};
    const Vec3d c{11.7, 12.2, 11.9};
    const Vec3d n1 = unit({1.0, 0.3, 0.2}), n2 = unit({-0.3, 1.0, -0.25});
    const Vec3d n2o = unit({n2[0] - dot(n1, n2) * n1[0], n2[1] - dot(n1, n2) * n1[1],
                            n2[2] - dot(n1, n2) * n1[2]});
    auto f1 = [&](const Vec3d& x) { return n1[0] * (x[0] - c[0]) + n1[1] * (x[1] - c[1]) + n1[2] * (x[2] - c[2]); };
    auto f2 = [&](const Vec3d& x) { return n2o[0] * (x[0] - c[0]) + n2o[1] * (x[1] - c[1]) + n2o[2] * (x[2] - c[2]); };
    const AnalyticVolume f = sample(g, [&](const Vec3d& x) { return std::max(f1(x), f2(x)); });
    ReliableParams params;
    const auto marks = findReliable(f.gradients, g, g.vertexBox(), params);
    int reliable = 0, interiorChecked = 0, wrongCentral = 0;
    forEach(g.vertexBox(), [&](const Index3& p) {
        const Vec3d x = g.worldFromGrid({double(p.x), double(p.y), double(p.z)});
        const Vec3d exact = f1(x) > f2(x) ? n1 : n2o;
        // Is all of N_4(v) (the L1 ball of radius 4) on one side, and inside the grid?
        bool oneSide = true, inGrid = true;
        for (Index dz = -4; dz <= 4; ++dz)
            for (Index dy = -4; dy <= 4; ++dy)
                for (Index dx = -4; dx <= 4; ++dx) {
                    if (std::abs(dx) + std::abs(dy) + std::abs(dz) > 4) continue;
                    const Index3 q{p.x + dx, p.y + dy, p.z + dz};
                    if (!g.vertexBox().expanded(-1).contains(q)) { inGrid = false; continue; }
                    const Vec3d y = g.worldFromGrid({double(q.x), double(q.y), double(q.z)});
                    oneSide = oneSide && ((f1(y) > f2(y)) == (f1(x) > f2(x)));
                }
        if (oneSide && inGrid) {
            ++interiorChecked;
            EXPECT_TRUE(marks(p)) << p.x << "," << p.y << "," << p.z;
        }
        if (f.gradients.defined(p) &&
            angleDeg(toVec3d(f.gradients.normal(p)), exact) > 10.0)
            ++wrongCentral;
        if (marks(p)) {
            ++reliable;
            EXPECT_LT(angleDeg(toVec3d(f.gradients.normal(p)), exact), 1e-3);
        }
    });
    EXPECT_GT(interiorChecked, 1000);
    EXPECT_GT(wrongCentral, 20);  // the edge really does spoil central differences
    EXPECT_GT(reliable, interiorChecked);
}

TEST(ExtendReliable, OnlyAddsAndDoesNotDependOnTheBrick) {
    const GridGeometry g{{20, 18, 16}, {0.5, 0.5, 0.8}, {0, 0, 0}};
    const Vec3d c{5.1, 4.3, 6.2};
    const AnalyticVolume f = sample(g, [&](const Vec3d& x) {
        // Cube-like field: L-inf distance in a rotated frame has edges and corners.
        const Vec3d e1 = unit({1, 0.2, 0.1}), e2 = unit({-0.2, 1, 0.05});
        const Vec3d e3{e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]};
        const Vec3d d{x[0] - c[0], x[1] - c[1], x[2] - c[2]};
        return std::max({std::fabs(dot(d, e1)), std::fabs(dot(d, e2)), std::fabs(dot(d, e3))});
    });
    const ReliableParams params;
    const ReligradResult whole = religrad(f.gradients, g, params);
    Index before = 0, after = 0;
    forEach(g.vertexBox(), [&](const Index3& p) {
        if (whole.findReliable(p)) {
            EXPECT_TRUE(whole.reliable(p));
        }
        before += whole.findReliable(p);
        after += whole.reliable(p);
    });
    EXPECT_GT(after, before);  // the extension does add vertices near the edges

    // One EXTEND iteration on a brick, reading previous marks over the brick + 3: identical.
    const Box brick{{4, 3, 5}, {13, 11, 9}};
    const auto once = extendReliableOnce(f.gradients, whole.findReliable, g, g.vertexBox(), params);
    const auto part = extendReliableOnce(f.gradients, whole.findReliable, g, brick, params);
    forEach(brick, [&](const Index3& p) { EXPECT_EQ(part(p), once(p)); });
    const auto fr = findReliable(f.gradients, g, brick, params);
    forEach(brick, [&](const Index3& p) { EXPECT_EQ(fr(p), whole.findReliable(p)); });
}

namespace {

// Algorithm 5 (with Algorithms 3 and 4) written out plainly in double precision, one vertex
// at a time, as the paper states it: the reference for the vectorised kernel.
struct PlainFindReliable {
    const GradientField& g;
    const GridGeometry& geom;
    double c1, c2, cT;

    bool normalAt(Index3 v, int d, int k, Vec3d& n) const {
        v[d] += k;
        if (v[d] < 0 || v[d] >= geom.dims[d] || !g.defined(v)) return false;
        const Vec3f f = g.normal(v);
        n = {f[0], f[1], f[2]};
        return true;
    }
    static bool within(const Vec3d& a, const Vec3d& b, double c) {
        return dot(a, b) / std::sqrt(dot(a, a) * dot(b, b)) >= c;
    }
    bool operator()(const Index3& v) const {
        if (!g.defined(v)) return false;
        const Vec3f f = g.normal(v);
        const Vec3d n{f[0], f[1], f[2]};
        auto orth = [&](const Vec3d& m, int d) { return std::fabs(m[d]) > cT; };
        auto predicts = [&](int d, int s) {  // lines 2-5 for v' = v + s e_d
            Vec3d n1, n2, n3;
            return normalAt(v, d, s, n1) && normalAt(v, d, 2 * s, n2) &&
                   normalAt(v, d, 3 * s, n3) && within(n, phi(n2, n1), c2) &&
                   within(n, phi2(n3, n2), c2);
        };
        for (int d = 0; d < 3; ++d)
            for (int s : {-1, 1})
                if (!orth(n, d) && !predicts(d, s)) return false;
        bool matchA = true;  // Algorithm 3
        for (int d = 0; d < 3; ++d)
            for (int s : {-1, 1}) {
                if (!orth(n, d)) continue;
                Vec3d n1, n2;
                const bool direct = normalAt(v, d, s, n1) && normalAt(v, d, 2 * s, n2) &&
                                    within(n, n1, c1) && within(n, n2, c1);
                if (!predicts(d, s) && !direct) matchA = false;
            }
        if (matchA) return true;
        for (int d = 0; d < 3; ++d)  // Algorithm 4
            for (int s : {-1, 1}) {
                Vec3d n1;
                if (orth(n, d) && normalAt(v, d, s, n1) && orth(n1, d) && within(n, n1, c1))
                    return true;
            }
        return false;
    }
};

// Normals that turn smoothly across the grid plus Gaussian noise, 2 % of them undefined: every
// branch of Algorithms 5 and 6 occurs, and many comparisons close to their thresholds.
GradientField turningNormals(const GridGeometry& geom, double noise, std::mt19937& rng) {
    GradientField g = makeGradientField(geom.vertexBox());
    std::normal_distribution<double> jitter(0.0, noise);
    std::bernoulli_distribution undefined(0.02);
    forEach(geom.vertexBox(), [&](const Index3& p) {
        const double a = 0.11 * p.x + 0.07 * p.y * p.y / 10.0, b = 0.05 * p.z;
        const Vec3d n = unit({std::cos(a) * std::cos(b) + jitter(rng),
                              std::sin(a) * std::cos(b) + jitter(rng), std::sin(b) + 0.3 + jitter(rng)});
        g.normal.set(p, {float(n[0]), float(n[1]), float(n[2])});
        g.flags(p) = undefined(rng) ? 0 : kGradientDefined;
    });
    return g;
}

}  // namespace

TEST(FindReliable, VectorKernelEqualsAPlainDoublePrecisionAlgorithm5) {
    // On turning noisy normals the kernel (with its exact fallback) must give exactly the
    // plain algorithm's marks, also at the grid faces (scalar path) and for thresholds past
    // 90 degrees (negative cosines).
    const GridGeometry geom{{70, 23, 21}, {1, 1, 1}, {0, 0, 0}};
    std::mt19937 rng(11);
    for (const double noise : {0.0, 0.03, 0.1}) {
        const GradientField g = turningNormals(geom, noise, rng);
        for (const ReliableParams& params :
             {ReliableParams{}, ReliableParams{10.0, 30.0, 30.0, 2}, ReliableParams{60.0, 100.0, 45.0, 2}}) {
            const double k = 3.14159265358979323846 / 180.0;
            const PlainFindReliable plain{g, geom, std::cos(params.alpha1Deg * k),
                                          std::cos(params.alpha2Deg * k),
                                          std::cos(params.tangentAngleDeg * k)};
            const BoxArray<std::uint8_t> marks = findReliable(g, geom, geom.vertexBox(), params);
            Index reliable = 0, differ = 0;
            forEach(geom.vertexBox(), [&](const Index3& p) {
                reliable += marks(p) ? 1 : 0;
                differ += (marks(p) != 0) != plain(p) ? 1 : 0;
            });
            EXPECT_EQ(differ, 0) << "noise " << noise << " alpha2 " << params.alpha2Deg;
            EXPECT_GT(reliable, 0);
            EXPECT_LT(reliable, geom.vertexCount());
        }
    }
}

TEST(ExtendReliable, CandidateFilterEqualsAPlainDoublePrecisionAlgorithm6) {
    // Algorithm 6's lines 4-9 written out plainly against the byte-kernel filter and its
    // tests, on turning noisy normals with random previous marks (on defined vertices), for
    // two sets of thresholds.
    const GridGeometry geom{{70, 23, 21}, {1, 1, 1}, {0, 0, 0}};
    std::mt19937 rng(5);
    for (const double noise : {0.0, 0.03, 0.1}) {
        const GradientField g = turningNormals(geom, noise, rng);
        std::bernoulli_distribution marked(0.6);
        BoxArray<std::uint8_t> previous(geom.vertexBox(), 0);
        forEach(geom.vertexBox(), [&](const Index3& p) { previous(p) = g.defined(p) && marked(rng) ? 1 : 0; });
        for (const ReliableParams& params : {ReliableParams{}, ReliableParams{10.0, 30.0, 30.0, 2}}) {
            const double k = 3.14159265358979323846 / 180.0;
            const double c2 = std::cos(params.alpha2Deg * k), cT = std::cos(params.tangentAngleDeg * k);
            auto plain = [&](const Index3& v) {
                if (previous(v)) return true;
                if (!g.defined(v)) return false;
                const Vec3f f = g.normal(v);
                const Vec3d n{f[0], f[1], f[2]};
                auto above = [](const Vec3d& a, const Vec3d& b, double c) {
                    return dot(a, b) / std::sqrt(dot(a, a) * dot(b, b)) > c;
                };
                for (int d = 0; d < 3; ++d) {
                    if (std::fabs(n[d]) > cT) continue;  // only tangent neighbours
                    for (int s : {-1, 1}) {
                        Vec3d m[3];
                        bool all = true;
                        for (int j = 1; j <= 3 && all; ++j) {
                            Index3 w = v;
                            w[d] += j * s;
                            all = w[d] >= 0 && w[d] < geom.dims[d] && previous(w);
                            if (all) {
                                const Vec3f e = g.normal(w);
                                m[j - 1] = {e[0], e[1], e[2]};
                            }
                        }
                        if (all && above(n, phi(m[1], m[0]), c2) && above(n, phi2(m[2], m[1]), c2))
                            return true;
                    }
                }
                return false;
            };
            const BoxArray<std::uint8_t> marks =
                extendReliableOnce(g, previous, geom, geom.vertexBox(), params);
            Index added = 0, differ = 0;
            forEach(geom.vertexBox(), [&](const Index3& p) {
                added += marks(p) && !previous(p) ? 1 : 0;
                differ += (marks(p) != 0) != plain(p) ? 1 : 0;
            });
            EXPECT_EQ(differ, 0) << "noise " << noise << " alpha2 " << params.alpha2Deg;
            EXPECT_GT(added, 0);
        }
    }
}

namespace {

ReliableParams curvatureParams() {
    ReliableParams p;
    p.model = ReliabilityModel::Curvature;
    p.curvatureRadiusVoxels = 10.0;
    p.alpha0Deg = 2.0;
    p.curvatureSteps = 2;
    return p;
}

}  // namespace

TEST(Curvature, LinearFieldIsReliableWhereverTheStepsFitInTheGrid) {
    const GridGeometry g{{14, 13, 12}, {0.3, 0.5, 0.9}, {0, 0, 0}};
    const Vec3d a{1.0, 0.5, 0.2};
    const AnalyticVolume f = sample(g, [&](const Vec3d& x) { return dot(a, x); });
    const auto marks = findReliable(f.gradients, g, g.vertexBox(), curvatureParams());
    forEach(g.vertexBox(), [&](const Index3& p) {
        // Two steps either way along x and y (0.5 mm < 2 x 0.3 mm: one step does not reach),
        // one along z (0.9 mm does): 3 <= i <= n - 4 in x and y, 2 <= k <= n - 3 in z.
        const int steps[3] = {2, 2, 1};
        bool expected = true;
        for (int d = 0; d < 3; ++d)
            expected = expected && p[d] >= steps[d] + 1 && p[d] <= g.dims[d] - steps[d] - 2;
        EXPECT_EQ(marks(p) != 0, expected) << p.x << "," << p.y << "," << p.z;
    });
}

TEST(Curvature, CylindersAboveTheRadiusAreSmoothAndCreasesAreNot) {
    // Distance to a cylinder about an oblique axis: its normals turn by 1/r a voxel around it.
    // Above the model's radius (10) the surface passes; at 6 it fails.
    const GridGeometry g{{40, 40, 40}, {1, 1, 1}, {0, 0, 0}};
    const Vec3d c{19.6, 20.3, 19.9}, axis = unit({1.0, 0.4, 0.3});
    auto radial = [&](const Vec3d& x) {
        const Vec3d d{x[0] - c[0], x[1] - c[1], x[2] - c[2]};
        const double t = dot(d, axis);
        return std::sqrt(std::max(0.0, dot(d, d) - t * t));
    };
    for (const double r : {15.0, 6.0}) {
        const AnalyticVolume f = sample(g, [&](const Vec3d& x) { return radial(x) - r; });
        const auto marks = findReliable(f.gradients, g, g.vertexBox(), curvatureParams());
        int onSurface = 0, reliable = 0;
        forEach(g.vertexBox().expanded(-4), [&](const Index3& p) {
            const Vec3d x = g.worldFromGrid({double(p.x), double(p.y), double(p.z)});
            if (std::fabs(radial(x) - r) > 0.5) return;
            ++onSurface;
            reliable += marks(p) != 0;
        });
        ASSERT_GT(onSurface, 200) << r;
        if (r > 10.0) EXPECT_EQ(reliable, onSurface) << r;
        else EXPECT_LT(reliable, onSurface / 10) << r;
    }
    // The wedge of FindReliable.WedgeEdgeGradientsAreRejectedAndFarOnesAccepted: the crease's
    // neighbours are not reliable (their normals jump), the pieces' interiors are.
    const Vec3d n1 = unit({1.0, 0.3, 0.2}), n2 = unit({-0.3, 1.0, -0.25});
    const AnalyticVolume w = sample(g, [&](const Vec3d& x) {
        const Vec3d d{x[0] - c[0], x[1] - c[1], x[2] - c[2]};
        return std::max(dot(n1, d), dot(n2, d));
    });
    const auto marks = findReliable(w.gradients, g, g.vertexBox(), curvatureParams());
    forEach(g.vertexBox().expanded(-4), [&](const Index3& p) {
        const Vec3d x = g.worldFromGrid({double(p.x), double(p.y), double(p.z)});
        const Vec3d d{x[0] - c[0], x[1] - c[1], x[2] - c[2]};
        const double gap = std::fabs(dot(n1, d) - dot(n2, d)) / std::sqrt(dot(sub3(n1, n2), sub3(n1, n2)));
        if (gap < 0.5) EXPECT_FALSE(marks(p)) << p.x << "," << p.y << "," << p.z;
        if (gap > 3.0) EXPECT_TRUE(marks(p)) << p.x << "," << p.y << "," << p.z;
    });
}

TEST(Curvature, VectorKernelEqualsAPlainEvaluationOfTheTest) {
    // Random normals (some undefined): the row kernel's marks are those of the definition,
    // evaluated here vertex by vertex in the same float expression.
    const GridGeometry g{{37, 11, 10}, {0.4, 0.5, 1.0}, {0, 0, 0}};
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> jitter(-0.06, 0.06);
    GradientField f = makeGradientField(g.vertexBox());
    forEach(g.vertexBox(), [&](const Index3& p) {
        const Vec3d n = unit({0.6 + jitter(rng), 0.5 + jitter(rng), 0.62 + jitter(rng)});
        f.normal.set(p, {float(n[0]), float(n[1]), float(n[2])});
        f.flags(p) = rng() % 50 ? kGradientDefined : 0;
    });
    const ReliableParams params = curvatureParams();
    const auto marks = findReliable(f, g, g.vertexBox(), params);
    const double h = 0.4;
    const int steps[3] = {2, 2, 1};  // the fewest steps reaching 2 h = 0.8 mm
    int reliable = 0;
    forEach(g.vertexBox(), [&](const Index3& p) {
        bool ok = (f.flags(p) & kGradientDefined) != 0;
        const Vec3f n = f.normal(p);
        for (int d = 0; d < 3 && ok; ++d)
            for (int k = 1; k <= steps[d] && ok; ++k)
                for (int s : {-1, 1}) {
                    Index3 q = p;
                    q[d] += s * k;
                    if (!g.vertexBox().contains(q) || !(f.flags(q) & kGradientDefined)) {
                        ok = false;
                        break;
                    }
                    const Vec3f m = f.normal(q);
                    const double rad = 2.0 * M_PI / 180.0 + k * g.spacingMm[d] / h / 10.0;
                    const float bound = static_cast<float>(std::cos(std::min(rad, M_PI / 2)));
                    const float dotNm = n[0] * m[0] + n[1] * m[1] + n[2] * m[2];
                    if (!(dotNm >= bound)) {
                        ok = false;
                        break;
                    }
                }
        EXPECT_EQ(marks(p) != 0, ok) << p.x << "," << p.y << "," << p.z;
        reliable += ok;
    });
    EXPECT_GT(reliable, 100);  // the test is not vacuous
}
