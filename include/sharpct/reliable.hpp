/// @file reliable.hpp
/// @brief Reliable gradients: Algorithms 1, 2, 5 (FINDRELIABLE with DOESORTHMATCHA/B,
///        Section 3.3-3.4), 6 (EXTENDRELIABLE, Section 3.5) and 7 (RELIGRAD, Section 3.6).
///
/// All angle tests compare cosines (no trigonometry per vertex). A collinear sequence
/// (v, v', v'', v''') that leaves the grid or meets an undefined gradient fails the test that
/// needs it. Neighbour sets: v' = v +- e_d is *orthogonal* (N_O) when the angle between the
/// unit gradient n_v and the physical direction +-e_d is below the tangent angle (default 20),
/// else *tangent* (N_T). Both neighbours on one axis share a set.
#pragma once

#include "sharpct/brick.hpp"
#include "sharpct/gradient.hpp"

#include <cmath>
#include <cstdint>

namespace sharpct {

/// How FINDRELIABLE decides.
enum class ReliabilityModel {
    Paper,      ///< Algorithm 5 (FINDRELIABLE with DOESORTHMATCHA/B)
    Curvature,  ///< smooth surface: neighbours' normals within a curvature bound (CT)
};

/// Parameters of RELIGRAD. Angles in degrees; defaults are the paper's (Section 7.6).
struct ReliableParams {
    double alpha1Deg = 5.0;        ///< agreement of two gradients (DOESORTHMATCHA/B)
    double alpha2Deg = 20.0;       ///< error of a predicted gradient (phi, phi2 tests)
    double tangentAngleDeg = 20.0; ///< N_T / N_O split
    int extendIterations = 2;      ///< numIter of EXTENDRELIABLE
    ReliabilityModel model = ReliabilityModel::Paper;
    /// Curvature model: the normal at v + k e_d must be within alpha0 + k h_d / R of v's for
    /// k = 1 .. K_d on every axis, both ways (h_d the spacing, R the radius in units of the
    /// smallest spacing h). K_d = ceil(curvatureSteps h / h_d), at least 1: the same reach
    /// along every axis.
    double curvatureRadiusVoxels = 4.0;
    double alpha0Deg = 3.0;
    int curvatureSteps = 2;
};

inline double dot(const Vec3d& a, const Vec3d& b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
inline Vec3d toVec3d(const Vec3f& v) { return {v[0], v[1], v[2]}; }

/// phi(n, n') = 2 (n.n') n' - n: the unit vector predicted by n and n' (Section 3.3).
inline Vec3d phi(const Vec3d& n, const Vec3d& np) {
    const double d = 2.0 * dot(n, np);
    return {d * np[0] - n[0], d * np[1] - n[1], d * np[2] - n[2]};
}

/// phi_2(n, n') = phi(n', phi(n, n')): the prediction two steps past n' (Lemma 5).
inline Vec3d phi2(const Vec3d& n, const Vec3d& np) { return phi(np, phi(n, np)); }

/// Cosine of the angle between a and b (neither zero).
inline double cosAngle(const Vec3d& a, const Vec3d& b) {
    return dot(a, b) / std::sqrt(dot(a, a) * dot(b, b));
}

/// cosAngle(a, b) >= c, without the square root and the division: the comparison the
/// reliability tests make millions of times (a, b non-zero).
inline bool cosAtLeast(const Vec3d& a, const Vec3d& b, double c) {
    const double d = dot(a, b);
    const double rhs = c * c * dot(a, a) * dot(b, b);
    return c >= 0.0 ? (d >= 0.0 && d * d >= rhs) : (d >= 0.0 || d * d <= rhs);
}

/// cosAngle(a, b) > c, as cosAtLeast.
inline bool cosAbove(const Vec3d& a, const Vec3d& b, double c) {
    const double d = dot(a, b);
    const double rhs = c * c * dot(a, a) * dot(b, b);
    return c >= 0.0 ? (d > 0.0 && d * d > rhs) : (d >= 0.0 || d * d < rhs);
}

/// Angle between a and b in degrees, accurate near 0 and 180 (atan2 of |a x b| and a.b).
double angleDeg(const Vec3d& a, const Vec3d& b);

/// Which per-vertex test marks a gradient reliable.
enum class ReliabilityTest {
    Algorithm1,   ///< phi test over all of N(v) (Algorithm 1)
    Algorithm2,   ///< phi and phi2 tests over all of N(v) (Algorithm 2)
    FindReliable, ///< Algorithm 5: tangent tests + DOESORTHMATCHA or DOESORTHMATCHB
};

/// Marks (1 reliable, 0 not) on `outBox` from a gradient field covering outBox grown by 3
/// (clipped to the grid). Cost: at most 18 neighbour reads per vertex.
BoxArray<std::uint8_t> findReliable(const GradientField& gradients, const GridGeometry& geom,
                                    const Box& outBox, const ReliableParams& params,
                                    ReliabilityTest test = ReliabilityTest::FindReliable);

/// As findReliable, writing into `out` (which must cover outBox; may be a z-ring). With a band
/// (band.hpp), only the vertices of each row's span for `radius` are tested; the rest are
/// marked 0.
void findReliableInto(const GradientField& gradients, const GridGeometry& geom, const Box& outBox,
                      const ReliableParams& params, ReliabilityTest test,
                      BoxArray<std::uint8_t>& out, const BandSpans* band = nullptr,
                      int radius = 0);

/// One iteration of EXTENDRELIABLE on `outBox`: reads only `previous` marks (covering outBox
/// grown by 3, clipped to the grid), so the result does not depend on visiting order.
BoxArray<std::uint8_t> extendReliableOnce(const GradientField& gradients,
                                          const BoxArray<std::uint8_t>& previous,
                                          const GridGeometry& geom, const Box& outBox,
                                          const ReliableParams& params);

/// As extendReliableOnce, writing into `out` (covering outBox; never the same array as
/// previous). With a band, vertices outside each row's span for `radius` are marked 0.
void extendReliableOnceInto(const GradientField& gradients, const BoxArray<std::uint8_t>& previous,
                            const GridGeometry& geom, const Box& outBox,
                            const ReliableParams& params, BoxArray<std::uint8_t>& out,
                            const BandSpans* band = nullptr, int radius = 0);

/// RELIGRAD (Algorithm 7) on a gradient field covering the whole grid.
struct ReligradResult {
    BoxArray<std::uint8_t> findReliable; ///< after FINDRELIABLE
    BoxArray<std::uint8_t> reliable;     ///< after EXTENDRELIABLE
};
ReligradResult religrad(const GradientField& gradients, const GridGeometry& geom,
                        const ReliableParams& params);

}  // namespace sharpct
