#include "sharpct/reliable.hpp"
#include "sharpct/detail/row_scan.hpp"

#include <algorithm>
#include <cmath>

namespace sharpct {

namespace {

constexpr double kPi = 3.14159265358979323846;

double cosDeg(double deg) { return std::cos(deg * kPi / 180.0); }

/// Reads unit gradients along collinear sequences, failing cleanly off-grid or on undefined
/// gradients. Grid bounds, not box bounds, decide: a brick's halo must hold every vertex a
/// sequence can reach, so results do not depend on the brick. Works one grid row (y, z) at a
/// time: pointers to the 3 rows on either side along y and z (in the ring arrays) are set up
/// once per row, so a neighbour read is an index, not a ring offset computation.
class RowReader {
public:
    RowReader(const GradientField& g, const GridGeometry& geom) : mG(g), mDims(geom.dims) {}

    /// Prepare row (y, z) of the box starting at x0.
    void setRow(Index x0, Index y, Index z) {
        mX0 = x0;
        for (Index k = -3; k <= 3; ++k) {
            const bool yIn = y + k >= 0 && y + k < mDims.y, zIn = z + k >= 0 && z + k < mDims.z;
            mFlags[1][k + 3] = yIn ? mG.flags.data() + mG.flags.offset({x0, y + k, z}) : nullptr;
            mNormals[1][k + 3] = yIn ? mG.normal.data() + mG.normal.offset({x0, y + k, z}) : nullptr;
            mFlags[2][k + 3] = zIn ? mG.flags.data() + mG.flags.offset({x0, y, z + k}) : nullptr;
            mNormals[2][k + 3] = zIn ? mG.normal.data() + mG.normal.offset({x0, y, z + k}) : nullptr;
        }
        mFlags[0][3] = mFlags[1][3];
        mNormals[0][3] = mNormals[1][3];
    }
    std::uint8_t flags(const Index3& v) const { return mFlags[0][3][v.x - mX0]; }
    const Vec3f& normal(const Index3& v) const { return mNormals[0][3][v.x - mX0]; }

    /// Unit gradient at v + k*step*e_d (v on the current row) if in the grid and defined.
    bool normalAt(const Index3& v, int d, int step, Index k, Vec3d& out) const {
        const Index kk = step * k;
        Index i = v.x - mX0;
        const std::uint8_t* f;
        const Vec3f* n;
        if (d == 0) {
            if (v.x + kk < 0 || v.x + kk >= mDims.x) return false;
            i += kk;
            f = mFlags[0][3];
            n = mNormals[0][3];
        } else {
            f = mFlags[d][kk + 3];
            if (!f) return false;
            n = mNormals[d][kk + 3];
        }
        if (!(f[i] & kGradientDefined)) return false;
        out = toVec3d(n[i]);
        return true;
    }

private:
    const GradientField& mG;
    Index3 mDims;
    Index mX0 = 0;
    const std::uint8_t* mFlags[3][7] = {};
    const Vec3f* mNormals[3][7] = {};
};

/// Row pointers into a marks (ring) array, as RowReader.
class MarkRows {
public:
    MarkRows(const BoxArray<std::uint8_t>& m, const GridGeometry& geom) : mM(m), mDims(geom.dims) {}
    void setRow(Index x0, Index y, Index z) {
        mX0 = x0;
        for (Index k = -3; k <= 3; ++k) {
            mRows[1][k + 3] = y + k >= 0 && y + k < mDims.y ? mM.data() + mM.offset({x0, y + k, z}) : nullptr;
            mRows[2][k + 3] = z + k >= 0 && z + k < mDims.z ? mM.data() + mM.offset({x0, y, z + k}) : nullptr;
        }
        mRows[0][3] = mRows[1][3];
    }
    std::uint8_t at(const Index3& v) const { return mRows[0][3][v.x - mX0]; }
    /// Whether any mark is set within reach of the row's vertices x0 .. x1-1: the row itself
    /// +-3 along x, and the rows +-1..3 along y and z. If not, no vertex can become reliable.
    bool anyWithinReach(Index x0, Index x1) const {
        const Index lo = std::max<Index>(0, x0 - 3), hi = std::min<Index>(mDims.x, x1 + 3);
        std::uint8_t any = detail::rowOr(mRows[0][3] + (lo - mX0), hi - lo);
        for (int d = 1; d <= 2; ++d)
            for (int k = 0; k < 7; ++k) {
                const std::uint8_t* r = mRows[d][k];
                if (!r || k == 3) continue;
                any = static_cast<std::uint8_t>(any | detail::rowOr(r + (x0 - mX0), x1 - x0));
            }
        return any != 0;
    }
    /// Mark at v + k*step*e_d, false outside the grid.
    bool reliableAt(const Index3& v, int d, int step, Index k) const {
        const Index kk = step * k;
        if (d == 0) {
            if (v.x + kk < 0 || v.x + kk >= mDims.x) return false;
            return mRows[0][3][v.x - mX0 + kk] != 0;
        }
        const std::uint8_t* r = mRows[d][kk + 3];
        return r && r[v.x - mX0] != 0;
    }

private:
    const BoxArray<std::uint8_t>& mM;
    Index3 mDims;
    Index mX0 = 0;
    const std::uint8_t* mRows[3][7] = {};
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

template <class Reader>
bool algorithm5(const Reader& r, const Index3& v, const Vec3d& n, const Thresholds& t) {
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
            if (!cosAtLeast(n, phi(n2, n1), t.cosAlpha2)) return false;
            if (!cosAtLeast(n, phi2(n3, n2), t.cosAlpha2)) return false;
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
            if (have3 && cosAtLeast(n, phi(n2, n1), t.cosAlpha2) &&
                cosAtLeast(n, phi2(n3, n2), t.cosAlpha2))
                match = true;
            if (have2 && cosAtLeast(n, n1, t.cosAlpha1) && cosAtLeast(n, n2, t.cosAlpha1))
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
            if (orthogonalAxis(n1, d, t.cosTangent) && cosAtLeast(n, n1, t.cosAlpha1))
                return true;
        }
    }
    return false;
}

/// Algorithms 1 and 2: all six neighbours predict n (phi; and phi2 for Algorithm 2).
template <class Reader>
bool algorithm12(const Reader& r, const Index3& v, const Vec3d& n, const Thresholds& t,
                 bool usePhi2) {
    for (int d = 0; d < 3; ++d) {
        for (int step : {-1, 1}) {
            Vec3d n1{}, n2{}, n3{};
            if (!r.normalAt(v, d, step, 1, n1) || !r.normalAt(v, d, step, 2, n2)) return false;
            if (!cosAtLeast(n, phi(n2, n1), t.cosAlpha2)) return false;
            if (usePhi2) {
                if (!r.normalAt(v, d, step, 3, n3)) return false;
                if (!cosAtLeast(n, phi2(n3, n2), t.cosAlpha2)) return false;
            }
        }
    }
    return true;
}

/// Algorithm 6, lines 4-9: a tangent neighbour sequence of previously reliable vertices that
/// predicts n within alpha2 (strict inequalities, as line 7).
bool extendsTo(const RowReader& r, const MarkRows& prev, const Index3& v, const Vec3d& n,
               const Thresholds& t) {
    for (int d = 0; d < 3; ++d) {
        if (orthogonalAxis(n, d, t.cosTangent)) continue;  // only v' in N_T(v)
        for (int step : {-1, 1}) {
            if (!prev.reliableAt(v, d, step, 1) || !prev.reliableAt(v, d, step, 2) ||
                !prev.reliableAt(v, d, step, 3))
                continue;
            Vec3d n1{}, n2{}, n3{};
            r.normalAt(v, d, step, 1, n1);
            r.normalAt(v, d, step, 2, n2);
            r.normalAt(v, d, step, 3, n3);
            if (cosAbove(n, phi(n2, n1), t.cosAlpha2) && cosAbove(n, phi2(n3, n2), t.cosAlpha2))
                return true;
        }
    }
    return false;
}

/// Calls row(y, z, out, near) for every row of `box` with a vertex within `radius` of the
/// isosurface (every row without a band); rows with none, or for which row() returns false
/// (nothing can be marked), get all-zero marks.
template <class RowFn>
void forEachBandRow(const Box& box, BoxArray<std::uint8_t>& marks,
                    const BoxArray<std::uint8_t>* band, int radius, RowFn&& row) {
    const Index w = box.hi.x - box.lo.x;
    for (Index z = box.lo.z; z < box.hi.z; ++z)
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            std::uint8_t* out = marks.data() + marks.offset({box.lo.x, y, z});
            const std::uint8_t* near = band ? band->data() + band->offset({box.lo.x, y, z}) : nullptr;
            const bool inBand = !near || detail::rowMin(near, w) <= radius;
            if (!inBand || !row(y, z, out, near)) std::fill_n(out, w, std::uint8_t{0});
        }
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
    RowReader reader(gradients, geom);
    const Thresholds t(params);
    forEachBandRow(outBox, marks, band, radius, [&](Index y, Index z, std::uint8_t* out,
                                                    const std::uint8_t* near) {
        reader.setRow(outBox.lo.x, y, z);
        for (Index x = outBox.lo.x; x < outBox.hi.x; ++x) {
            const Index3 v{x, y, z};
            std::uint8_t& m = out[x - outBox.lo.x];
            m = 0;
            if (near && near[x - outBox.lo.x] > radius) continue;
            if (!(reader.flags(v) & kGradientDefined)) continue;
            const Vec3d n = toVec3d(reader.normal(v));
            bool ok = false;
            switch (test) {
                case ReliabilityTest::Algorithm1: ok = algorithm12(reader, v, n, t, false); break;
                case ReliabilityTest::Algorithm2: ok = algorithm12(reader, v, n, t, true); break;
                case ReliabilityTest::FindReliable: ok = algorithm5(reader, v, n, t); break;
            }
            m = ok ? 1 : 0;
        }
        return true;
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
    RowReader reader(gradients, geom);
    MarkRows prev(previous, geom);
    const Thresholds t(params);
    forEachBandRow(outBox, marks, band, radius, [&](Index y, Index z, std::uint8_t* out,
                                                    const std::uint8_t* near) {
        prev.setRow(outBox.lo.x, y, z);
        if (!prev.anyWithinReach(outBox.lo.x, outBox.hi.x)) return false;  // common in noise
        reader.setRow(outBox.lo.x, y, z);
        for (Index x = outBox.lo.x; x < outBox.hi.x; ++x) {
            const Index3 v{x, y, z};
            std::uint8_t& m = out[x - outBox.lo.x];
            if (near && near[x - outBox.lo.x] > radius) {
                m = 0;
                continue;
            }
            m = prev.at(v) ? 1 : 0;
            if (m) continue;
            if (!(reader.flags(v) & kGradientDefined)) continue;
            const Vec3d n = toVec3d(reader.normal(v));
            m = extendsTo(reader, prev, v, n, t) ? 1 : 0;
        }
        return true;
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
