#include "sharpct/vertex.hpp"

#include <Eigen/Geometry>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>

namespace sharpct {

namespace {

/// A = M^T M and b' = M^T b of Appendix B.
struct PlaneSystem {
    Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
    Eigen::Vector3d bp = Eigen::Vector3d::Zero();
};

PlaneSystem accumulate(const PlaneSample* samples, std::size_t count, double isovalue) {
    PlaneSystem sys;
    for (std::size_t i = 0; i < count; ++i) {
        const PlaneSample& s = samples[i];
        const Eigen::Vector3d g(s.gradient[0], s.gradient[1], s.gradient[2]);
        const Eigen::Vector3d p(s.pointMm[0], s.pointMm[1], s.pointMm[2]);
        // g.(x - p) + s = sigma  <=>  (g/|g|).x = (sigma - s + g.p)/|g|: row r = g/|g|, so
        // r r^T = w g g^T and r b = w (sigma - s + g.p) g with w = 1/|g|^2 (no square root).
        const double w = s.weight / g.squaredNorm();
        sys.a.noalias() += (w * g) * g.transpose();
        sys.bp.noalias() += (w * (isovalue - s.scalar + g.dot(p))) * g;
    }
    return sys;
}

// Smallest eps the shortcut is taken for: the margin eps * 1 % must stay far above the
// eigensolve's error on the two small eigenvalues of a nearly rank-one A (about 1e-8 trace).
constexpr double kMinShortcutEps = 1e-4;
constexpr double kShortcutMargin = 0.99;

/// Whether the eigensolve of `sys` certainly finds one large value and x within reach of q.
bool certainlySmoothAndNear(const PlaneSystem& sys, const Eigen::Vector3d& q, double eps,
                            const Vec3d& reachMm) {
    if (!(eps >= kMinShortcutEps && eps < 1.0)) return false;
    const Eigen::Matrix3d& a = sys.a;
    // m: the column of A with the largest diagonal, one power step from that axis.
    Eigen::Index j = 0;
    a.diagonal().maxCoeff(&j);
    const Eigen::Vector3d m = a.col(j);
    const double mm = m.squaredNorm();
    if (!(mm > 0.0)) return false;
    const double rayleigh = m.dot(a * m) / mm;  // <= the largest eigenvalue
    const double trace = a.trace();             // >= largest + second
    if (!(trace - rayleigh <= kShortcutMargin * eps * rayleigh)) return false;
    const double reach = std::min({reachMm[0], reachMm[1], reachMm[2]});
    return (sys.bp - a * q).norm() <= kShortcutMargin * reach * rayleigh;
}

VertexSolve solveSystem(const PlaneSystem& sys, const Eigen::Vector3d& qv, double eps) {
    VertexSolve out;
    const Eigen::Matrix3d& a = sys.a;
    const Eigen::Vector3d& bp = sys.bp;
    // A is symmetric positive semi-definite: its SVD is its eigendecomposition (U = V, the
    // singular values its eigenvalues), solved in closed form.
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
    eig.computeDirect(a);
    // Decreasing order, as the SVD's.
    const Eigen::Vector3d ev = eig.eigenvalues().reverse();
    const Eigen::Matrix3d u = eig.eigenvectors().rowwise().reverse();
    Eigen::Vector3d inv = Eigen::Vector3d::Zero();
    for (int i = 0; i < 3; ++i) {
        const double svi = std::max(ev[i], 0.0);
        out.singularValues[i] = svi;
        if (ev[0] > 0.0 && svi / ev[0] > eps) {
            inv[i] = 1.0 / svi;
            ++out.largeValues;
        }
    }
    const Eigen::Vector3d x = qv + u * inv.asDiagonal() * u.transpose() * (bp - a * qv);
    out.x = {x[0], x[1], x[2]};
    if (out.largeValues == 2) {
        Eigen::Vector3d dir = u.col(0).cross(u.col(1)).normalized();
        // A line has no sign; fix one so equal inputs give equal outputs whatever U's signs.
        Eigen::Index largest = 0;
        dir.cwiseAbs().maxCoeff(&largest);
        if (dir[largest] < 0) dir = -dir;
        out.edgeDirection = {dir[0], dir[1], dir[2]};
    }
    return out;
}

}  // namespace

SmoothCone smoothCone(double eps, const Vec3d& reachMm) {
    SmoothCone c;
    if (!(eps >= kMinShortcutEps && eps < 1.0)) return c;
    c.minCos2 = 1.0 / (1.0 + kShortcutMargin * eps);  // l1 / l0 <= 0.99 eps
    c.maxDistanceMm = kShortcutMargin * std::min({reachMm[0], reachMm[1], reachMm[2]}) * c.minCos2;
    c.usable = c.maxDistanceMm > 0.0;
    return c;
}

VertexSolve solveVertex(const PlaneSample* samples, std::size_t count, double isovalue,
                        const Vec3d& q, double eps) {
    const Eigen::Vector3d qv(q[0], q[1], q[2]);
    if (count == 0) {
        VertexSolve out;
        out.x = q;
        return out;
    }
    return solveSystem(accumulate(samples, count, isovalue), qv, eps);
}

VertexSolve solveVertexUnlessSmooth(const PlaneSample* samples, std::size_t count, double isovalue,
                                    const Vec3d& q, double eps, const Vec3d& reachMm) {
    VertexSolve out;
    out.x = q;
    if (count == 0) return out;
    const Eigen::Vector3d qv(q[0], q[1], q[2]);
    const PlaneSystem sys = accumulate(samples, count, isovalue);
    if (certainlySmoothAndNear(sys, qv, eps, reachMm)) {
        out.largeValues = 1;
        out.solved = false;
        return out;
    }
    return solveSystem(sys, qv, eps);
}

namespace {

bool insideCube(const Vec3d& x, const Vec3d& halfCubeMm) {
    return std::abs(x[0]) <= halfCubeMm[0] && std::abs(x[1]) <= halfCubeMm[1] &&
           std::abs(x[2]) <= halfCubeMm[2];
}

/// The point of the line x + t dir (dir non-zero) inside the cube |y_d| <= halfCubeMm[d]
/// nearest x, if the line meets the cube.
bool clipLineToCube(const Vec3d& x, const Vec3d& dir, const Vec3d& halfCubeMm, Vec3d& out) {
    double lo = -1e300, hi = 1e300;
    for (int d = 0; d < 3; ++d) {
        if (dir[d] == 0.0) {
            if (std::abs(x[d]) > halfCubeMm[d]) return false;
            continue;
        }
        const double a = (-halfCubeMm[d] - x[d]) / dir[d], b = (halfCubeMm[d] - x[d]) / dir[d];
        lo = std::max(lo, std::min(a, b));
        hi = std::min(hi, std::max(a, b));
    }
    if (lo > hi) return false;
    const double t = std::clamp(0.0, lo, hi);
    for (int d = 0; d < 3; ++d)
        out[d] = std::clamp(x[d] + t * dir[d], -halfCubeMm[d], halfCubeMm[d]);  // rounding
    return true;
}

/// Signed distance (mm) of x from the plane g.(x - p) + s = sigma, positive where g points.
double planeDistance(const PlaneSample& s, const Vec3d& x, double isovalue) {
    const Vec3d& g = s.gradient;
    const double r = g[0] * (x[0] - s.pointMm[0]) + g[1] * (x[1] - s.pointMm[1]) +
                     g[2] * (x[2] - s.pointMm[2]) + s.scalar - isovalue;
    return r / std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
}

/// q moved onto the plane nearest it, with that plane's outward normal (towards lower values).
MeshPlacement ontoNearestPlane(const PlaneSample* planes, std::size_t count, double isovalue, const Vec3d& q) {
    std::size_t best = 0;
    double bestDistance2 = 1e300;
    for (std::size_t i = 0; i < count; ++i) {
        const Vec3d& g = planes[i].gradient;
        const double r = g[0] * (q[0] - planes[i].pointMm[0]) + g[1] * (q[1] - planes[i].pointMm[1]) +
                         g[2] * (q[2] - planes[i].pointMm[2]) + planes[i].scalar - isovalue;
        const double d2 = r * r / (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
        if (d2 < bestDistance2) {
            bestDistance2 = d2;
            best = i;
        }
    }
    const Vec3d& g = planes[best].gradient;
    const double gl = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
    const double d = planeDistance(planes[best], q, isovalue);
    return {{q[0] - d * g[0] / gl, q[1] - d * g[1] / gl, q[2] - d * g[2] / gl},
            VertexType::Smooth,
            {-g[0] / gl, -g[1] / gl, -g[2] / gl}};
}

}  // namespace

MeshPlacement placeForMesh(const PlaneSample* planes, std::size_t count, double isovalue,
                           const Vec3d& q, const Vec3d* crossings, std::size_t crossingCount,
                           const Vec3d& halfCubeMm, const Vec3d& x, VertexType type,
                           const Vec3d& direction, double eps, double ownToleranceMm,
                           std::vector<PlaneSample>& own) {
    if (count == 0) return {x, type, {}};
    if (type == VertexType::Smooth) return ontoNearestPlane(planes, count, isovalue, q);
    if (insideCube(x, halfCubeMm)) return {x, type, {}};
    Vec3d clipped;
    if (type == VertexType::Edge && clipLineToCube(x, direction, halfCubeMm, clipped))
        return {clipped, type, {}};
    const auto distance = [&](const PlaneSample& s, const Vec3d& at) { return planeDistance(s, at, isovalue); };
    // Each plane's distance to the nearest crossing; the cube's own planes are those within
    // the tolerance of the least such distance.
    std::vector<double> near(count, 1e300);
    double least = 1e300;
    for (std::size_t i = 0; i < count; ++i) {
        for (std::size_t k = 0; k < crossingCount; ++k)
            near[i] = std::min(near[i], std::abs(distance(planes[i], crossings[k])));
        least = std::min(least, near[i]);
    }
    own.clear();
    for (std::size_t i = 0; i < count; ++i)
        if (near[i] <= least + ownToleranceMm) own.push_back(planes[i]);
    const VertexSolve s = solveVertex(own.data(), own.size(), isovalue, q, eps);
    if (s.largeValues >= 2 && insideCube(s.x, halfCubeMm))
        return {s.x, static_cast<VertexType>(std::min(s.largeValues, static_cast<int>(type))), {}};
    if (s.largeValues == 2 && clipLineToCube(s.x, s.edgeDirection, halfCubeMm, clipped))
        return {clipped, VertexType::Edge, {}};
    return ontoNearestPlane(planes, count, isovalue, q);
}

}  // namespace sharpct
