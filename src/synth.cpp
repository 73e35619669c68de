#include "sharpct/synth.hpp"

#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/parallel_for.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <random>
#include <type_traits>
#include <utility>
#include <variant>

#include "sharpct/detail/assert.hpp"
#include "line_clip.hpp"

namespace sharpct {

namespace {

using V3 = Eigen::Vector3d;

constexpr double kPi = 3.14159265358979323846;
// Two branches of a min/max closer than this (mm) count as tied: a grid vertex that lands on
// a crease up to rounding gets no gradient rather than an arbitrary one-sided one.
constexpr double kTieMm = 1e-9;
// Tied branches whose gradients agree this closely join smoothly (the cannon's tangent ball).
constexpr double kSameGradient = 1e-9;
constexpr double kConeHalfAngleRad = kPi / 6.0;  // 30 deg: cone 60 deg, cannon 120 deg edge
constexpr int kMinDims = 24;

V3 toEigen(const Vec3d& p) { return {p[0], p[1], p[2]}; }
Vec3d fromEigen(const V3& p) { return {p.x(), p.y(), p.z()}; }

// ---------------------------------------------------------------------------------------------
// Values with gradients. Every field is a min/max/abs tree over smooth distance functions, so
// carrying (value, gradient) through that tree gives the exact gradient, and a tie at any node
// is exactly where the gradient can jump.

struct Eval {
    double v = 0.0;
    V3 g = V3::Zero();
    bool ok = true;  ///< false where the gradient is discontinuous
};

Eval shifted(Eval a, double c) {
    a.v += c;
    return a;
}

Eval negated(const Eval& a) { return {-a.v, -a.g, a.ok}; }

Eval maxOf(const Eval& a, const Eval& b) {
    if (a.v > b.v + kTieMm) return a;
    if (b.v > a.v + kTieMm) return b;
    Eval r = a.v >= b.v ? a : b;
    r.ok = a.ok && b.ok && (a.g - b.g).norm() <= kSameGradient;
    return r;
}

Eval minOf(const Eval& a, const Eval& b) { return negated(maxOf(negated(a), negated(b))); }

// |a| is max(a, -a): near a = 0 it is continuous only where a's own gradient vanishes.
Eval absOf(const Eval& a) { return maxOf(a, negated(a)); }

Eval coordinate(const V3& q, int k) { return {q[k], V3::Unit(k), true}; }

Eval linear(const V3& n, const V3& q) { return {n.dot(q), n, true}; }

// Distance from the local w axis; its gradient is undefined on the axis itself.
Eval radius(const V3& q) {
    const double r = std::hypot(q.x(), q.y());
    if (r <= kTieMm) return {r, V3::Zero(), false};
    return {r, V3(q.x() / r, q.y() / r, 0.0), true};
}

Eval distanceTo(const V3& q, const V3& c) {
    const V3 d = q - c;
    const double n = d.norm();
    if (n <= kTieMm) return {n, V3::Zero(), false};
    return {n, d / n, true};
}

Eval lInf(const V3& q) {
    return maxOf(maxOf(absOf(coordinate(q, 0)), absOf(coordinate(q, 1))), absOf(coordinate(q, 2)));
}

// Signed distance to the solid cone {angle(q - apex, w) <= alpha}. Points that project onto the
// side ray at a positive parameter are nearest to the side line; the rest (behind the apex) are
// nearest to the apex point. The two pieces meet with equal gradients, so the distance is C1
// outside the cone; the cone's axis inside it is a medial line (no gradient).
Eval coneDistance(const V3& q, double apexH) {
    const double ca = std::cos(kConeHalfAngleRad), sa = std::sin(kConeHalfAngleRad);
    const double eta = q.z() - apexH;
    const double r = std::hypot(q.x(), q.y());
    if (eta * ca + r * sa >= 0.0) {
        const double v = r * ca - eta * sa;
        if (r <= kTieMm) return {v, V3::Zero(), false};
        return {v, V3(ca * q.x() / r, ca * q.y() / r, -sa), true};
    }
    const double d = std::hypot(r, eta);
    if (d <= kTieMm) return {d, V3::Zero(), false};
    return {d, V3(q.x(), q.y(), eta) / d, true};
}

// ---------------------------------------------------------------------------------------------
// Feature geometry, built in the local frame and mapped to world millimetres.

struct Segment {
    V3 a, b;
};
struct Ray {
    V3 origin, dir;  ///< unit dir
};
struct Line {
    V3 origin, dir;  ///< unit dir
};
struct Circle {
    V3 centre, normal;  ///< unit normal
    double radius;
};

struct Frame {
    V3 centre = V3::Zero();
    Eigen::Matrix3d rows = Eigen::Matrix3d::Identity();  ///< rows u, v, w

    V3 toLocal(const V3& p) const { return rows * (p - centre); }
    V3 dirToWorld(const V3& d) const { return rows.transpose() * d; }
    V3 pointToWorld(const V3& q) const { return centre + rows.transpose() * q; }
};

struct FeatureGeometry {
    std::vector<V3> corners;
    std::vector<Segment> segments;
    std::vector<Ray> rays;
    std::vector<Line> lines;
    std::vector<Circle> circles;
};

// Adds features given in local coordinates.
class FeatureBuilder {
  public:
    FeatureBuilder(const Frame& frame, FeatureGeometry& out) : mFrame(frame), mOut(out) {}

    void corner(const V3& q) { mOut.corners.push_back(mFrame.pointToWorld(q)); }
    void segment(const V3& a, const V3& b) {
        mOut.segments.push_back({mFrame.pointToWorld(a), mFrame.pointToWorld(b)});
    }
    void ray(const V3& o, const V3& d) {
        mOut.rays.push_back({mFrame.pointToWorld(o), mFrame.dirToWorld(d.normalized())});
    }
    void line(const V3& o, const V3& d) {
        mOut.lines.push_back({mFrame.pointToWorld(o), mFrame.dirToWorld(d.normalized())});
    }
    /// Circle of radius r about the local w axis at height h.
    void circle(double h, double r) {
        mOut.circles.push_back(
            {mFrame.pointToWorld(V3(0.0, 0.0, h)), mFrame.dirToWorld(V3::UnitZ()), r});
    }

  private:
    const Frame& mFrame;
    FeatureGeometry& mOut;
};

// ---------------------------------------------------------------------------------------------
// The fields: small functors evaluated in local coordinates; each also lists its true features.

struct CubeField {
    double mHalf;

    Eval operator()(const V3& q) const { return shifted(lInf(q), -mHalf); }
    void features(FeatureBuilder& fb) const {
        const double a = mHalf;
        for (int i = 0; i < 8; ++i) fb.corner(V3(i & 1 ? a : -a, i & 2 ? a : -a, i & 4 ? a : -a));
        for (int k = 0; k < 3; ++k) {
            const int k1 = (k + 1) % 3, k2 = (k + 2) % 3;
            for (int s = 0; s < 4; ++s) {
                V3 lo = V3::Zero();
                lo[k1] = s & 1 ? a : -a;
                lo[k2] = s & 2 ? a : -a;
                V3 hi = lo;
                lo[k] = -a;
                hi[k] = a;
                fb.segment(lo, hi);
            }
        }
    }
};

// Cubes A (centre -d) and B (centre +d), d = delta (1,1,1), delta < a. Per coordinate
// m = -a-delta < b = -a+delta < p = a-delta < M = a+delta: A = [m,p]^3, B = [b,M]^3.
struct TwoCubeField {
    double mHalf, mShift;

    Eval operator()(const V3& q) const {
        const V3 d = V3::Constant(mShift);
        return shifted(minOf(lInf(q + d), lInf(q - d)), -mHalf);
    }
    void features(FeatureBuilder& fb) const {
        const double m = -mHalf - mShift, b = -mHalf + mShift, p = mHalf - mShift,
                     bigM = mHalf + mShift;
        // Convex corners: those of A outside B (all but (p,p,p)), those of B outside A.
        for (int i = 0; i < 7; ++i) fb.corner(V3(i & 1 ? p : m, i & 2 ? p : m, i & 4 ? p : m));
        for (int i = 1; i < 8; ++i)
            fb.corner(V3(i & 1 ? bigM : b, i & 2 ? bigM : b, i & 4 ? bigM : b));
        // Saddle corners, where one convex and two concave edges meet: permutations of (p,b,b)
        // and (p,p,b).
        for (int k = 0; k < 3; ++k) {
            V3 c = V3::Constant(b);
            c[k] = p;
            fb.corner(c);
        }
        for (int k = 0; k < 3; ++k) {
            V3 c = V3::Constant(p);
            c[k] = b;
            fb.corner(c);
        }
        // Convex edges: each cube's 12 edges, minus the parts inside the other cube. Only the
        // three edges through A's corner (p,p,p) (B's (b,b,b)) enter the other cube.
        for (int k = 0; k < 3; ++k) {
            const int k1 = (k + 1) % 3, k2 = (k + 2) % 3;
            for (int s = 0; s < 4; ++s) {
                V3 lo = V3::Zero();
                lo[k1] = s & 1 ? p : m;
                lo[k2] = s & 2 ? p : m;
                V3 hi = lo;
                lo[k] = m;
                hi[k] = s == 3 ? b : p;
                fb.segment(lo, hi);

                V3 lo2 = V3::Zero();
                lo2[k1] = s & 1 ? bigM : b;
                lo2[k2] = s & 2 ? bigM : b;
                V3 hi2 = lo2;
                lo2[k] = s == 0 ? p : b;
                hi2[k] = bigM;
                fb.segment(lo2, hi2);
            }
        }
        // Concave edges: A's face x_i = p meets B's face x_j = b, for x_k in [b, p].
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) {
                if (i == j) continue;
                const int k = 3 - i - j;
                V3 lo = V3::Zero();
                lo[i] = p;
                lo[j] = b;
                V3 hi = lo;
                lo[k] = b;
                hi[k] = p;
                fb.segment(lo, hi);
            }
    }
};

// Closed ring with a rectangular cross-section: |r - R| <= a, |h| <= b.
struct AnnulusField {
    double mRadius, mHalfWidth, mHalfHeight;

    Eval operator()(const V3& q) const {
        return maxOf(shifted(absOf(shifted(radius(q), -mRadius)), -mHalfWidth),
                     shifted(absOf(coordinate(q, 2)), -mHalfHeight));
    }
    double inner() const { return mRadius - mHalfWidth; }
    double outer() const { return mRadius + mHalfWidth; }
    void features(FeatureBuilder& fb) const {
        for (double h : {-mHalfHeight, mHalfHeight}) {
            fb.circle(h, inner());
            fb.circle(h, outer());
        }
    }
};

// A tall pipe and a flat disk whose inner rim is buried in the pipe wall.
struct FlangeField {
    AnnulusField mPipe, mDisk;

    Eval operator()(const V3& q) const { return minOf(mPipe(q), mDisk(q)); }
    void features(FeatureBuilder& fb) const {
        SHARPCT_ASSERT(mDisk.inner() > mPipe.inner() && mDisk.inner() < mPipe.outer());
        SHARPCT_ASSERT(mDisk.outer() > mPipe.outer() && mDisk.mHalfHeight < mPipe.mHalfHeight);
        for (double s : {-1.0, 1.0}) {
            fb.circle(s * mPipe.mHalfHeight, mPipe.inner());  // pipe ends, convex
            fb.circle(s * mPipe.mHalfHeight, mPipe.outer());
            fb.circle(s * mDisk.mHalfHeight, mDisk.outer());  // disk rim, convex
            fb.circle(s * mDisk.mHalfHeight, mPipe.outer());  // disk meets pipe, concave
        }
    }
};

// max(cone, base plane) offset by the tip radius: the offset of the apex is a sphere, so the tip
// is smooth, while the offset of the rim stays a sharp 60 deg edge.
struct ConeField {
    double mApexH, mBaseH, mTip;

    Eval operator()(const V3& q) const {
        return shifted(maxOf(coneDistance(q, mApexH), shifted(coordinate(q, 2), -mBaseH)), -mTip);
    }
    void features(FeatureBuilder& fb) const {
        const double eta = mBaseH + mTip - mApexH;
        const double r = (mTip + eta * std::sin(kConeHalfAngleRad)) / std::cos(kConeHalfAngleRad);
        fb.circle(mBaseH + mTip, r);
    }
};

// The cone cut by the muzzle plane and closed by a ball through the apex that meets the cone at
// 120 degrees along the breech circle eta = etaE (see the header's table).
struct CannonField {
    double mApexH, mMuzzleEta, mBallEta, mBallRadius, mBreechEta;

    Eval operator()(const V3& q) const {
        const Eval h = coordinate(q, 2);
        const Eval ball = shifted(distanceTo(q, V3(0.0, 0.0, mApexH + mBallEta)), -mBallRadius);
        return maxOf(maxOf(coneDistance(q, mApexH), shifted(negated(h), mApexH + mMuzzleEta)),
                     ball);
    }
    void features(FeatureBuilder& fb) const {
        fb.circle(mApexH + mMuzzleEta, mMuzzleEta * std::tan(kConeHalfAngleRad));
        fb.circle(mApexH + mBreechEta, mBreechEta * std::tan(kConeHalfAngleRad));
    }
};

struct PlaneEdgeField {
    V3 mN1, mN2;

    Eval operator()(const V3& q) const { return maxOf(linear(mN1, q), linear(mN2, q)); }
    void features(FeatureBuilder& fb) const { fb.line(V3::Zero(), V3::UnitZ()); }
};

struct CornerField {
    std::array<V3, 3> mN;

    Eval operator()(const V3& q) const {
        return maxOf(maxOf(linear(mN[0], q), linear(mN[1], q)), linear(mN[2], q));
    }
    void features(FeatureBuilder& fb) const {
        fb.corner(V3::Zero());
        for (int k = 0; k < 3; ++k) {
            // The edge of planes i and j runs along n_i x n_j, on the side plane k keeps.
            V3 d = mN[(k + 1) % 3].cross(mN[(k + 2) % 3]);
            if (d.dot(mN[k]) > 0.0) d = -d;
            fb.ray(V3::Zero(), d);
        }
    }
};

using AnyField = std::variant<CubeField, TwoCubeField, AnnulusField, FlangeField, ConeField,
                              CannonField, PlaneEdgeField, CornerField>;

const std::vector<std::string>& allNames() {
    static const std::vector<std::string> names{"cube", "annulus", "twocube",   "flange",
                                                "cone", "cannon",  "planeedge", "corner"};
    return names;
}

std::string nameList() {
    std::string s;
    for (const std::string& n : allNames()) s += (s.empty() ? "" : ", ") + n;
    return s;
}

bool finite3(const Vec3d& v) {
    return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]);
}

// Shortest of %.15g / %.17g that reads back exactly, so "1.732" stays "1.732".
std::string formatDouble(double x) {
    char buf[40];
    std::snprintf(buf, sizeof buf, "%.15g", x);
    if (std::strtod(buf, nullptr) != x) std::snprintf(buf, sizeof buf, "%.17g", x);
    return buf;
}

std::uint64_t splitMix64(std::uint64_t x) {
    x += 0x9e3779b97f4a7c15ULL;
    x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
    x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
    return x ^ (x >> 31);
}

// Uniform noise in [-amplitude, amplitude) for one z slice. mt19937_64's output sequence is
// fixed by the standard and the mapping to [0,1) is ours (the standard distributions are not
// portable), so a (seed, slice) pair gives the same noise on every platform and for every
// slab decomposition.
class SliceNoise {
  public:
    SliceNoise(std::uint64_t seed, Index z, double amplitude)
        : mEngine(splitMix64(seed ^ splitMix64(static_cast<std::uint64_t>(z)))),
          mAmplitude(amplitude) {}

    double next() {
        if (mAmplitude == 0.0) return 0.0;
        const double u = static_cast<double>(mEngine() >> 11) * 0x1.0p-53;  // [0, 1)
        return mAmplitude * (2.0 * u - 1.0);
    }

  private:
    std::mt19937_64 mEngine;
    double mAmplitude;
};

}  // namespace

// ---------------------------------------------------------------------------------------------

struct SynthFunction::Impl {
    SynthSpec spec;
    Frame frame;
    AnyField field;
    bool ct = false;        ///< uint16 affine map with plateaus
    double rampMm = 0.0;    ///< plateau distance w (uint16)
    double slopePerMm = 0;  ///< B: stored units per mm of f (uint16)

    double stored(double f) const {
        if (!ct) return f;
        return kSynthUInt16Isovalue - slopePerMm * std::clamp(f, -rampMm, rampMm);
    }
    /// d stored / d f, and whether it is defined (not at a plateau's start).
    std::pair<double, bool> storedSlope(double f) const {
        if (!ct) return {1.0, true};
        const double a = std::abs(f);
        if (a < rampMm - kTieMm) return {-slopePerMm, true};
        return {0.0, a > rampMm + kTieMm};
    }
    Eval evalLocal(const V3& q) const {
        return std::visit([&](const auto& fld) { return fld(q); }, field);
    }
    Eval evalWorld(const V3& p) const { return evalLocal(frame.toLocal(p)); }
    double isovalue() const { return ct ? kSynthUInt16Isovalue : 0.0; }
};

namespace {

using Impl = SynthFunction::Impl;

Impl makeImpl(const SynthSpec& spec) {
    validateSynthSpec(spec);
    Impl impl;
    impl.spec = spec;

    // Frame: w = axis; u from the world axis least aligned with w (Gram-Schmidt), v = w x u.
    const V3 w = toEigen(spec.axis).normalized();
    int e = 0;
    for (int d = 1; d < 3; ++d)
        if (std::abs(w[d]) < std::abs(w[e])) e = d;
    const V3 u = (V3::Unit(e) - w[e] * w).normalized();
    const V3 v = w.cross(u);
    impl.frame.rows.row(0) = u;
    impl.frame.rows.row(1) = v;
    impl.frame.rows.row(2) = w;
    double s = std::numeric_limits<double>::infinity();
    double maxSpacing = 0.0;
    for (int d = 0; d < 3; ++d) {
        const double extent = static_cast<double>(spec.dims[d] - 1) * spec.spacingMm[d];
        impl.frame.centre[d] = extent / 2.0;
        s = std::min(s, extent / 2.0 - kSynthMarginVoxels * spec.spacingMm[d]);
        maxSpacing = std::max(maxSpacing, spec.spacingMm[d]);
    }

    const std::string& n = spec.name;
    if (n == "cube") {
        // Corners at 0.55 sqrt(3) S = 0.953 S. Not S/sqrt(3): along the default axis (1,1,1) the
        // faces would then be lattice planes x+y+z = const, putting whole faces of grid vertices
        // exactly on the isovalue.
        impl.field = CubeField{0.55 * s};
    } else if (n == "twocube") {
        // Corner (m,m,m) at distance (a + a/2) sqrt(3) = 0.987 S from the centre.
        const double a = 0.38 * s;
        impl.field = TwoCubeField{a, a / 2.0};
    } else if (n == "annulus") {
        impl.field = AnnulusField{0.6 * s, 0.25 * s, 0.3 * s};  // outer rim at 0.90 S
    } else if (n == "flange") {
        // Pipe r in [0.2, 0.45] S, |h| <= 0.75 S; disk r in [0.325, 0.85] S, |h| <= 0.15 S.
        // Farthest points: pipe end (0.45, 0.75) S at 0.875 S, disk rim at 0.863 S.
        impl.field =
            FlangeField{{0.325 * s, 0.125 * s, 0.75 * s}, {0.5875 * s, 0.2625 * s, 0.15 * s}};
    } else if (n == "cone") {
        // Apex at -S/2, base plane at +S/2, offset 0.1 S: axial extent [-0.6, 0.6] S, rim
        // radius 0.75 S, rim at 0.96 S from the centre.
        impl.field = ConeField{-0.5 * s, 0.5 * s, 0.1 * s};
    } else if (n == "cannon") {
        // In cone coordinates eta (from the apex): muzzle 0.4 etaE, breech circle etaE, ball
        // centre and radius (2/3) etaE (the ball's outward normal at the breech circle is at
        // 60 deg to the cone's). The object spans [0.4, 4/3] etaE, centred at 0.8667 etaE; its
        // farthest point (the breech rim) is 0.592 etaE = 0.947 S away.
        const double etaE = 1.6 * s;
        impl.field = CannonField{-13.0 / 15.0 * etaE, 0.4 * etaE, etaE * 2.0 / 3.0, etaE * 2.0 / 3.0, etaE};
    } else if (n == "planeedge") {
        // Normals 180 - angle apart, symmetric about u: the wedge of material opens toward -u.
        const double beta = (90.0 - spec.edgeAngleDeg / 2.0) * kPi / 180.0;
        impl.field = PlaneEdgeField{V3(std::cos(beta), std::sin(beta), 0.0),
                                    V3(std::cos(beta), -std::sin(beta), 0.0)};
    } else {
        SHARPCT_ASSERT(n == "corner");
        // Normals at acos(1/sqrt 3) from w, 120 deg apart: mutually orthogonal (a cube corner
        // whose body diagonal is w, pointing toward +w).
        const double gamma = std::acos(1.0 / std::sqrt(3.0));
        std::array<V3, 3> normals;
        for (int k = 0; k < 3; ++k) {
            const double phi = 2.0 * kPi * k / 3.0;
            normals[k] = V3(std::sin(gamma) * std::cos(phi), std::sin(gamma) * std::sin(phi),
                            std::cos(gamma));
        }
        impl.field = CornerField{normals};
    }

    if (spec.type == ScalarType::UInt16) {
        impl.ct = true;
        impl.rampMm = kSynthUInt16RampVoxels * maxSpacing;
        impl.slopePerMm = kSynthUInt16Contrast / impl.rampMm;
    }
    return impl;
}

template <class Field, class T>
void fillSlab(const Impl& impl, const Field& field, Index z0, Index z1, T* scalarOut,
              float* gradOut) {
    const Index nx = impl.spec.dims.x, ny = impl.spec.dims.y;
    const Vec3d sp = impl.spec.spacingMm;
    const Frame& frame = impl.frame;
    oneapi::tbb::parallel_for(oneapi::tbb::blocked_range<Index>(z0, z1), [&](const auto& range) {
        for (Index z = range.begin(); z != range.end(); ++z) {
            SliceNoise noise(impl.spec.seed, z, impl.spec.noise);
            std::size_t i = static_cast<std::size_t>((z - z0) * nx * ny);
            for (Index y = 0; y < ny; ++y) {
                for (Index x = 0; x < nx; ++x, ++i) {
                    const V3 p(static_cast<double>(x) * sp[0], static_cast<double>(y) * sp[1],
                               static_cast<double>(z) * sp[2]);
                    const Eval e = field(frame.toLocal(p));
                    const double s = impl.stored(e.v) + noise.next();
                    if constexpr (std::is_same_v<T, float>) {
                        scalarOut[i] = static_cast<float>(s);
                    } else {
                        scalarOut[i] =
                            static_cast<T>(std::clamp(std::floor(s + 0.5), 0.0, 65535.0));
                    }
                    if (gradOut) {
                        const auto [slope, slopeOk] = impl.storedSlope(e.v);
                        const V3 g =
                            e.ok && slopeOk ? V3(frame.dirToWorld(e.g) * slope) : V3::Zero();
                        for (int c = 0; c < 3; ++c) gradOut[3 * i + c] = static_cast<float>(g[c]);
                    }
                }
            }
        }
    });
}

FeatureGeometry buildFeatures(const Impl& impl) {
    FeatureGeometry out;
    FeatureBuilder fb(impl.frame, out);
    std::visit([&](const auto& fld) { fld.features(fb); }, impl.field);
    return out;
}

double distanceToEdge(const FeatureGeometry& fg, const V3& p) {
    double best = std::numeric_limits<double>::infinity();
    for (const Segment& s : fg.segments) {
        const V3 ab = s.b - s.a;
        const double t = std::clamp((p - s.a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
        best = std::min(best, (p - (s.a + t * ab)).norm());
    }
    for (const Ray& r : fg.rays) {
        const double t = std::max(0.0, (p - r.origin).dot(r.dir));
        best = std::min(best, (p - (r.origin + t * r.dir)).norm());
    }
    for (const Line& l : fg.lines) {
        const V3 d = p - l.origin;
        best = std::min(best, (d - d.dot(l.dir) * l.dir).norm());
    }
    for (const Circle& c : fg.circles) {
        const V3 d = p - c.centre;
        const double h = d.dot(c.normal);
        best = std::min(best, std::hypot((d - h * c.normal).norm() - c.radius, h));
    }
    return best;
}


void sampleSegment(const V3& a, const V3& b, double stepMm, std::vector<Vec3d>& out) {
    const double len = (b - a).norm();
    const Index n = std::max<Index>(1, static_cast<Index>(std::ceil(len / stepMm)));
    for (Index i = 0; i <= n; ++i)
        out.push_back(fromEigen(a + (b - a) * (static_cast<double>(i) / static_cast<double>(n))));
}

}  // namespace

// ---------------------------------------------------------------------------------------------

std::vector<std::string> synthNames() { return allNames(); }

SynthSpec defaultSynthSpec(const std::string& name) {
    SynthSpec s;
    s.name = name;
    if (name == "cube") {
        s.dims = {100, 100, 100};
        s.axis = {1.0, 1.0, 1.0};
    } else if (name == "annulus") {
        s.dims = {100, 100, 100};
        s.axis = {1.0, 0.0, 0.0};
    } else if (name == "twocube" || name == "flange") {
        s.dims = {150, 150, 150};
        s.spacingMm = {0.2, 0.2, 0.4};
        s.axis = {1.732, 0.577, 0.0};
    } else if (name == "cone" || name == "cannon") {
        s.dims = {100, 100, 100};
        s.axis = {-1.0, 1.0, 1.0};
    } else if (name == "planeedge" || name == "corner") {
        s.dims = {64, 64, 64};
        s.axis = {1.0, 2.0, 3.0};
    } else {
        throw ValueError("unknown synthetic field '" + name + "' (expected one of: " + nameList() +
                         ")");
    }
    return s;
}

void validateSynthSpec(const SynthSpec& spec) {
    const auto& names = allNames();
    if (std::find(names.begin(), names.end(), spec.name) == names.end())
        throw ValueError("unknown synthetic field '" + spec.name +
                         "' (expected one of: " + nameList() + ")");
    const std::string where = "synth " + spec.name + ": ";
    for (int d = 0; d < 3; ++d) {
        if (spec.dims[d] < kMinDims)
            throw ValueError(where + "dims must be at least " + std::to_string(kMinDims) +
                             " per axis (found " + std::to_string(spec.dims[d]) + ")");
        if (!(std::isfinite(spec.spacingMm[d]) && spec.spacingMm[d] > 0.0))
            throw ValueError(where + "spacing must be positive and finite (found " +
                             formatDouble(spec.spacingMm[d]) + ")");
    }
    const double axisNorm = toEigen(spec.axis).norm();
    if (!finite3(spec.axis) || !(axisNorm > 1e-12))
        throw ValueError(where + "axis must be a finite, non-zero vector");
    if (!(std::isfinite(spec.noise) && spec.noise >= 0.0))
        throw ValueError(where + "noise must be >= 0 and finite (found " +
                         formatDouble(spec.noise) + ")");
    if (spec.type != ScalarType::Float32 && spec.type != ScalarType::UInt16)
        throw ValueError(where + "sample type must be float or uint16 (found " +
                         scalarTypeName(spec.type) + ")");
    if (spec.name == "planeedge" &&
        !(std::isfinite(spec.edgeAngleDeg) && spec.edgeAngleDeg > 0.0 && spec.edgeAngleDeg < 180.0))
        throw ValueError(where + "edge angle must be in (0, 180) degrees (found " +
                         formatDouble(spec.edgeAngleDeg) + ")");
}

SynthFunction::SynthFunction(const SynthSpec& spec)
    : mImpl(std::make_shared<const Impl>(makeImpl(spec))) {}

double SynthFunction::fieldMm(const Vec3d& pMm) const { return mImpl->evalWorld(toEigen(pMm)).v; }

double SynthFunction::value(const Vec3d& pMm) const {
    return mImpl->stored(mImpl->evalWorld(toEigen(pMm)).v);
}

Vec3d SynthFunction::gradient(const Vec3d& pMm) const {
    const Eval e = mImpl->evalWorld(toEigen(pMm));
    const auto [slope, slopeOk] = mImpl->storedSlope(e.v);
    if (!e.ok || !slopeOk) return {0.0, 0.0, 0.0};
    return fromEigen(mImpl->frame.dirToWorld(e.g) * slope);
}

double SynthFunction::isovalue() const { return mImpl->isovalue(); }

const SynthSpec& SynthFunction::spec() const { return mImpl->spec; }

void synthesizeSlab(const SynthSpec& spec, Index z0, Index z1, void* scalarOut, float* gradOut) {
    const Impl impl = makeImpl(spec);
    if (z0 < 0 || z1 < z0 || z1 > spec.dims.z)
        throw ValueError("synth " + spec.name + ": slab [" + std::to_string(z0) + ", " +
                         std::to_string(z1) + ") is outside [0, " + std::to_string(spec.dims.z) +
                         ")");
    if (z0 == z1) return;
    if (!scalarOut) throw ValueError("synth " + spec.name + ": no output buffer for the slab");
    std::visit(
        [&](const auto& fld) {
            if (spec.type == ScalarType::UInt16)
                fillSlab(impl, fld, z0, z1, static_cast<std::uint16_t*>(scalarOut), gradOut);
            else
                fillSlab(impl, fld, z0, z1, static_cast<float*>(scalarOut), gradOut);
        },
        impl.field);
}

SynthField synthesize(const SynthSpec& spec) {
    validateSynthSpec(spec);
    GridGeometry geo;
    geo.dims = spec.dims;
    geo.spacingMm = spec.spacingMm;
    SynthField out;
    out.scalar = Volume(geo, spec.type, 1);
    out.gradient = Volume(geo, ScalarType::Float32, 3);
    synthesizeSlab(spec, 0, spec.dims.z, out.scalar.bytes(), out.gradient.data<float>());
    out.isovalue = spec.type == ScalarType::UInt16 ? kSynthUInt16Isovalue : 0.0;

    out.scalar.sourcePath = "synth:" + spec.name;
    out.scalar.isovalueHint = out.isovalue;
    auto& kv = out.scalar.keyValues;
    kv["synth"] = spec.name;
    kv["axis"] = formatDouble(spec.axis[0]) + " " + formatDouble(spec.axis[1]) + " " +
                 formatDouble(spec.axis[2]);
    kv["noise"] = formatDouble(spec.noise);
    kv["seed"] = std::to_string(spec.seed);
    if (spec.name == "planeedge") kv["edgeAngleDeg"] = formatDouble(spec.edgeAngleDeg);
    out.gradient.sourcePath = "synth:" + spec.name + ":gradient";
    out.gradient.keyValues = kv;
    out.gradient.keyValues["content"] = "analytic gradient per mm";
    return out;
}

SharpFeatures sharpFeatures(const SynthSpec& spec) {
    const auto fg = std::make_shared<const FeatureGeometry>(buildFeatures(makeImpl(spec)));
    SharpFeatures out;
    for (const V3& c : fg->corners) out.cornersMm.push_back(fromEigen(c));
    out.distanceToEdgeMm = [fg](const Vec3d& p) { return distanceToEdge(*fg, toEigen(p)); };
    out.distanceToCornerMm = [fg](const Vec3d& p) {
        double best = std::numeric_limits<double>::infinity();
        for (const V3& c : fg->corners) best = std::min(best, (toEigen(p) - c).norm());
        return best;
    };
    return out;
}

std::vector<Vec3d> edgeSamplePointsMm(const SynthSpec& spec, double stepMm) {
    if (!(std::isfinite(stepMm) && stepMm > 0.0))
        throw ValueError("synth " + spec.name + ": edge sample step must be positive (found " +
                         formatDouble(stepMm) + ")");
    const Impl impl = makeImpl(spec);
    const FeatureGeometry fg = buildFeatures(impl);
    const V3 lo = V3::Zero();
    V3 hi;
    for (int d = 0; d < 3; ++d) hi[d] = static_cast<double>(spec.dims[d] - 1) * spec.spacingMm[d];

    std::vector<Vec3d> out;
    for (const Segment& s : fg.segments) sampleSegment(s.a, s.b, stepMm, out);
    auto clipped = [&](const V3& o, const V3& d, double t0) {
        double t1 = std::numeric_limits<double>::infinity();
        if (detail::clipLineToBox(o, d, lo, hi, t0, t1)) sampleSegment(o + t0 * d, o + t1 * d, stepMm, out);
    };
    for (const Ray& r : fg.rays) clipped(r.origin, r.dir, 0.0);
    for (const Line& l : fg.lines)
        clipped(l.origin, l.dir, -std::numeric_limits<double>::infinity());
    for (const Circle& c : fg.circles) {
        // Any two unit vectors spanning the circle's plane.
        const V3 a = c.normal.unitOrthogonal();
        const V3 b = c.normal.cross(a);
        const Index n =
            std::max<Index>(8, static_cast<Index>(std::ceil(2.0 * kPi * c.radius / stepMm)));
        for (Index i = 0; i < n; ++i) {
            const double t = 2.0 * kPi * static_cast<double>(i) / static_cast<double>(n);
            out.push_back(fromEigen(c.centre + c.radius * (std::cos(t) * a + std::sin(t) * b)));
        }
    }
    return out;
}

}  // namespace sharpct
