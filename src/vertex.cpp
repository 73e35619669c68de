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

}  // namespace sharpct
