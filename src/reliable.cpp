#include "sharpct/reliable.hpp"

#include "sharpct/band.hpp"
#include "sharpct/detail/row_scan.hpp"
#include "sharpct/detail/vector_clones.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <vector>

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
            set(1, k, yIn, {x0, y + k, z});
            set(2, k, zIn, {x0, y, z + k});
        }
        mFlags[0][3] = mFlags[1][3];
        for (int c = 0; c < 3; ++c) mNormals[0][3][c] = mNormals[1][3][c];
    }
    std::uint8_t flags(const Index3& v) const { return mFlags[0][3][v.x - mX0]; }
    Vec3d normal(const Index3& v) const { return at(mNormals[0][3], v.x - mX0); }
    /// Row pointers (set by setRow): flags and normal components of the row k = -3..3 steps
    /// along axis d (1: y, 2: z; k = 0 is the row itself); null outside the grid.
    const std::uint8_t* flagRow(int d, Index k) const { return mFlags[d][k + 3]; }
    const float* const* normalRow(int d, Index k) const { return mNormals[d][k + 3]; }

    /// Unit gradient at v + k*step*e_d (v on the current row) if in the grid and defined.
    bool normalAt(const Index3& v, int d, int step, Index k, Vec3d& out) const {
        const Index kk = step * k;
        Index i = v.x - mX0;
        const std::uint8_t* f;
        const float* const* n;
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
        out = at(n, i);
        return true;
    }

private:
    static Vec3d at(const float* const* n, Index i) { return {n[0][i], n[1][i], n[2][i]}; }
    void set(int d, Index k, bool inGrid, const Index3& p) {
        mFlags[d][k + 3] = inGrid ? mG.flags.data() + mG.flags.offset(p) : nullptr;
        for (int c = 0; c < 3; ++c)
            mNormals[d][k + 3][c] = inGrid ? mG.normal.rowPointer(c, p) : nullptr;
    }

    const GradientField& mG;
    Index3 mDims;
    Index mX0 = 0;
    const std::uint8_t* mFlags[3][7] = {};
    const float* mNormals[3][7][3] = {};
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
    /// The row k = -3..3 steps along axis d (1: y, 2: z; k = 0 the row itself), from x0;
    /// null outside the grid.
    const std::uint8_t* row(int d, Index k) const { return k == 0 ? mRows[0][3] : mRows[d][k + 3]; }
    /// Whether any mark is set within reach of the row's vertices x0 .. x1-1: the row itself
    /// +-3 along x, and the rows +-1..3 along y and z. If not, no vertex can become reliable.
    bool anyWithinReach(Index x0, Index x1) const {
        // Row by row, stopping at the first mark: in clean data the row itself has one.
        const Index lo = std::max<Index>(0, x0 - 3), hi = std::min<Index>(mDims.x, x1 + 3);
        if (detail::rowOr(mRows[0][3] + (lo - mX0), hi - lo)) return true;
        for (int d = 1; d <= 2; ++d)
            for (int k = 0; k < 7; ++k) {
                const std::uint8_t* r = mRows[d][k];
                if (r && k != 3 && detail::rowOr(r + (x0 - mX0), x1 - x0)) return true;
            }
        return false;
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

/// The curvature model's cosine bounds, per axis and step (index k - 1), as floats: the model
/// is defined by the float kernel below (no double path), so every caller gives its bits.
/// Axis d compares steps 1 .. axisSteps[d]: the fewest steps of h_d that reach curvatureSteps
/// smallest spacings, so the test spans the same distance along every axis (on a z twice as
/// coarse, one step: two would reject a band twice as wide across every crease).
struct CurvatureBounds {
    float cosBound[3][3] = {};
    int steps = 0;  ///< the most on any axis (the finest)
    int axisSteps[3] = {};
    CurvatureBounds(const ReliableParams& p, const GridGeometry& geom) : steps(std::clamp(p.curvatureSteps, 1, 3)) {
        const double h = std::min({geom.spacingMm[0], geom.spacingMm[1], geom.spacingMm[2]});
        for (int d = 0; d < 3; ++d) {
            const double reach = steps * h / geom.spacingMm[static_cast<std::size_t>(d)];
            axisSteps[d] = std::clamp(static_cast<int>(std::ceil(reach - 1e-9)), 1, steps);
        }
        for (int d = 0; d < 3; ++d)
            for (int k = 1; k <= steps; ++k) {
                const double step = geom.spacingMm[static_cast<std::size_t>(d)] / h;
                const double rad = p.alpha0Deg * kPi / 180.0 + k * step / p.curvatureRadiusVoxels;
                cosBound[d][k - 1] = static_cast<float>(std::cos(std::min(rad, kPi / 2)));
            }
    }
};

/// marks[i] &= neighbour i defined and n(i).m(i) >= bound, over a run of w vertices (normals a
/// component at a time, unit to float precision). The one expression of the curvature test:
/// the float products in this order, no contraction, the same bits in every clone.
SHARPCT_VECTOR_CLONES void curvatureAnd(Index w, const float* __restrict n0, const float* __restrict n1,
                                        const float* __restrict n2, const float* __restrict m0,
                                        const float* __restrict m1, const float* __restrict m2,
                                        const std::uint8_t* __restrict flags, float bound,
                                        std::uint8_t* __restrict marks) {
    for (Index i = 0; i < w; ++i) {
        const float d = n0[i] * m0[i] + n1[i] * m1[i] + n2[i] * m2[i];
        marks[i] = static_cast<std::uint8_t>(marks[i] & flags[i] & kGradientDefined & (d >= bound));
    }
}

/// The curvature model on vertices [x0, x1) of the reader's row (offsets from the row's x0
/// = rowX0): a vertex is reliable when its normal and those of the vertices 1 .. axisSteps[d]
/// away along every axis d, both ways, are defined, each within the bound for its axis and
/// step of its own (a smooth surface of radius >= R, with noise). A sequence leaving the grid
/// fails.
void boundedCurvatureRun(const RowReader& r, Index rowX0, Index x0, Index x1, Index nx,
                         const CurvatureBounds& b, std::uint8_t* marks) {
    const Index steps = b.axisSteps[0];
    // Vertices with every x neighbour inside the grid; the others fail.
    const Index v0 = std::clamp<Index>(steps - rowX0, x0, x1), v1 = std::clamp<Index>(nx - steps - rowX0, v0, x1);
    std::fill(marks + x0, marks + v0, std::uint8_t{0});
    std::fill(marks + v1, marks + x1, std::uint8_t{0});
    if (v1 <= v0) return;
    const Index w = v1 - v0;
    const float* const* self = r.normalRow(0, 0);
    const std::uint8_t* selfFlags = r.flagRow(0, 0);
    for (Index i = v0; i < v1; ++i) marks[i] = selfFlags[i] & kGradientDefined;
    const float* n[3] = {self[0] + v0, self[1] + v0, self[2] + v0};
    for (int d = 0; d < 3; ++d)
        for (Index k = 1; k <= b.axisSteps[d]; ++k)
            for (const Index sign : {-1, 1}) {
                const Index step = sign * k;
                const float* const* row = d == 0 ? self : r.normalRow(d, step);
                const std::uint8_t* rowFlags = d == 0 ? selfFlags : r.flagRow(d, step);
                if (!rowFlags) {  // beyond the grid's y or z faces
                    std::fill(marks + v0, marks + v1, std::uint8_t{0});
                    return;
                }
                const Index shift = d == 0 ? step : 0;
                curvatureAnd(w, n[0], n[1], n[2], row[0] + v0 + shift, row[1] + v0 + shift,
                             row[2] + v0 + shift, rowFlags + v0 + shift, b.cosBound[d][k - 1], marks + v0);
            }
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

/// The previous marks of the six sequences of a run of vertices: seq[q][k] points at the
/// marks of the k+1-th vertex of sequence q (x -, x +, y -, y +, z -, z +) for the run's
/// first vertex.
struct SequenceMarks {
    const std::uint8_t* seq[6][3];
};

/// out[i] = previous mark; test[i] = 1 where EXTEND must look closer: not reliable before,
/// gradient defined, and some sequence of 3 reliable vertices along an axis. One pass over
/// the 18 rows of marks (it was six or-passes and a seventh). Returns whether any vertex
/// needs the test.
SHARPCT_VECTOR_CLONES bool extendCandidates(Index n, const SequenceMarks& m,
                                            const std::uint8_t* __restrict previous,
                                            const std::uint8_t* __restrict flags,
                                            std::uint8_t* __restrict test,
                                            std::uint8_t* __restrict out) {
    const std::uint8_t *__restrict a0 = m.seq[0][0], *__restrict b0 = m.seq[0][1],
                       *__restrict c0 = m.seq[0][2], *__restrict a1 = m.seq[1][0],
                       *__restrict b1 = m.seq[1][1], *__restrict c1 = m.seq[1][2],
                       *__restrict a2 = m.seq[2][0], *__restrict b2 = m.seq[2][1],
                       *__restrict c2 = m.seq[2][2], *__restrict a3 = m.seq[3][0],
                       *__restrict b3 = m.seq[3][1], *__restrict c3 = m.seq[3][2],
                       *__restrict a4 = m.seq[4][0], *__restrict b4 = m.seq[4][1],
                       *__restrict c4 = m.seq[4][2], *__restrict a5 = m.seq[5][0],
                       *__restrict b5 = m.seq[5][1], *__restrict c5 = m.seq[5][2];
    std::uint8_t any = 0;
    for (Index i = 0; i < n; ++i) {
        const std::uint8_t acc = static_cast<std::uint8_t>(
            (a0[i] & b0[i] & c0[i]) | (a1[i] & b1[i] & c1[i]) | (a2[i] & b2[i] & c2[i]) |
            (a3[i] & b3[i] & c3[i]) | (a4[i] & b4[i] & c4[i]) | (a5[i] & b5[i] & c5[i]));
        out[i] = previous[i];
        test[i] = static_cast<std::uint8_t>(acc & (previous[i] ^ 1) & flags[i]);
        any = static_cast<std::uint8_t>(any | test[i]);
    }
    return any != 0;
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

/// Calls row(y, z, out, x0, x1) for every row of `box` whose band span for `radius` meets the
/// box (every row without a band), [x0, x1) being that part of the row (offsets from
/// box.lo.x); row() writes the marks of [x0, x1). The rest of the row, and rows for which
/// row() returns false (nothing can be marked), get zero marks.
template <class RowFn>
void forEachBandRow(const Box& box, BoxArray<std::uint8_t>& marks, const BandSpans* band,
                    int radius, RowFn&& row) {
    const Index w = box.hi.x - box.lo.x;
    const int level = band ? band->level(radius) : 0;
    for (Index z = box.lo.z; z < box.hi.z; ++z)
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            std::uint8_t* out = marks.data() + marks.offset({box.lo.x, y, z});
            Index x0 = 0, x1 = w;
            if (band) {
                const RowSpan& span = band->span(level, y, z);
                x0 = std::max<Index>(0, span.lo - box.lo.x);
                x1 = std::min<Index>(w, span.hi - box.lo.x);
            }
            if (x1 <= x0 || !row(y, z, out, x0, x1)) {
                std::fill_n(out, w, std::uint8_t{0});
                continue;
            }
            std::fill(out, out + x0, std::uint8_t{0});
            std::fill(out + x1, out + w, std::uint8_t{0});
        }
}

/// FINDRELIABLE a run of vertices at a time, in float and branch-free so the compiler
/// vectorises it (the normals are stored a component at a time for this). Every cosine test
/// cosAngle(a, b) >= c becomes the sign of f = (a.b)|a.b| - sgn(c) c^2 (a.a)(b.b). All the
/// vectors are unit to float precision (stored normals, and phi of unit vectors is unit), so
/// the kernel takes (a.a)(b.b) = 1: with a dozen float roundings its f is within about 1e-5
/// of the exact one. Where |f| > kMargin (1e-4) the float sign is therefore the double
/// code's, and a vertex with any test inside the margin is decided again by algorithm5() in
/// double: the marks are exactly algorithm5's. About one vertex in a few hundred (clean data)
/// to one in fifteen (noisy) takes the exact path.
class FindReliableRows {
public:
    static constexpr float kMargin = 1e-4f;
    static constexpr Index kBlock = 1024;
    /// The vector kernel goes on with a block while more than 1/kVectorShare of it is alive.
    static constexpr Index kVectorShare = 4;

    explicit FindReliableRows(const Thresholds& t)
        : mK1(signedSquare(t.cosAlpha1)), mK2(signedSquare(t.cosAlpha2)),
          mCosTangent(floatBelowOrAt(t.cosTangent)) {}

    /// Marks of vertices [x0, x1) of the reader's row (their x +-3 inside the grid, and the
    /// rows +-3 along y and z too); vertices it leaves to the exact path (a test inside the
    /// margin, or few alive in their block) are appended to `uncertain` (offsets from rowX0).
    void run(const RowReader& r, Index rowX0, Index x0, Index x1, std::uint8_t* marks,
             std::vector<Index>& uncertain) {
        for (auto& v : mTests) v.resize(static_cast<std::size_t>(kBlock));
        for (auto& v : mPairs) v.resize(static_cast<std::size_t>(kBlock + 6));
        mUnsure.resize(static_cast<std::size_t>(kBlock));
        mAlive.resize(static_cast<std::size_t>(kBlock));
        // Blocks of kBlock vertices, an axis at a time: in noisy data most vertices fail a
        // tangent axis for sure, and a block where nearly all have stops there.
        for (Index b0 = x0; b0 < x1; b0 += kBlock) {
            const Index w = std::min(kBlock, x1 - b0), i0 = b0 - rowX0;
            const float* const* self = r.normalRow(0, 0);
            const std::uint8_t* selfFlags = r.flagRow(0, 0);
            const float* n[3] = {self[0] + i0, self[1] + i0, self[2] + i0};
            for (Index i = 0; i < w; ++i) mAlive[static_cast<std::size_t>(i)] = selfFlags[i0 + i] & kGradientDefined;
            bool settled = false;  // the block's marks are written (or left to the exact path)
            for (int d = 0; d < 3 && !settled; ++d) {
                // Only a vertex whose own axis d is orthogonal reads the axis's DOESORTHMATCH
                // tests: a block without one takes the tangent tests alone.
                const bool orthogonal = anyAbove(w, n[d], mCosTangent);
                if (d == 0) {  // along x every product is a pair product of the row itself
                    alongX(w, self, selfFlags, i0, orthogonal);
                } else {
                    for (int s = 0; s < 2; ++s) {  // along y and z the sequences are other rows
                        const Index step = s ? 1 : -1;
                        const float* seq[3][3];
                        const std::uint8_t* seqFlags[3];
                        for (Index k = 1; k <= 3; ++k) {
                            const float* const* row = r.normalRow(d, step * k);
                            for (int c = 0; c < 3; ++c) seq[k - 1][c] = row[c] + i0;
                            seqFlags[k - 1] = r.flagRow(d, step * k) + i0;
                        }
                        sequenceTests(w, n, seq, seqFlags, d, orthogonal,
                                      mTests[static_cast<std::size_t>(2 * d + s)].data());
                    }
                }
                // Few vertices left (noisy data): the exact path decides them one by one,
                // with its early exits, cheaper than the remaining axes for the whole block.
                const Index alive = keepAlive(w, n[d], d);
                if (alive * kVectorShare < w) {
                    std::fill_n(marks + i0, w, std::uint8_t{0});
                    for (Index i = 0; i < w; ++i)
                        if (mAlive[static_cast<std::size_t>(i)]) uncertain.push_back(i0 + i);
                    settled = true;
                }
            }
            if (!settled) combine(w, n, selfFlags + i0, marks + i0, uncertain, i0);
        }
    }

private:
    static float signedSquare(double c) { return static_cast<float>(c >= 0 ? c * c : -c * c); }
    /// The largest float t with t <= c, so that for float x: x > c (in double) iff x > t.
    static float floatBelowOrAt(double c) {
        float t = static_cast<float>(c);
        if (static_cast<double>(t) > c) t = std::nextafter(t, -1e30f);
        return t;
    }

    /// The bits of one vertex's sequence from its five dot products: dA = n.n', dB = n.n'',
    /// dC = n.n3, BA = n''.n', CB = n3.n''.
    /// The reflections are never formed, only their dot products with n:
    /// P = phi(n'', n') = ba n' - n'' with ba = 2 (n''.n'), so n.P = ba (n.n') - n.n'';
    /// R = phi2(n3, n'') = phi(n'', Q) = bq Q - n'' with Q = phi(n3, n'') = cb n'' - n3,
    /// cb = 2 (n3.n''), bq = 2 (n''.Q) = cb (2 n''.n'' - 1) = cb (n'' is unit to 1e-7),
    /// and n.Q = cb (n.n'') - n.n3.
    template <bool kOrthogonal>
    __attribute__((always_inline)) static inline std::uint8_t sequenceBits(
        float dA, float dB, float dC, float BA, float CB, float ad, std::uint8_t fa,
        std::uint8_t fb, std::uint8_t fc, float k1, float k2, float cosT) {
        const float margin = kMargin;
        const float ba = 2.0f * BA;
        const float cb = 2.0f * CB;
        const float dP = ba * dA - dB;
        const float dR = cb * (cb * dB - dC) - dB;
        const float fP = dP * std::fabs(dP) - k2;
        const float fR = dR * std::fabs(dR) - k2;
        const int hA = fa & kGradientDefined;
        const int hB = hA & fb;
        const int hC = hB & fc;
        const int tangent = hC & (fP >= 0.0f) & (fR >= 0.0f);
        const int unsureT = hC & ((std::fabs(fP) <= margin) | (std::fabs(fR) <= margin));
        if constexpr (kOrthogonal) {
            const float fA = dA * std::fabs(dA) - k1;
            const float fB = dB * std::fabs(dB) - k1;
            const int ortA = std::fabs(ad) > cosT;
            const int direct = hB & (fA >= 0.0f) & (fB >= 0.0f);
            const int matchB = hA & ortA & (fA >= 0.0f);
            const int unsure = (hB & (std::fabs(fB) <= margin)) | (hA & (std::fabs(fA) <= margin));
            return static_cast<std::uint8_t>(tangent | (direct << 1) | (matchB << 2) |
                                             (unsure << 3) | (unsureT << 4));
        } else {
            return static_cast<std::uint8_t>(tangent | (unsureT << 4));
        }
    }

    /// Per vertex of a run, the tests of the sequence v + k*step*e_d (k = 1, 2, 3): bit 0
    /// the tangent test (phi and phi2 within alpha2: lines 1-5, and DOESORTHMATCHA's first
    /// form), bit 1 direct agreement of v' and v'' with v within alpha1 (DOESORTHMATCHA's
    /// second form), bit 2 DOESORTHMATCHB's test of v', bit 3 one of bit 1's or 2's tests
    /// inside the margin, bit 4 one of bit 0's. Without kOrthogonal only bits 0 and 4 (the
    /// bits a vertex whose axis d is tangent reads).
    template <bool kOrthogonal>
    SHARPCT_VECTOR_CLONES static void sequenceTestsImpl(
        Index w, const float* __restrict n0, const float* __restrict n1,
        const float* __restrict n2, const float* __restrict a0, const float* __restrict a1,
        const float* __restrict a2, const float* __restrict b0, const float* __restrict b1,
        const float* __restrict b2, const float* __restrict c0, const float* __restrict c1,
        const float* __restrict c2, const float* __restrict ad, const std::uint8_t* __restrict fa,
        const std::uint8_t* __restrict fb, const std::uint8_t* __restrict fc, float k1, float k2,
        float cosT, std::uint8_t* __restrict out) {
        for (Index i = 0; i < w; ++i) {
            const float x0 = n0[i], x1 = n1[i], x2 = n2[i];
            const float A0 = a0[i], A1 = a1[i], A2 = a2[i];
            const float B0 = b0[i], B1 = b1[i], B2 = b2[i];
            const float C0 = c0[i], C1 = c1[i], C2 = c2[i];
            const float dA = x0 * A0 + x1 * A1 + x2 * A2;
            const float dB = x0 * B0 + x1 * B1 + x2 * B2;
            const float dC = x0 * C0 + x1 * C1 + x2 * C2;
            const float BA = B0 * A0 + B1 * A1 + B2 * A2;
            const float CB = C0 * B0 + C1 * B1 + C2 * B2;
            out[i] = sequenceBits<kOrthogonal>(dA, dB, dC, BA, CB, ad[i], fa[i], fb[i], fc[i], k1,
                                               k2, cosT);
        }
    }
    /// The same tests from precomputed dot products (the sequences along x, whose products
    /// are pair products of the row: pairDots).
    template <bool kOrthogonal>
    SHARPCT_VECTOR_CLONES static void sequenceTestsFromDots(
        Index w, const float* __restrict dA, const float* __restrict dB,
        const float* __restrict dC, const float* __restrict BA, const float* __restrict CB,
        const float* __restrict ad, const std::uint8_t* __restrict fa,
        const std::uint8_t* __restrict fb, const std::uint8_t* __restrict fc, float k1, float k2,
        float cosT, std::uint8_t* __restrict out) {
        for (Index i = 0; i < w; ++i)
            out[i] = sequenceBits<kOrthogonal>(dA[i], dB[i], dC[i], BA[i], CB[i], ad[i], fa[i],
                                               fb[i], fc[i], k1, k2, cosT);
    }
    /// out[j] = n(j).n(j + k) over a row's normal components, for j in [0, count): the same
    /// float operations, in the same order, as the sequence kernel's dot products (products
    /// commute exactly), so a kernel reading them gives the same bits.
    SHARPCT_VECTOR_CLONES static void pairDots(Index count, const float* __restrict n0,
                                               const float* __restrict n1,
                                               const float* __restrict n2, Index k,
                                               float* __restrict out) {
        for (Index j = 0; j < count; ++j)
            out[j] = n0[j] * n0[j + k] + n1[j] * n1[j + k] + n2[j] * n2[j + k];
    }
    void sequenceTests(Index w, const float* const n[3], const float* const seq[3][3],
                       const std::uint8_t* const seqFlags[3], int d, bool orthogonal,
                       std::uint8_t* out) const {
        auto impl = orthogonal ? &sequenceTestsImpl<true> : &sequenceTestsImpl<false>;
        impl(w, n[0], n[1], n[2], seq[0][0], seq[0][1], seq[0][2], seq[1][0], seq[1][1],
             seq[1][2], seq[2][0], seq[2][1], seq[2][2], seq[0][d], seqFlags[0], seqFlags[1],
             seqFlags[2], mK1, mK2, mCosTangent, out);
    }
    /// Both sequences along x of the block's w vertices from i0 (row offsets): P_k[j] =
    /// n(j).n(j + k) for j from i0 - 3 (P_k[3 + i] belongs to vertex i0 + i), then each
    /// sequence reads its five products: step +1 n.n' = P1(i), n.n'' = P2(i), n.n3 = P3(i),
    /// n''.n' = P1(i + 1), n3.n'' = P1(i + 2); step -1 the same at i - 1, i - 2, i - 3. Every
    /// read stays within the x +- 3 the kernel's vertices have inside the grid.
    void alongX(Index w, const float* const* self, const std::uint8_t* selfFlags, Index i0,
                bool orthogonal) {
        const Index j0 = i0 - 3;
        float* p1 = mPairs[0].data();
        float* p2 = mPairs[1].data();
        float* p3 = mPairs[2].data();
        pairDots(w + 5, self[0] + j0, self[1] + j0, self[2] + j0, 1, p1);          // j0 .. i0+w+1
        pairDots(w + 2, self[0] + j0 + 1, self[1] + j0 + 1, self[2] + j0 + 1, 2, p2 + 1);
        pairDots(w + 3, self[0] + j0, self[1] + j0, self[2] + j0, 3, p3);          // j0 .. i0+w-1
        auto impl = orthogonal ? &sequenceTestsFromDots<true> : &sequenceTestsFromDots<false>;
        for (int s = 0; s < 2; ++s) {
            const Index step = s ? 1 : -1;
            const std::uint8_t* f = selfFlags + i0;
            std::uint8_t* out = mTests[static_cast<std::size_t>(s)].data();
            if (step > 0)
                impl(w, p1 + 3, p2 + 3, p3 + 3, p1 + 4, p1 + 5, self[0] + i0 + 1, f + 1, f + 2,
                     f + 3, mK1, mK2, mCosTangent, out);
            else
                impl(w, p1 + 2, p2 + 1, p3, p1 + 1, p1, self[0] + i0 - 1, f - 1, f - 2, f - 3,
                     mK1, mK2, mCosTangent, out);
        }
    }
    /// Whether |v[i]| > c for some i < w.
    SHARPCT_VECTOR_CLONES static bool anyAbove(
        Index w, const float* __restrict v, float c) {
        int any = 0;
        for (Index i = 0; i < w; ++i) any |= std::fabs(v[i]) > c;
        return any != 0;
    }

    /// 1 if the tangent test of a sequence failed outside the margin.
    static std::uint8_t failsSurely(std::uint8_t t) {
        return static_cast<std::uint8_t>(((t | (t >> 4)) & 1) ^ 1);
    }
    /// Clears alive[i] for the vertices of the block that fail for sure on axis d (d is
    /// tangent for them and one of its two sequences fails outside the margin); returns how
    /// many stay alive.
    SHARPCT_VECTOR_CLONES static Index keepAliveImpl(
        Index w, const float* __restrict nd, const std::uint8_t* __restrict minus,
        const std::uint8_t* __restrict plus, float cosT, std::uint8_t* __restrict alive) {
        std::uint32_t count = 0;
        for (Index i = 0; i < w; ++i) {
            const std::uint8_t tangentAxis = std::fabs(nd[i]) > cosT ? 0 : 1;
            const std::uint8_t fails =
                static_cast<std::uint8_t>(tangentAxis & (failsSurely(minus[i]) | failsSurely(plus[i])));
            alive[i] = static_cast<std::uint8_t>(alive[i] & (fails ^ 1));
            count += alive[i];
        }
        return static_cast<Index>(count);
    }
    Index keepAlive(Index w, const float* nd, int d) {
        return keepAliveImpl(w, nd, mTests[static_cast<std::size_t>(2 * d)].data(),
                             mTests[static_cast<std::size_t>(2 * d + 1)].data(), mCosTangent,
                             mAlive.data());
    }

    /// Algorithm 5's logic over the six sequences' test bits (xm: x, step -1; ...); returns
    /// whether any vertex is unsure.
    SHARPCT_VECTOR_CLONES static bool combineImpl(
        Index w, const float* __restrict n0, const float* __restrict n1,
        const float* __restrict n2, const std::uint8_t* __restrict xm,
        const std::uint8_t* __restrict xp, const std::uint8_t* __restrict ym,
        const std::uint8_t* __restrict yp, const std::uint8_t* __restrict zm,
        const std::uint8_t* __restrict zp, const std::uint8_t* __restrict flags, float cosT,
        std::uint8_t* __restrict marks, std::uint8_t* __restrict unsureOut) {
        using Byte = std::uint8_t;  // one lane type throughout: the loop vectorises 16 wide
        Byte unsureAny = 0;
        for (Index i = 0; i < w; ++i) {
            const Byte o0 = std::fabs(n0[i]) > cosT, o1 = std::fabs(n1[i]) > cosT,
                       o2 = std::fabs(n2[i]) > cosT;
            const Byte X = xm[i], XP = xp[i], Y = ym[i], YP = yp[i], Z = zm[i], ZP = zp[i];
            // Tangent axes (not orthogonal): both sequences pass the tangent test.
            const Byte tangent = (o0 | (X & XP)) & (o1 | (Y & YP)) & (o2 | (Z & ZP)) & 1;
            // DOESORTHMATCHA: on orthogonal axes both sequences match by either form.
            const Byte a0 = (X | (X >> 1)) & (XP | (XP >> 1));
            const Byte a1 = (Y | (Y >> 1)) & (YP | (YP >> 1));
            const Byte a2 = (Z | (Z >> 1)) & (ZP | (ZP >> 1));
            const Byte matchA = ((o0 ^ 1) | a0) & ((o1 ^ 1) | a1) & ((o2 ^ 1) | a2) & 1;
            // DOESORTHMATCHB: some orthogonal neighbour qualifies.
            const Byte matchB =
                ((o0 & ((X | XP) >> 2)) | (o1 & ((Y | YP) >> 2)) | (o2 & ((Z | ZP) >> 2))) & 1;
            const Byte defined = flags[i] & kGradientDefined;
            // A tangent axis with a sequence that fails for sure (not inside the margin)
            // settles the vertex whatever the other tests say.
            const Byte fails = static_cast<Byte>(((o0 ^ 1) & (failsSurely(X) | failsSurely(XP))) |
                                                 ((o1 ^ 1) & (failsSurely(Y) | failsSurely(YP))) |
                                                 ((o2 ^ 1) & (failsSurely(Z) | failsSurely(ZP))));
            const Byte unsure =
                defined & (fails ^ 1) & (((X | XP | Y | YP | Z | ZP) >> 3) | ((X | XP | Y | YP | Z | ZP) >> 4)) & 1;
            marks[i] = static_cast<Byte>(defined & tangent & (matchA | matchB) & (unsure ^ 1));
            unsureOut[i] = unsure;
            unsureAny = static_cast<Byte>(unsureAny | unsure);
        }
        return unsureAny != 0;
    }
    void combine(Index w, const float* const n[3], const std::uint8_t* flags, std::uint8_t* marks,
                 std::vector<Index>& uncertain, Index i0) {
        if (!combineImpl(w, n[0], n[1], n[2], mTests[0].data(), mTests[1].data(),
                         mTests[2].data(), mTests[3].data(), mTests[4].data(), mTests[5].data(),
                         flags, mCosTangent, marks, mUnsure.data()))
            return;
        for (Index i = 0; i < w; ++i)
            if (mUnsure[static_cast<std::size_t>(i)]) uncertain.push_back(i0 + i);
    }

    float mK1, mK2, mCosTangent;
    std::vector<std::uint8_t> mTests[6];
    std::vector<float> mPairs[3];  // alongX's P1, P2, P3
    std::vector<std::uint8_t> mUnsure, mAlive;
};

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
                      BoxArray<std::uint8_t>& marks, const BandSpans* band, int radius) {
    SHARPCT_ASSERT(gradients.box().contains(outBox.expanded(3).intersect(geom.vertexBox())));
    RowReader reader(gradients, geom);
    const Thresholds t(params);
    const CurvatureBounds curvature(params, geom);
    if (params.model == ReliabilityModel::Curvature && test == ReliabilityTest::FindReliable) {
        forEachBandRow(outBox, marks, band, radius, [&](Index y, Index z, std::uint8_t* out,
                                                        Index x0, Index x1) {
            reader.setRow(outBox.lo.x, y, z);
            boundedCurvatureRun(reader, outBox.lo.x, x0, x1, geom.dims.x, curvature, out);
            return true;
        });
        return;
    }
    FindReliableRows rows(t);
    std::vector<Index> exact;
    const Index3 dims = geom.dims;
    forEachBandRow(outBox, marks, band, radius, [&](Index y, Index z, std::uint8_t* out,
                                                    Index x0, Index x1) {
        reader.setRow(outBox.lo.x, y, z);
        const Index lo = outBox.lo.x;
        auto scalar = [&](Index i) {
            const Index3 v{lo + i, y, z};
            out[i] = 0;
            if (!(reader.flags(v) & kGradientDefined)) return;
            const Vec3d n = reader.normal(v);
            bool ok = false;
            switch (test) {
                case ReliabilityTest::Algorithm1: ok = algorithm12(reader, v, n, t, false); break;
                case ReliabilityTest::Algorithm2: ok = algorithm12(reader, v, n, t, true); break;
                case ReliabilityTest::FindReliable: ok = algorithm5(reader, v, n, t); break;
            }
            out[i] = ok ? 1 : 0;
        };
        // The vector kernel needs all of a vertex's sequences inside the grid: rows 3 clear of
        // the y and z faces, vertices 3 clear of the x faces. The rest go one at a time.
        Index v0 = x1, v1 = x1;  // vertices [v0, v1) take the kernel, the rest of [x0, x1) not
        if (test == ReliabilityTest::FindReliable && y >= 3 && y + 3 < dims.y && z >= 3 &&
            z + 3 < dims.z) {
            v0 = std::clamp<Index>(3 - lo, x0, x1);
            v1 = std::clamp<Index>(dims.x - 3 - lo, v0, x1);
        }
        for (Index i = x0; i < v0; ++i) scalar(i);
        for (Index i = v1; i < x1; ++i) scalar(i);
        if (v1 > v0) {
            exact.clear();
            rows.run(reader, lo, lo + v0, lo + v1, out, exact);
            for (const Index i : exact) scalar(i);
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
                            const BandSpans* band, int radius) {
    SHARPCT_ASSERT(previous.box().contains(outBox.expanded(3).intersect(geom.vertexBox())));
    RowReader reader(gradients, geom);
    MarkRows prev(previous, geom);
    const Thresholds t(params);
    const Index3 dims = geom.dims;
    std::vector<std::uint8_t> test;
    forEachBandRow(outBox, marks, band, radius, [&](Index y, Index z, std::uint8_t* out,
                                                    Index x0, Index x1) {
        const Index lo = outBox.lo.x;
        prev.setRow(lo, y, z);
        if (!prev.anyWithinReach(lo + x0, lo + x1)) return false;  // common in noise
        reader.setRow(lo, y, z);
        auto scalar = [&](Index i) {
            const Index3 v{lo + i, y, z};
            std::uint8_t& m = out[i];
            m = prev.at(v) ? 1 : 0;
            if (m || !(reader.flags(v) & kGradientDefined)) return;
            m = extendsTo(reader, prev, v, reader.normal(v), t) ? 1 : 0;
        };
        // Inside the grid by 3 (every sequence in it), byte kernels copy the marks and find
        // the few vertices that have a reliable sequence to be tested by; the rest one vertex
        // at a time.
        Index v0 = x1, v1 = x1;
        if (y >= 3 && y + 3 < dims.y && z >= 3 && z + 3 < dims.z) {
            v0 = std::clamp<Index>(3 - lo, x0, x1);
            v1 = std::clamp<Index>(dims.x - 3 - lo, v0, x1);
        }
        for (Index i = x0; i < v0; ++i) scalar(i);
        for (Index i = v1; i < x1; ++i) scalar(i);
        if (v1 == v0) return true;
        const Index n = v1 - v0;
        test.resize(static_cast<std::size_t>(n));
        const std::uint8_t* self = prev.row(0, 0) + v0;
        SequenceMarks m;
        for (int s = 0; s < 2; ++s) {
            const Index k = s ? 1 : -1;
            for (Index j = 1; j <= 3; ++j) {
                m.seq[s][j - 1] = self + j * k;  // along x: the row itself, shifted
                m.seq[2 + s][j - 1] = prev.row(1, j * k) + v0;
                m.seq[4 + s][j - 1] = prev.row(2, j * k) + v0;
            }
        }
        if (!extendCandidates(n, m, self, reader.flagRow(0, 0) + v0, test.data(), out + v0))
            return true;
        // The candidates are few: skip 8 test bytes at a time while they are all zero.
        const std::uint8_t* tests = test.data();
        for (Index i = 0; i < n;) {
            if (i + 8 <= n) {
                std::uint64_t word;
                std::memcpy(&word, tests + i, sizeof word);
                if (word == 0) {
                    i += 8;
                    continue;
                }
            }
            if (tests[i]) {
                const Index3 v{lo + v0 + i, y, z};
                out[v0 + i] = extendsTo(reader, prev, v, reader.normal(v), t) ? 1 : 0;
            }
            ++i;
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
