#include "sharpct/features.hpp"

#include "sharpct/band.hpp"
#include "sharpct/mesh.hpp"

#include "sharpct/volume.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <limits>
#include <tuple>

namespace sharpct {

namespace {

// placeForMesh's tolerance for a cube's own planes, in smallest spacings: a quarter voxel
// takes a face's planes whose crossings linear interpolation puts a little off it.
constexpr double kMeshOwnPlaneVoxels = 0.25;

/// The selection's view of one grid row (y, z) of the scalars: values, and physical
/// gradients with physicalGradient()'s expressions (the same bits) from row pointers set once.
template <class T>
class ScalarRow {
public:
    ScalarRow() = default;
    ScalarRow(const BoxView<T>& s, const GridGeometry& geom, Index y, Index z, double isovalue,
              bool crossingAnchors = false)
        : mIso(isovalue), mNx(geom.dims.x), mX0(s.box().lo.x), mCrossing(crossingAnchors),
          mSpacing{geom.spacingMm[0], geom.spacingMm[1], geom.spacingMm[2]},
          mInterior(y > 0 && y < geom.dims.y - 1 && z > 0 && z < geom.dims.z - 1),
          mDen{2.0 * geom.spacingMm[0], 2.0 * geom.spacingMm[1], 2.0 * geom.spacingMm[2]} {
        mC = s.data() + s.offset({mX0, y, z});
        if (mInterior) {
            mYm = s.data() + s.offset({mX0, y - 1, z});
            mYp = s.data() + s.offset({mX0, y + 1, z});
            mZm = s.data() + s.offset({mX0, y, z - 1});
            mZp = s.data() + s.offset({mX0, y, z + 1});
        }
    }
    double value(Index x) const { return static_cast<double>(mC[x - mX0]); }
    GradientSelector::Sample sample(Index x) const {
        const double v = value(x);
        const Vec3f g = gradient(x);
        if (!mCrossing || !mInterior || x <= 0 || x >= mNx - 1) return {g, v, v - mIso};
        // The plane through the mean crossing point c of the vertex's bipolar edges: the
        // value that puts g.(x - p) + s = sigma there is sigma - g.c (c relative to p).
        const Index i = x - mX0;
        const double n[6] = {static_cast<double>(mC[i - 1]), static_cast<double>(mC[i + 1]),
                             static_cast<double>(mYm[i]), static_cast<double>(mYp[i]),
                             static_cast<double>(mZm[i]), static_cast<double>(mZp[i])};
        double c[3] = {0.0, 0.0, 0.0};
        int crossings = 0;
        for (int k = 0; k < 6; ++k) {
            if ((v < mIso) == (n[k] < mIso)) continue;
            const double t = (mIso - v) / (n[k] - v);
            c[k / 2] += (k % 2 ? t : -t) * mSpacing[k / 2];
            ++crossings;
        }
        if (crossings == 0) return {g, v, v - mIso};
        const double atCrossing = mIso - (g[0] * c[0] + g[1] * c[1] + g[2] * c[2]) / crossings;
        return {g, atCrossing, atCrossing - mIso};
    }
    Vec3f gradient(Index x) const {
        if (!mInterior || x <= 0 || x >= mNx - 1) return Vec3f{};
        const Index i = x - mX0;
        const double g0 = (static_cast<double>(mC[i + 1]) - static_cast<double>(mC[i - 1])) / mDen[0];
        const double g1 = (static_cast<double>(mYp[i]) - static_cast<double>(mYm[i])) / mDen[1];
        const double g2 = (static_cast<double>(mZp[i]) - static_cast<double>(mZm[i])) / mDen[2];
        return {static_cast<float>(g0), static_cast<float>(g1), static_cast<float>(g2)};
    }

private:
    const T *mC = nullptr, *mYm = nullptr, *mYp = nullptr, *mZm = nullptr, *mZp = nullptr;
    double mIso = 0.0;
    Index mNx = 0, mX0 = 0;
    bool mCrossing = false;
    double mSpacing[3] = {1.0, 1.0, 1.0};
    bool mInterior = false;
    double mDen[3] = {1.0, 1.0, 1.0};
};

/// FeatureParams' edge gap test: edgeGapDeg, edgeGapSpreadFactor, edgeTurnRatio.
struct EdgeGapTest {
    double degrees, spreadFactor, turnRatio;
};

/// A plane's normal as an angle about an edge direction, its weight, and where its point on
/// the isosurface lies across the edge (along e2, mm).
struct NormalAngle {
    double angle, weight, across;
    bool operator<(const NormalAngle& o) const {  // a total order: sums in one order everywhere
        return std::tie(angle, weight, across) < std::tie(o.angle, o.weight, o.across);
    }
};

/// Whether normals sorted by angle, split after index `split` into two sides, fit one steady
/// turn with position (angle = a + b across, one curved surface: a cylinder split by a band of
/// unreliable vertices) better than two constant angles (two flat faces): the weighted
/// residual of the line under `ratio` times that of the two sides' means. A flat face's
/// normals do not turn along it; a cylinder's turn with their position at 1/R everywhere,
/// across the gap as within each side.
bool turnsSteadily(const std::vector<NormalAngle>& n, std::size_t split, double ratio) {
    auto meanAngle = [&](std::size_t from, std::size_t to) {
        double sum = 0.0, w = 0.0;
        for (std::size_t k = from; k < to; ++k) {
            sum += n[k].weight * n[k].angle;
            w += n[k].weight;
        }
        return sum / w;
    };
    const double mA = meanAngle(0, split + 1), mB = meanAngle(split + 1, n.size());
    double w = 0.0, a = 0.0, s = 0.0;
    for (const NormalAngle& x : n) {
        w += x.weight;
        a += x.weight * x.angle;
        s += x.weight * x.across;
    }
    a /= w;
    s /= w;
    double sides = 0.0, ss = 0.0, sa = 0.0, aa = 0.0;
    for (std::size_t k = 0; k < n.size(); ++k) {
        const double m = k <= split ? mA : mB, da = n[k].angle - a, ds = n[k].across - s;
        sides += n[k].weight * (n[k].angle - m) * (n[k].angle - m);
        ss += n[k].weight * ds * ds;
        sa += n[k].weight * ds * da;
        aa += n[k].weight * da * da;
    }
    const double line = ss > 0.0 ? aa - sa * sa / ss : aa;
    return line < ratio * sides;
}

/// Whether the planes' unit normals, as angles about `edge`, leave a gap of at least
/// test.degrees between two of them (sorted around the circle the normals lie on), wide
/// against either side's spread, and not as one steady turn (turnsSteadily).
bool hasNormalGap(const std::vector<PlaneSample>& planes, const Vec3d& edge, double isovalue,
                  const EdgeGapTest& test) {
    const Eigen::Vector3d t(edge[0], edge[1], edge[2]);
    // Angles from the mean normal, so that the normals (all within a half-turn of it) never
    // straddle the cut of atan2.
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const PlaneSample& p : planes)
        mean += Eigen::Vector3d(p.gradient[0], p.gradient[1], p.gradient[2]).normalized();
    Eigen::Vector3d e1 = mean - mean.dot(t) * t;
    if (e1.norm() == 0.0) return false;
    e1.normalize();
    const Eigen::Vector3d e2 = t.cross(e1);
    std::vector<NormalAngle> angles;
    angles.reserve(planes.size());
    double total = 0.0;
    for (const PlaneSample& p : planes) {
        const Eigen::Vector3d g(p.gradient[0], p.gradient[1], p.gradient[2]);
        // The plane's point on the isosurface: p moved along g to where g.(x - p) + s = sigma.
        const Eigen::Vector3d onSurface =
            Eigen::Vector3d(p.pointMm[0], p.pointMm[1], p.pointMm[2]) + g * ((isovalue - p.scalar) / g.squaredNorm());
        angles.push_back({std::atan2(g.dot(e2), g.dot(e1)), p.weight, onSurface.dot(e2)});
        total += p.weight;
    }
    std::sort(angles.begin(), angles.end());
    // A gap between two faces: each side holds a tenth of the planes' weight at least (a
    // stray plane far off does not make one), and the gap is wider than the spread of the
    // planes (of a tenth of the largest weight or more) on either side, times spreadFactor:
    // two faces rather than one curved surface sampled at grid rows or split by a band of
    // unreliable vertices, which leaves gaps too.
    const double gap = test.degrees * M_PI / 180.0, minSide = 0.1 * total;
    double maxWeight = 0.0;
    for (const NormalAngle& a : angles) maxWeight = std::max(maxWeight, a.weight);
    auto spread = [&](std::size_t from, std::size_t to) {  // of planes [from, to)
        double lo = 1e9, hi = -1e9;
        for (std::size_t k = from; k < to; ++k)
            if (angles[k].weight >= 0.1 * maxWeight) {
                lo = std::min(lo, angles[k].angle);
                hi = std::max(hi, angles[k].angle);
            }
        return hi >= lo ? hi - lo : 0.0;
    };
    double below = 0.0;
    for (std::size_t i = 0; i + 1 < angles.size(); ++i) {
        below += angles[i].weight;
        const double width = angles[i + 1].angle - angles[i].angle;
        if (width >= gap && below >= minSide && total - below >= minSide &&
            width >= test.spreadFactor * std::max(spread(0, i + 1), spread(i + 1, angles.size())) &&
            !(test.turnRatio > 0.0 && turnsSteadily(angles, i, test.turnRatio)))
            return true;
    }
    return false;
}

/// The feature stage over one tile: the state that lives across its cubes — the slot table of
/// scalar rows and their cached samples, the selector's scratch, the plane vectors, the
/// parameters' derived bounds — and the steps of one cube's vertex (vertexOf), in order:
/// crossings and centroid, selection (with the cone's smooth shortcut), planes and their
/// weights, then either a settled smooth vertex at its mesh position or the solve, its edge
/// and corner checks and the type, and the mesh's records (components, tube faces).
template <class T>
class TileVertices {
public:
    TileVertices(const BoxView<T>& scalars, const MarkBits& marks, const GridGeometry& geom, double isovalue,
                 const FeatureParams& params, FeatureCounts& counts, std::vector<IsoVertex>& vertices);

    /// The vertex of active cube c (none for a smooth one where smooth vertices are not kept),
    /// and its mesh-only records.
    void vertexOf(const Index3& c);

private:
    /// A grid row's ScalarRow and the last samples it made, by x modulo kCachedSamples: a
    /// candidate is tested by the dozen or so cubes around it, which then skip its five row
    /// reads and three divisions.
    static constexpr Index kCachedSamples = 16;
    struct Slot {
        ScalarRow<T> row;
        Index y = std::numeric_limits<Index>::min(), z = 0;
        Index cachedX[kCachedSamples];
        GradientSelector::Sample cached[kCachedSamples];
        const GradientSelector::Sample& sample(Index x) {
            const std::size_t k = static_cast<std::size_t>(x & (kCachedSamples - 1));
            if (cachedX[k] != x) {
                cached[k] = row.sample(x);
                cachedX[k] = x;
            }
            return cached[k];
        }
        double value(Index x) const { return row.value(x); }
    };

    /// What one cube's steps share: q and the crossings (mm relative to the cube centre), the
    /// corner values, the surface's components, the selected plane nearest q, the mesh position.
    struct Cube {
        Index3 c, cg;  // the cube, and as reported (a window's: its grid's)
        Vec3d q{0.0, 0.0, 0.0};
        Vec3d crossing[12];
        int crossingEdge[12];  // the cube edge of each crossing (detail::kCubeEdgeCorners)
        int crossings = 0;
        double value[8];
        unsigned belowCorners = 0;
        std::array<std::uint16_t, 4> componentEdges{};
        int components = 1;
        // The selected plane nearest q (the first of the nearest): its gradient, g.(q - p) + s -
        // sigma and |g|^2.
        Vec3d nearG{};
        double nearH = 0.0, nearGg = 0.0;
        MeshPlacement placed;  // the cube's vertex's, of all its crossings
    };

    /// What the selection's cone decided: nothing, a smooth vertex to place at its mesh
    /// position without a solve, or a smooth vertex counted and not kept.
    enum class Shortcut { None, Settled, Dropped };

    Slot& scalarRow(Index y, Index z);
    void findCrossings(Cube& k);
    Shortcut selectPlanes(Cube& k);
    void buildPlanes(const Cube& k, bool settled);
    void pushSettled(Cube& k);
    VertexSolve checkEdgesAndCorners(const Cube& k, VertexSolve solve);
    void pushSolved(Cube& k, const VertexSolve& solve);
    MeshPlacement ontoNearest(const Cube& k) const;
    MeshPlacement placeOnOwnPlanes(const Vec3d& q, const Vec3d* crossings, std::size_t n, const Vec3d& x,
                                   VertexType type, const Vec3d& direction);
    void setMeshPlacement(IsoVertex& v, const Index3& cg, const MeshPlacement& m) const;
    void pushWithComponents(const Cube& k, const IsoVertex& v);
    int sharpComponent(const Cube& k) const;
    void meshRecord(const Cube& k, const IsoVertex& v, unsigned edges, int record, bool sharp);
    void pushTubeFaces(const Cube& k, const IsoVertex& v);

    const GridGeometry& mGeom;
    const BoxView<T>& mScalars;
    const double mIso;
    const FeatureParams& mParams;
    FeatureCounts& mCounts;
    std::vector<IsoVertex>& mVertices;
    GradientSelector mSelector;
    std::vector<GradientSelector::Selected> mSelected;
    std::vector<PlaneSample> mPlanes, mOwnPlanes;
    // Gradients are recomputed from the scalars (the streaming engine does not keep them).
    // A grid row's ScalarRow is kept in a slot of a table indexed by (y, z) modulo a power
    // of two at least the region's side: cubes along a row share their region's rows, and
    // the next row of cubes shares all but a row or plane of them.
    Index mTableSide = 1, mMask = 0;
    std::vector<Slot> mRows;
    const Vec3d mNearReachMm;  // a solution within farLimitCubes cube widths of q (inside the cube) is not far
    // Solve every vertex only where vertices.ply wants smooth ones' solved points; a mesh
    // alone takes a smooth vertex's mesh position, which needs no solve.
    const bool mSolveSmooth;
    const SmoothCone mCone;
    const double mMaxDistance2;
    const Vec3d mHalfCubeMm;
    const double mOwnToleranceMm;
    const bool mMeshComponents;
    const Vec3d mWorldOrigin;  // worldFromGrid of grid point 0 (the normals' world map subtracts it)
};

template <class T>
TileVertices<T>::TileVertices(const BoxView<T>& scalars, const MarkBits& marks, const GridGeometry& geom,
                              double isovalue, const FeatureParams& params, FeatureCounts& counts,
                              std::vector<IsoVertex>& vertices)
    : mGeom(geom), mScalars(scalars), mIso(isovalue), mParams(params), mCounts(counts), mVertices(vertices),
      mSelector(marks, geom, params.select),
      mNearReachMm{params.farLimitCubes * geom.spacingMm[0], params.farLimitCubes * geom.spacingMm[1],
                   params.farLimitCubes * geom.spacingMm[2]},
      mSolveSmooth(params.smoothVertices && params.solveSmoothVertices),
      mCone(mSolveSmooth ? SmoothCone{} : smoothCone(params.eigenThreshold, mNearReachMm)),
      mMaxDistance2(mCone.maxDistanceMm * mCone.maxDistanceMm),
      mHalfCubeMm{0.5 * geom.spacingMm[0], 0.5 * geom.spacingMm[1], 0.5 * geom.spacingMm[2]},
      mOwnToleranceMm(kMeshOwnPlaneVoxels * std::min({geom.spacingMm[0], geom.spacingMm[1], geom.spacingMm[2]})),
      mMeshComponents(params.smoothVertices && params.meshComponents),
      mWorldOrigin(geom.worldFromGrid({0.0, 0.0, 0.0})) {
    const Index side = 2 * params.select.regionRadius + 2;
    while (mTableSide < side) mTableSide *= 2;
    mMask = mTableSide - 1;
    mRows.resize(static_cast<std::size_t>(mTableSide * mTableSide));
}

template <class T>
inline typename TileVertices<T>::Slot& TileVertices<T>::scalarRow(Index y, Index z) {
    Slot& slot = mRows[static_cast<std::size_t>((y & mMask) + mTableSide * (z & mMask))];
    if (slot.y != y || slot.z != z) {
        slot.row = ScalarRow<T>(mScalars, mGeom, y, z, mIso, mParams.crossingAnchors);
        slot.y = y;
        slot.z = z;
        std::fill_n(slot.cachedX, kCachedSamples, std::numeric_limits<Index>::min());
    }
    return slot;
}

template <class T>
void TileVertices<T>::vertexOf(const Index3& c) {
    ++mCounts.activeCubes;
    Cube k;
    k.c = c;
    k.cg = c + mGeom.indexBase;
    findCrossings(k);
    const Shortcut shortcut = selectPlanes(k);
    if (shortcut == Shortcut::Dropped) {
        ++mCounts.smooth;
        return;
    }
    bool settled = shortcut == Shortcut::Settled;
    buildPlanes(k, settled);
    VertexSolve solved;
    if (!settled) {
        solved = mSolveSmooth ? solveVertex(mPlanes.data(), mPlanes.size(), mIso, k.q, mParams.eigenThreshold)
                              : solveVertexUnlessSmooth(mPlanes.data(), mPlanes.size(), mIso, k.q,
                                                        mParams.eigenThreshold, mNearReachMm);
        if (!solved.solved && !mParams.smoothVertices) {  // certainly smooth and not far: counted, not placed
            ++mCounts.smooth;
            return;
        }
        settled = !solved.solved;
    }
    if (settled) pushSettled(k);
    else pushSolved(k, checkEdgesAndCorners(k, solved));
}

/// q: the centroid of the bipolar edges' linear-interpolation points, in mm relative to the
/// cube centre (a local frame keeps the solve accurate far from the origin); the surface's
/// components where the mesh wants them.
template <class T>
inline void TileVertices<T>::findCrossings(Cube& k) {
    const Index3& c = k.c;
    const Vec3d& sp = mGeom.spacingMm;
    for (int b = 0; b < 8; ++b) {
        k.value[b] = scalarRow(c.y + ((b >> 1) & 1), c.z + ((b >> 2) & 1)).value(c.x + (b & 1));
        k.belowCorners |= (k.value[b] < mIso ? 1u : 0u) << b;
    }
    for (int e = 0; e < 12; ++e) {
        const int* ends = detail::kCubeEdgeCorners[e];
        const double s0 = k.value[ends[0]], s1 = k.value[ends[1]];
        if ((s0 < mIso) == (s1 < mIso)) continue;
        const double t = (mIso - s0) / (s1 - s0);
        for (int d = 0; d < 3; ++d) {
            const double g0 = (ends[0] >> d) & 1, g1 = (ends[1] >> d) & 1;
            k.crossing[k.crossings][d] = ((1.0 - t) * g0 + t * g1 - 0.5) * sp[d];
            k.q[d] += k.crossing[k.crossings][d];
        }
        k.crossingEdge[k.crossings++] = e;
    }
    for (int d = 0; d < 3; ++d) k.q[d] /= k.crossings;
    if (mMeshComponents)
        k.components = detail::surfaceComponents(k.belowCorners, detail::joinedFaces(k.value, mIso), k.componentEdges);
}

/// The selection, seeing each selected plane as it comes: without a smooth solve (features
/// only, or a mesh alone) the planes' cone settles most smooth cubes; where smooth vertices
/// are kept, the plane nearest q (a smooth vertex's mesh position is q moved onto it:
/// placeForMesh's smooth rule without the planes, which a settled cube does not build).
template <class T>
inline typename TileVertices<T>::Shortcut TileVertices<T>::selectPlanes(Cube& k) {
    mSelected.clear();
    const auto rowAt = [this](Index y, Index z) -> Slot& { return scalarRow(y, z); };
    const SmoothCone cone = mCone;
    const bool smoothVertices = mParams.smoothVertices;
    if (!cone.usable && !smoothVertices) {
        mSelector.select(k.c, rowAt, mSelected);
        return Shortcut::None;
    }
    const double maxDistance2 = mMaxDistance2;
    const Vec3d q = k.q;
    Vec3d nearG{};
    double nearH = 0.0, nearGg = 0.0;
    bool inCone = true;
    double m0 = 0.0, m1 = 0.0, m2 = 0.0, mm = -1.0;  // m: the first plane's gradient
    mSelector.select(k.c, rowAt, mSelected, [&](double g0, double g1, double g2, double atCentre) {
        const double gg = g0 * g0 + g1 * g1 + g2 * g2;
        // atCentre + g.q: the plane's signed distance from q, times |g|.
        const double h = atCentre + g0 * q[0] + g1 * q[1] + g2 * q[2];
        if (cone.usable) {
            if (mm < 0.0) {
                m0 = g0;
                m1 = g1;
                m2 = g2;
                mm = gg;
            }
            const double gm = g0 * m0 + g1 * m1 + g2 * m2;
            inCone = inCone & (gm * gm >= cone.minCos2 * gg * mm) & (h * h <= maxDistance2 * gg);
        }
        if (smoothVertices && (nearGg == 0.0 || h * h * nearGg < nearH * nearH * gg)) {
            nearG = {g0, g1, g2};
            nearH = h;
            nearGg = gg;
        }
    });
    k.nearG = nearG;
    k.nearH = nearH;
    k.nearGg = nearGg;
    if (!cone.usable || !inCone || mSelected.empty()) return Shortcut::None;
    return smoothVertices ? Shortcut::Settled : Shortcut::Dropped;
}

/// The selected vertices' planes, in mm relative to the cube centre (a settled cube needs them
/// only for the mesh's further components and tube faces), and with a weight radius their
/// weights: the distance from the cube centre relative to the nearest plane's.
template <class T>
inline void TileVertices<T>::buildPlanes(const Cube& k, bool settled) {
    mPlanes.clear();
    const bool needed = !settled || k.components > 1 ||
                        (mMeshComponents && (detail::ambiguousFaces(k.belowCorners) & 0x2au));
    if (!needed) return;
    const Vec3d& sp = mGeom.spacingMm;
    const Index3& c = k.c;
    const double weightRadius = mParams.planeWeightRadiusVoxels;
    for (const GradientSelector::Selected& v : mSelected) {
        const Index3& w = v.w;
        const Vec3f& g = v.gradient;
        PlaneSample& p = mPlanes.emplace_back();
        p.pointMm = {(static_cast<double>(w.x - c.x) - 0.5) * sp[0], (static_cast<double>(w.y - c.y) - 0.5) * sp[1],
                     (static_cast<double>(w.z - c.z) - 0.5) * sp[2]};
        p.gradient = {g[0], g[1], g[2]};
        p.scalar = v.value;
        if (weightRadius > 0.0) {
            const double gx = p.pointMm[0] / sp[0], gy = p.pointMm[1] / sp[1], gz = p.pointMm[2] / sp[2];
            p.weight = std::sqrt(gx * gx + gy * gy + gz * gz);  // grid units
        }
    }
    if (weightRadius > 0.0 && !mPlanes.empty() && !settled) {
        double nearest = mPlanes[0].weight;
        for (const PlaneSample& p : mPlanes) nearest = std::min(nearest, p.weight);
        for (PlaneSample& p : mPlanes) {
            const double d = (p.weight - nearest) / weightRadius;
            p.weight = std::exp(-0.5 * d * d);
        }
    }
}

/// A smooth vertex without a solve (a mesh without vertices.ply), at its mesh position.
template <class T>
void TileVertices<T>::pushSettled(Cube& k) {
    const Vec3d& sp = mGeom.spacingMm;
    IsoVertex v;
    v.cube = k.cg;
    v.belowCorners = static_cast<std::uint8_t>(k.belowCorners);
    v.selectedCount = static_cast<std::uint8_t>(std::min<std::size_t>(mSelected.size(), 255));
    k.placed = k.nearGg > 0.0 ? ontoNearest(k)
                              : placeOnOwnPlanes(k.q, k.crossing, static_cast<std::size_t>(k.crossings), k.q,
                                                 VertexType::Smooth, {});
    const MeshPlacement& m = k.placed;
    setMeshPlacement(v, k.cg, m);
    for (int d = 0; d < 3; ++d) v.positionGrid[d] = static_cast<double>(k.cg[d]) + 0.5 + m.x[d] / sp[d];
    v.positionMm = v.meshPositionMm;
    ++mCounts.smooth;
    pushWithComponents(k, v);
}

/// The solve's type checked: an edge below the corner threshold re-solved as one, and with an
/// edge gap an edge whose normals leave none re-solved as smooth.
template <class T>
VertexSolve TileVertices<T>::checkEdgesAndCorners(const Cube& k, VertexSolve solve) {
    const FeatureParams& pr = mParams;
    if (solve.solved && solve.largeValues == 3 && pr.cornerThreshold > pr.eigenThreshold &&
        solve.singularValues[2] <= pr.cornerThreshold * solve.singularValues[0])  // an edge
        solve = solveVertex(mPlanes.data(), mPlanes.size(), mIso, k.q,
                            solve.singularValues[2] / solve.singularValues[0]);
    if (pr.edgeGapDeg > 0.0 && solve.solved && solve.largeValues == 2 &&
        !hasNormalGap(mPlanes, solve.edgeDirection, mIso,
                      {pr.edgeGapDeg, pr.edgeGapSpreadFactor, pr.edgeTurnRatio}))
        solve = solveVertex(mPlanes.data(), mPlanes.size(), mIso, k.q, 1.0 - 1e-12);
    return solve;
}

/// The solved vertex: q where there is no plane or the solution is far (fallbacks), its type,
/// edge direction, position and mesh position, counted and kept.
template <class T>
void TileVertices<T>::pushSolved(Cube& k, const VertexSolve& solve) {
    const Vec3d& sp = mGeom.spacingMm;
    IsoVertex v;
    v.cube = k.cg;
    v.belowCorners = static_cast<std::uint8_t>(k.belowCorners);
    v.selectedCount = static_cast<std::uint8_t>(std::min<std::size_t>(mSelected.size(), 255));
    Vec3d x = solve.x;
    int type = solve.largeValues;
    bool far = false;
    for (int d = 0; d < 3; ++d) {
        const double u = x[d] / sp[d] + 0.5;  // grid units from the cube's min corner
        far = far || u < -mParams.farLimitCubes || u > 1.0 + mParams.farLimitCubes;
    }
    if (mPlanes.empty() || far) {
        if (mPlanes.empty()) ++mCounts.fallbackNoGradient;  // no gradient selected: q
        else ++mCounts.fallbackFar;                         // the solution too far: q
        v.fallback = true;
        x = k.q;
        type = 1;
    }
    v.type = static_cast<VertexType>(std::clamp(type, 1, 3));
    if (v.type == VertexType::Edge) {
        const Vec3d e = mGeom.worldVector(solve.edgeDirection);
        v.direction = {static_cast<float>(e[0]), static_cast<float>(e[1]), static_cast<float>(e[2])};
    }
    for (int d = 0; d < 3; ++d) v.positionGrid[d] = static_cast<double>(k.cg[d]) + 0.5 + x[d] / sp[d];
    v.positionMm = mGeom.worldFromGrid(v.positionGrid);
    if (mParams.smoothVertices) {
        k.placed = v.type == VertexType::Smooth && k.nearGg > 0.0
                       ? ontoNearest(k)
                       : placeOnOwnPlanes(k.q, k.crossing, static_cast<std::size_t>(k.crossings), x, v.type,
                                          solve.edgeDirection);
        setMeshPlacement(v, k.cg, k.placed);
    }
    switch (v.type) {
        case VertexType::Smooth: ++mCounts.smooth; break;
        case VertexType::Edge: ++mCounts.edge; break;
        case VertexType::Corner: ++mCounts.corner; break;
    }
    if (v.type != VertexType::Smooth || mParams.smoothVertices) pushWithComponents(k, v);
}

/// q moved onto the selected plane nearest it, typed smooth with that plane's normal.
template <class T>
inline MeshPlacement TileVertices<T>::ontoNearest(const Cube& k) const {
    const double gl = std::sqrt(k.nearGg), t = k.nearH / k.nearGg;
    return MeshPlacement{{k.q[0] - t * k.nearG[0], k.q[1] - t * k.nearG[1], k.q[2] - t * k.nearG[2]},
                         VertexType::Smooth,
                         {-k.nearG[0] / gl, -k.nearG[1] / gl, -k.nearG[2] / gl}};
}

/// placeForMesh with the cube's planes and this tile's tolerances.
template <class T>
inline MeshPlacement TileVertices<T>::placeOnOwnPlanes(const Vec3d& q, const Vec3d* crossings, std::size_t n,
                                                       const Vec3d& x, VertexType type, const Vec3d& direction) {
    return placeForMesh(mPlanes.data(), mPlanes.size(), mIso, q, crossings, n, mHalfCubeMm, x, type, direction,
                        mParams.eigenThreshold, mOwnToleranceMm, mOwnPlanes);
}

/// The mesh position and normal in the world frame, as the positions: the normal by the map's
/// linear part applied to the physical normal's grid-unit steps.
template <class T>
inline void TileVertices<T>::setMeshPlacement(IsoVertex& v, const Index3& cg, const MeshPlacement& m) const {
    const Vec3d& sp = mGeom.spacingMm;
    v.meshType = m.type;
    const Vec3d n = mGeom.worldFromGrid({m.normal[0] / sp[0], m.normal[1] / sp[1], m.normal[2] / sp[2]});
    for (int d = 0; d < 3; ++d) v.meshNormal[d] = static_cast<float>(n[d] - mWorldOrigin[d]);
    v.meshPositionMm = mGeom.worldFromGrid({static_cast<double>(cg.x) + 0.5 + m.x[0] / sp[0],
                                            static_cast<double>(cg.y) + 0.5 + m.x[1] / sp[1],
                                            static_cast<double>(cg.z) + 0.5 + m.x[2] / sp[2]});
}

/// The cube's vertex v and, for the mesh (mesh.hpp), where its surface has several components
/// one vertex each (v takes the first's mesh position, mesh-only records follow), then a
/// vertex for each segment of a tube face on its upper faces.
template <class T>
void TileVertices<T>::pushWithComponents(const Cube& k, const IsoVertex& v) {
    if (k.components <= 1) {
        mVertices.push_back(v);
    } else {
        const int sharp = k.placed.type != VertexType::Smooth ? sharpComponent(k) : -1;
        for (int i = 0; i < k.components; ++i)
            meshRecord(k, v, k.componentEdges[static_cast<std::size_t>(i)], i, i == sharp);
    }
    if (mMeshComponents && (detail::ambiguousFaces(k.belowCorners) & 0x2au)) pushTubeFaces(k, v);
}

/// The component whose crossings' centroid lies nearest the cube's sharp vertex.
template <class T>
int TileVertices<T>::sharpComponent(const Cube& k) const {
    int best = -1;
    double nearest = 1e300;
    for (int i = 0; i < k.components; ++i) {
        Vec3d centroid{0.0, 0.0, 0.0};
        int n = 0;
        for (int j = 0; j < k.crossings; ++j)
            if (k.componentEdges[static_cast<std::size_t>(i)] >> k.crossingEdge[j] & 1u) {
                for (int d = 0; d < 3; ++d) centroid[d] += k.crossing[j][d];
                ++n;
            }
        double d2 = 0.0;
        for (int d = 0; d < 3; ++d) d2 += (centroid[d] / n - k.placed.x[d]) * (centroid[d] / n - k.placed.x[d]);
        if (d2 < nearest) {
            nearest = d2;
            best = i;
        }
    }
    return best;
}

/// The mesh's vertex of a surface component or segment from its crossings (the edges `edges`):
/// their centroid moved onto the selection's plane nearest it (placeForMesh of a smooth vertex);
/// a sharp vertex of the cube stays on its component (`sharp`). Record 0 is v itself.
template <class T>
void TileVertices<T>::meshRecord(const Cube& k, const IsoVertex& v, unsigned edges, int record, bool sharp) {
    const Vec3d& sp = mGeom.spacingMm;
    Vec3d own[12], centroid{0.0, 0.0, 0.0};
    std::size_t n = 0;
    for (int i = 0; i < k.crossings; ++i) {
        if (!(edges >> k.crossingEdge[i] & 1u)) continue;
        own[n++] = k.crossing[i];
        for (int d = 0; d < 3; ++d) centroid[d] += k.crossing[i][d];
    }
    for (int d = 0; d < 3; ++d) centroid[d] /= static_cast<double>(n);
    IsoVertex m;
    if (record == 0) {
        m = v;
    } else {
        m.cube = k.cg;
        m.belowCorners = v.belowCorners;
        m.selectedCount = v.selectedCount;
        m.meshComponent = static_cast<std::uint8_t>(record);
    }
    m.meshEdges = static_cast<std::uint16_t>(edges);
    const MeshPlacement p = sharp ? k.placed : placeOnOwnPlanes(centroid, own, n, centroid, VertexType::Smooth, {});
    setMeshPlacement(m, k.cg, p);
    if (record > 0) {
        for (int d = 0; d < 3; ++d) m.positionGrid[d] = static_cast<double>(k.cg[d]) + 0.5 + p.x[d] / sp[d];
        m.positionMm = m.meshPositionMm;
    }
    mVertices.push_back(m);
}

/// A mesh-only record for each segment of a tube face among the cube's upper faces.
template <class T>
void TileVertices<T>::pushTubeFaces(const Cube& k, const IsoVertex& v) {
    const Index3& c = k.c;
    int record = detail::kFaceVertexRecord;
    for (int axis = 0; axis < 3; ++axis) {
        if (!(detail::ambiguousFaces(k.belowCorners) >> (2 * axis + 1) & 1u) || c[axis] + 2 >= mGeom.dims[axis])
            continue;
        // The corners of the cube beyond: this one's upper face, and the samples past it.
        double next[8];
        for (int b = 0; b < 8; ++b) {
            if (!(b >> axis & 1)) {
                next[b] = k.value[b | 1 << axis];
                continue;
            }
            Index3 p{c.x + (b & 1), c.y + ((b >> 1) & 1), c.z + ((b >> 2) & 1)};
            p[axis] += 1;
            next[b] = scalarRow(p.y, p.z).value(p.x);
        }
        std::array<std::uint16_t, 2> segments{};
        if (!detail::tubeFace(k.value, next, mIso, axis, segments)) continue;
        for (const std::uint16_t edges : segments) meshRecord(k, v, edges, record++, false);
    }
}

/// Whether a row of cubes (y, z) may hold an active cube: one has bipolar-edge endpoints among
/// its vertices, so one of its four vertex rows has kRowHasNear.
bool rowMayBeActive(const BoxArray<std::uint8_t>& rf, Index y, Index z) {
    const std::uint8_t any = rf({0, y, z}) | rf({0, y + 1, z}) | rf({0, y, z + 1}) | rf({0, y + 1, z + 1});
    return any & kRowHasNear;
}

/// The active cubes of the row of cubes (y, z) within cubeBox, in x order, from the
/// below-isovalue bits of its four vertex rows (MarkBits layout: vertex x is bit kPad + x):
/// cube x is active unless its eight corners, bits x and x + 1 of each row, are all below or
/// all above.
void activeCubesInRow(const MarkBits& marks, const Box& cubeBox, Index y, Index z, std::vector<Index>& active) {
    static_assert(MarkBits::kPad == 64, "vertex x in word 1 + x / 64");
    const Index wordLo = (MarkBits::kPad + cubeBox.lo.x) / 64;
    const Index wordHi = (MarkBits::kPad + cubeBox.hi.x + 63) / 64;  // past the last cube's word
    const BoxArray<std::uint64_t>& below = marks.below;
    const std::uint64_t* rows[4] = {below.data() + below.offset({0, y, z}), below.data() + below.offset({0, y + 1, z}),
                                    below.data() + below.offset({0, y, z + 1}),
                                    below.data() + below.offset({0, y + 1, z + 1})};
    active.clear();
    for (Index w = wordLo; w < wordHi; ++w) {
        std::uint64_t allBelow = ~std::uint64_t{0}, anyBelow = 0;
        for (const std::uint64_t* bits : rows) {
            const std::uint64_t atX = bits[w], atX1 = (bits[w] >> 1) | (bits[w + 1] << 63);
            allBelow &= atX & atX1;
            anyBelow |= atX | atX1;
        }
        std::uint64_t word = anyBelow & ~allBelow;
        const Index bit0 = 64 * w - MarkBits::kPad;  // the cube x of bit 0
        if (bit0 < cubeBox.lo.x) word &= ~std::uint64_t{0} << (cubeBox.lo.x - bit0);
        if (bit0 + 64 > cubeBox.hi.x) word &= ~(~std::uint64_t{0} << (cubeBox.hi.x - bit0));
        for (; word; word &= word - 1) active.push_back(bit0 + detail::lowestBit(word));
    }
}

/// The samples of a cube's rows come from planes written long before (L3 or memory): the
/// rows y-2 .. y+3, z-2 .. z+3 of a row of cubes (x = the view's lowest), so that those of
/// the active cube two ahead are prefetched while this one is solved.
template <class T>
class RowPrefetch {
public:
    RowPrefetch(const BoxView<T>& scalars, const GridGeometry& geom) : mScalars(scalars), mGeom(geom) {}
    void setRows(Index y, Index z) {
        const Index x0 = mScalars.box().lo.x;
        for (int dz = 0; dz < 6; ++dz)
            for (int dy = 0; dy < 6; ++dy) {
                const Index py = y - 2 + dy, pz = z - 2 + dz;
                const bool corner = (dy == 0 || dy == 5) && (dz == 0 || dz == 5);
                const bool inGrid = py >= 0 && py < mGeom.dims.y && pz >= 0 && pz < mGeom.dims.z;
                mRows[dy + 6 * dz] = !corner && inGrid ? mScalars.data() + mScalars.offset({x0, py, pz}) : nullptr;
            }
    }
    void fetch(Index x) const {
        const Index px = x - mScalars.box().lo.x;
        for (const T* row : mRows)
            if (row) __builtin_prefetch(row + px);
    }

private:
    const BoxView<T>& mScalars;
    const GridGeometry& mGeom;
    const T* mRows[36];
};

}  // namespace

// The feature stage's kernel: the active cubes of each row of cubes, each placed by the
// tile's TileVertices.
template <class T>
void appendIsoVertices(const BoxView<T>& scalars, const MarkBits& marks, const GridGeometry& geom,
                       const Box& cubeBox, double isovalue, const FeatureParams& params,
                       FeatureCounts& counts, std::vector<IsoVertex>& vertices,
                       const BoxArray<std::uint8_t>* rowFlags) {
    TileVertices<T> tile(scalars, marks, geom, isovalue, params, counts, vertices);
    RowPrefetch<T> prefetch(scalars, geom);
    std::vector<Index> active;
    for (Index z = cubeBox.lo.z; z < cubeBox.hi.z; ++z)
        for (Index y = cubeBox.lo.y; y < cubeBox.hi.y; ++y) {
            if (rowFlags && !rowMayBeActive(*rowFlags, y, z)) continue;
            activeCubesInRow(marks, cubeBox, y, z, active);
            const std::size_t n = active.size();
            if (n > 2) prefetch.setRows(y, z);
            for (std::size_t k = 0; k < n; ++k) {
                if (k + 2 < n) prefetch.fetch(active[k + 2]);
                tile.vertexOf({active[k], y, z});
            }
        }
}

#define SHARPCT_INSTANTIATE(T)                                                                   \
    template void appendIsoVertices<T>(const BoxView<T>&, const MarkBits&, const GridGeometry&,  \
                                       const Box&, double, const FeatureParams&, FeatureCounts&, \
                                       std::vector<IsoVertex>&, const BoxArray<std::uint8_t>*);
SHARPCT_FOR_EACH_SCALAR_TYPE(SHARPCT_INSTANTIATE)
#undef SHARPCT_INSTANTIATE

std::vector<IsoVertex> computeIsoVertices(const Volume& volume, const MarkBits& marks,
                                          const Box& cubeBox, double isovalue,
                                          const FeatureParams& params, FeatureCounts& counts) {
    return visitScalarType(volume.scalarType(), [&](auto tag) {
        using T = decltype(tag);
        const BoxView<T> view(volume.data<T>(), volume.geometry().vertexBox());
        return computeIsoVertices(view, marks, volume.geometry(), cubeBox, isovalue, params,
                                  counts);
    });
}

std::vector<IsoVertex> computeIsoVertices(const Volume& volume, const GradientField& gradients,
                                          const BoxArray<std::uint8_t>& reliable,
                                          const Box& cubeBox, double isovalue,
                                          const FeatureParams& params, FeatureCounts& counts) {
    const GridGeometry& geom = volume.geometry();
    MarkBits bits(geom);
    markBitsInto(gradients.flags, reliable, geom.vertexBox(), bits);
    return computeIsoVertices(volume, bits, cubeBox, isovalue, params, counts);
}

}  // namespace sharpct
