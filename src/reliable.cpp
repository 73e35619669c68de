#include "sharpct/reliable.hpp"

#include <cmath>

namespace sharpct {

namespace {

constexpr double kPi = 3.14159265358979323846;

double cosDeg(double deg) { return std::cos(deg * kPi / 180.0); }

/// Reads unit gradients along collinear sequences, failing cleanly off-grid or on undefined
/// gradients. Grid bounds, not box bounds, decide: a brick's halo must hold every vertex a
/// sequence can reach, so results do not depend on the brick.
class SequenceReader {
public:
    SequenceReader(const GradientField& g, const GridGeometry& geom) : mG(g), mDims(geom.dims) {}

    /// Unit gradient at p + k*step*e_d if it is in the grid and defined.
    bool normalAt(const Index3& p, int d, int step, Index k, Vec3d& out) const {
        Index3 q = p;
        q[d] += step * k;
        if (q[d] < 0 || q[d] >= mDims[d]) return false;
        if (!mG.defined(q)) return false;
        out = toVec3d(mG.normal(q));
        return true;
    }
    bool insideGrid(const Index3& p, int d, int step, Index k) const {
        const Index c = p[d] + step * k;
        return c >= 0 && c < mDims[d];
    }

private:
    const GradientField& mG;
    Index3 mDims;
};

struct Thresholds {
    double cosAlpha1, cosAlpha2, cosTangent;
    explicit Thresholds(const ReliableParams& p)
        : cosAlpha1(cosDeg(p.alpha1Deg)),
          cosAlpha2(cosDeg(p.alpha2Deg)),
          cosTangent(cosDeg(p.tangentAngleDeg)) {}
};

/// v' = v +- e_d is in N_O(v) iff angle(n, +-e_d) < tangent angle, i.e. |n_d| > cos(angle).
inline bool orthogonalAxis(const Vec3d& n, int d, double cosTangent) {
    return std::fabs(n[d]) > cosTangent;
}

bool algorithm5(const SequenceReader& r, const Index3& v, const Vec3d& n, const Thresholds& t) {
    bool orth[3];
    for (int d = 0; d < 3; ++d) orth[d] = orthogonalAxis(n, d, t.cosTangent);

    // Lines 1-5: every tangent neighbour must predict n within alpha2 (phi and phi2).
    for (int d = 0; d < 3; ++d) {
        if (orth[d]) continue;
        for (int step : {-1, 1}) {
            Vec3d n1{}, n2{}, n3{};
            if (!r.normalAt(v, d, step, 1, n1) || !r.normalAt(v, d, step, 2, n2) ||
                !r.normalAt(v, d, step, 3, n3))
                return false;
            if (cosAngle(n, phi(n2, n1)) < t.cosAlpha2) return false;
            if (cosAngle(n, phi2(n3, n2)) < t.cosAlpha2) return false;
        }
    }

    // DOESORTHMATCHA (Algorithm 3): every orthogonal neighbour matches by prediction or by
    // direct agreement of v' and v''. True when N_O is empty.
    bool matchA = true;
    for (int d = 0; d < 3 && matchA; ++d) {
        if (!orth[d]) continue;
        for (int step : {-1, 1}) {
            Vec3d n1{}, n2{}, n3{};
            const bool have1 = r.normalAt(v, d, step, 1, n1);
            const bool have2 = have1 && r.normalAt(v, d, step, 2, n2);
            const bool have3 = have2 && r.normalAt(v, d, step, 3, n3);
            bool match = false;
            if (have3 && cosAngle(n, phi(n2, n1)) >= t.cosAlpha2 &&
                cosAngle(n, phi2(n3, n2)) >= t.cosAlpha2)
                match = true;
            if (have2 && cosAngle(n, n1) >= t.cosAlpha1 && cosAngle(n, n2) >= t.cosAlpha1)
                match = true;
            if (!match) {
                matchA = false;
                break;
            }
        }
    }
    if (matchA) return true;

    // DOESORTHMATCHB (Algorithm 4): one orthogonal neighbour v' that has v in its own N_O
    // (so it truly points along the axis) and agrees with n within alpha1.
    for (int d = 0; d < 3; ++d) {
        if (!orth[d]) continue;
        for (int step : {-1, 1}) {
            Vec3d n1{};
            if (!r.normalAt(v, d, step, 1, n1)) continue;
            if (orthogonalAxis(n1, d, t.cosTangent) && cosAngle(n, n1) >= t.cosAlpha1)
                return true;
        }
    }
    return false;
}

/// Algorithms 1 and 2: all six neighbours predict n (phi; and phi2 for Algorithm 2).
bool algorithm12(const SequenceReader& r, const Index3& v, const Vec3d& n, const Thresholds& t,
                 bool usePhi2) {
    for (int d = 0; d < 3; ++d) {
        for (int step : {-1, 1}) {
            Vec3d n1{}, n2{}, n3{};
            if (!r.normalAt(v, d, step, 1, n1) || !r.normalAt(v, d, step, 2, n2)) return false;
            if (cosAngle(n, phi(n2, n1)) < t.cosAlpha2) return false;
            if (usePhi2) {
                if (!r.normalAt(v, d, step, 3, n3)) return false;
                if (cosAngle(n, phi2(n3, n2)) < t.cosAlpha2) return false;
            }
        }
    }
    return true;
}

}  // namespace

double angleDeg(const Vec3d& a, const Vec3d& b) {
    const Vec3d c{a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
    return std::atan2(std::sqrt(dot(c, c)), dot(a, b)) * 180.0 / kPi;
}

BoxArray<std::uint8_t> findReliable(const GradientField& gradients, const GridGeometry& geom,
                                    const Box& outBox, const ReliableParams& params,
                                    ReliabilityTest test) {
    BoxArray<std::uint8_t> marks(outBox, 0);
    findReliableInto(gradients, geom, outBox, params, test, marks);
    return marks;
}

void findReliableInto(const GradientField& gradients, const GridGeometry& geom, const Box& outBox,
                      const ReliableParams& params, ReliabilityTest test,
                      BoxArray<std::uint8_t>& marks, const BoxArray<std::uint8_t>* band,
                      int radius) {
    SHARPCT_ASSERT(gradients.box().contains(outBox.expanded(3).intersect(geom.vertexBox())));
    const SequenceReader reader(gradients, geom);
    const Thresholds t(params);
    forEach(outBox, [&](const Index3& v) {
        marks(v) = 0;
        if (band && (*band)(v) > radius) return;
        if (!gradients.defined(v)) return;
        const Vec3d n = toVec3d(gradients.normal(v));
        bool ok = false;
        switch (test) {
            case ReliabilityTest::Algorithm1: ok = algorithm12(reader, v, n, t, false); break;
            case ReliabilityTest::Algorithm2: ok = algorithm12(reader, v, n, t, true); break;
            case ReliabilityTest::FindReliable: ok = algorithm5(reader, v, n, t); break;
        }
        marks(v) = ok ? 1 : 0;
    });
}

BoxArray<std::uint8_t> extendReliableOnce(const GradientField& gradients,
                                          const BoxArray<std::uint8_t>& previous,
                                          const GridGeometry& geom, const Box& outBox,
                                          const ReliableParams& params) {
    BoxArray<std::uint8_t> marks(outBox, 0);
    extendReliableOnceInto(gradients, previous, geom, outBox, params, marks);
    return marks;
}

void extendReliableOnceInto(const GradientField& gradients, const BoxArray<std::uint8_t>& previous,
                            const GridGeometry& geom, const Box& outBox,
                            const ReliableParams& params, BoxArray<std::uint8_t>& marks,
                            const BoxArray<std::uint8_t>* band, int radius) {
    SHARPCT_ASSERT(previous.box().contains(outBox.expanded(3).intersect(geom.vertexBox())));
    const SequenceReader reader(gradients, geom);
    const Thresholds t(params);
    auto reliableAt = [&](const Index3& v, int d, int step, Index k) {
        Index3 q = v;
        q[d] += step * k;
        return reader.insideGrid(v, d, step, k) && previous(q) != 0;
    };
    forEach(outBox, [&](const Index3& v) {
        if (band && (*band)(v) > radius) {
            marks(v) = 0;
            return;
        }
        marks(v) = previous(v) ? 1 : 0;
        if (marks(v)) return;
        if (!gradients.defined(v)) return;
        const Vec3d n = toVec3d(gradients.normal(v));
        for (int d = 0; d < 3; ++d) {
            if (orthogonalAxis(n, d, t.cosTangent)) continue;  // only v' in N_T(v)
            for (int step : {-1, 1}) {
                if (!reliableAt(v, d, step, 1) || !reliableAt(v, d, step, 2) ||
                    !reliableAt(v, d, step, 3))
                    continue;
                Vec3d n1{}, n2{}, n3{};
                reader.normalAt(v, d, step, 1, n1);
                reader.normalAt(v, d, step, 2, n2);
                reader.normalAt(v, d, step, 3, n3);
                // Strict inequalities, as Algorithm 6 line 7.
                if (cosAngle(n, phi(n2, n1)) > t.cosAlpha2 &&
                    cosAngle(n, phi2(n3, n2)) > t.cosAlpha2) {
                    marks(v) = 1;
                    return;
                }
            }
        }
    });
}

ReligradResult religrad(const GradientField& gradients, const GridGeometry& geom,
                        const ReliableParams& params) {
    const Box all = geom.vertexBox();
    ReligradResult r;
    r.findReliable = findReliable(gradients, geom, all, params);
    r.reliable = r.findReliable;
    for (int k = 0; k < params.extendIterations; ++k)
        r.reliable = extendReliableOnce(gradients, r.reliable, geom, all, params);
    return r;
}

}  // namespace sharpct
