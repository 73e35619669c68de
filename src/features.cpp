#include "sharpct/features.hpp"

#include "sharpct/band.hpp"
#include "sharpct/mesh.hpp"

#include "sharpct/volume.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <limits>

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

/// Whether the planes' unit normals, as angles about `edge`, leave a gap of at least gapDeg
/// between two of them (sorted around the circle the normals lie on).
bool hasNormalGap(const std::vector<PlaneSample>& planes, const Vec3d& edge, double gapDeg,
                  double spreadFactor) {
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
    std::vector<std::pair<double, double>> angles;  // angle, weight
    angles.reserve(planes.size());
    double total = 0.0;
    for (const PlaneSample& p : planes) {
        const Eigen::Vector3d g(p.gradient[0], p.gradient[1], p.gradient[2]);
        angles.emplace_back(std::atan2(g.dot(e2), g.dot(e1)), p.weight);
        total += p.weight;
    }
    std::sort(angles.begin(), angles.end());
    // A gap between two faces: each side holds a tenth of the planes' weight at least (a
    // stray plane far off does not make one), and the gap is wider than the spread of the
    // planes (of a tenth of the largest weight or more) on either side, times spreadFactor:
    // two faces rather than one curved surface sampled at grid rows or split by a band of
    // unreliable vertices, which leaves gaps too.
    const double gap = gapDeg * M_PI / 180.0, minSide = 0.1 * total;
    double maxWeight = 0.0;
    for (const auto& a : angles) maxWeight = std::max(maxWeight, a.second);
    auto spread = [&](std::size_t from, std::size_t to) {  // of planes [from, to)
        double lo = 1e9, hi = -1e9;
        for (std::size_t k = from; k < to; ++k)
            if (angles[k].second >= 0.1 * maxWeight) {
                lo = std::min(lo, angles[k].first);
                hi = std::max(hi, angles[k].first);
            }
        return hi >= lo ? hi - lo : 0.0;
    };
    double below = 0.0;
    for (std::size_t i = 0; i + 1 < angles.size(); ++i) {
        below += angles[i].second;
        const double width = angles[i + 1].first - angles[i].first;
        if (width >= gap && below >= minSide && total - below >= minSide &&
            width >= spreadFactor * std::max(spread(0, i + 1), spread(i + 1, angles.size())))
            return true;
    }
    return false;
}

}  // namespace

// The feature stage's kernel, long on purpose: it is the hottest loop after FINDRELIABLE,
// and its per-cube work (vertexOf: q and the edge crossings, the selection, the planes and
// their weights, the smooth shortcuts, the solve, the type and the mesh position) reuses
// state that lives across the cubes of a tile — the slot table of scalar rows and their
// cached samples, the selector's scratch, the plane vectors — which a split into functions
// would have to pass around or rebuild per cube. The steps are marked in order below; the
// pieces that stand alone (hasNormalGap, placeForMesh, solveVertex, smoothCone) are
// functions of their own.
template <class T>
void appendIsoVertices(const BoxView<T>& scalars, const MarkBits& marks, const GridGeometry& geom,
                       const Box& cubeBox, double isovalue, const FeatureParams& params,
                       FeatureCounts& counts, std::vector<IsoVertex>& vertices,
                       const BoxArray<std::uint8_t>* rowFlags) {
    GradientSelector selector(marks, geom, params.select);
    std::vector<GradientSelector::Selected> selected;
    std::vector<PlaneSample> planes;
    const Vec3d& sp = geom.spacingMm;
    // Gradients are recomputed from the scalars (the streaming engine does not keep them).
    // A grid row's ScalarRow is kept in a slot of a table indexed by (y, z) modulo a power
    // of two at least the region's side: cubes along a row share their region's rows, and
    // the next row of cubes shares all but a row or plane of them.
    const Index r = params.select.regionRadius, side = 2 * r + 2;
    Index tableSide = 1;
    while (tableSide < side) tableSide *= 2;
    const Index mask = tableSide - 1;
    // Each slot also keeps the last samples it made, by x modulo kCachedSamples: a candidate
    // is tested by the dozen or so cubes around it, which then skip its five row reads and
    // three divisions (feature stage -5 % on (a)).
    constexpr Index kCachedSamples = 16;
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
    std::vector<Slot> sampleRows(static_cast<std::size_t>(tableSide * tableSide));
    auto scalarRow = [&](Index y, Index z) -> Slot& {
        Slot& slot = sampleRows[static_cast<std::size_t>((y & mask) + tableSide * (z & mask))];
        if (slot.y != y || slot.z != z) {
            slot.row = ScalarRow<T>(scalars, geom, y, z, isovalue, params.crossingAnchors);
            slot.y = y;
            slot.z = z;
            std::fill_n(slot.cachedX, kCachedSamples, std::numeric_limits<Index>::min());
        }
        return slot;
    };

    const double weightRadius = params.planeWeightRadiusVoxels;
    // A solution within farLimitCubes cube widths of q (inside the cube) is not far.
    const Vec3d nearReachMm{params.farLimitCubes * sp[0], params.farLimitCubes * sp[1],
                            params.farLimitCubes * sp[2]};
    // Solve every vertex only where vertices.ply wants smooth ones' solved points; a mesh
    // alone takes a smooth vertex's mesh position, which needs no solve.
    const bool solveSmooth = params.smoothVertices && params.solveSmoothVertices;
    const SmoothCone cone =
        solveSmooth ? SmoothCone{} : smoothCone(params.eigenThreshold, nearReachMm);
    const double maxDistance2 = cone.maxDistanceMm * cone.maxDistanceMm;
    const Vec3d halfCubeMm{0.5 * sp[0], 0.5 * sp[1], 0.5 * sp[2]};
    const double ownToleranceMm = kMeshOwnPlaneVoxels * std::min({sp[0], sp[1], sp[2]});
    std::vector<PlaneSample> ownPlanes;
    const bool meshComponents = params.smoothVertices && params.meshComponents;
    auto vertexOf = [&](const Index3& c) {
        ++counts.activeCubes;
        const Index3 cg = c + geom.indexBase;  // the cube as reported (a window's: its grid's)
        // q: centroid of the bipolar edges' linear-interpolation points, in mm relative to the
        // cube centre (a local frame keeps the solve accurate far from the origin).
        Vec3d q{0.0, 0.0, 0.0};
        Vec3d crossing[12];
        int crossingEdge[12];  // the cube edge of each crossing (detail::kCubeEdgeCorners)
        int crossings = 0;
        double value[8];
        unsigned belowCorners = 0;
        for (int b = 0; b < 8; ++b) {
            value[b] = scalarRow(c.y + ((b >> 1) & 1), c.z + ((b >> 2) & 1)).value(c.x + (b & 1));
            belowCorners |= (value[b] < isovalue ? 1u : 0u) << b;
        }
        for (int k = 0; k < 12; ++k) {
            const int* e = detail::kCubeEdgeCorners[k];
            const double s0 = value[e[0]], s1 = value[e[1]];
            if ((s0 < isovalue) == (s1 < isovalue)) continue;
            const double t = (isovalue - s0) / (s1 - s0);
            for (int d = 0; d < 3; ++d) {
                const double g0 = (e[0] >> d) & 1, g1 = (e[1] >> d) & 1;
                crossing[crossings][d] = ((1.0 - t) * g0 + t * g1 - 0.5) * sp[d];
                q[d] += crossing[crossings][d];
            }
            crossingEdge[crossings++] = k;
        }
        for (int d = 0; d < 3; ++d) q[d] /= crossings;
        std::array<std::uint16_t, 4> componentEdges{};
        const int components = meshComponents ? detail::surfaceComponents(belowCorners, detail::joinedFaces(value, isovalue),
                                                                           componentEdges)
                                              : 1;

        selected.clear();
        // The selected plane nearest q (the first of the nearest): its gradient, g.(q - p) + s -
        // sigma and |g|^2. A smooth vertex's mesh position is q moved onto it (placeForMesh's
        // smooth rule, here without the planes: a settled cube does not build them).
        Vec3d nearG{};
        double nearH = 0.0, nearGg = 0.0;
        bool settled = false;  // certainly smooth and not far, unsolved (placed at its mesh position)
        if (cone.usable || params.smoothVertices) {
            // Without a smooth solve (features only, or a mesh alone) the selected planes' cone
            // settles most smooth cubes.
            bool inCone = true;
            double m0 = 0.0, m1 = 0.0, m2 = 0.0, mm = -1.0;  // m: the first plane's gradient
            selector.select(
                c, scalarRow, selected, [&](double g0, double g1, double g2, double atCentre) {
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
                    if (params.smoothVertices && (nearGg == 0.0 || h * h * nearGg < nearH * nearH * gg)) {
                        nearG = {g0, g1, g2};
                        nearH = h;
                        nearGg = gg;
                    }
                });
            if (cone.usable && inCone && !selected.empty()) {
                if (!params.smoothVertices) {
                    ++counts.smooth;
                    return;
                }
                settled = true;
            }
        } else {
            selector.select(c, scalarRow, selected);
        }
        const auto ontoNearest = [&]() {
            const double gl = std::sqrt(nearGg), t = nearH / nearGg;
            return MeshPlacement{{q[0] - t * nearG[0], q[1] - t * nearG[1], q[2] - t * nearG[2]},
                                 VertexType::Smooth,
                                 {-nearG[0] / gl, -nearG[1] / gl, -nearG[2] / gl}};
        };
        planes.clear();
        // A settled cube needs its planes only for the mesh's further components and tube faces.
        const bool planesNeeded =
            !settled || components > 1 || (meshComponents && (detail::ambiguousFaces(belowCorners) & 0x2au));
        for (const GradientSelector::Selected& v : selected) {
            if (!planesNeeded) break;
            const Index3& w = v.w;
            const Vec3f& g = v.gradient;
            PlaneSample& p = planes.emplace_back();
            p.pointMm = {(static_cast<double>(w.x - c.x) - 0.5) * sp[0],
                         (static_cast<double>(w.y - c.y) - 0.5) * sp[1],
                         (static_cast<double>(w.z - c.z) - 0.5) * sp[2]};
            p.gradient = {g[0], g[1], g[2]};
            p.scalar = v.value;
            if (weightRadius > 0.0) {
                const double gx = p.pointMm[0] / sp[0], gy = p.pointMm[1] / sp[1], gz = p.pointMm[2] / sp[2];
                p.weight = std::sqrt(gx * gx + gy * gy + gz * gz);  // grid units
            }
        }
        if (weightRadius > 0.0 && !planes.empty() && !settled) {
            // Distances (in weight) relative to the nearest plane's.
            double nearest = planes[0].weight;
            for (const PlaneSample& p : planes) nearest = std::min(nearest, p.weight);
            for (PlaneSample& p : planes) {
                const double d = (p.weight - nearest) / weightRadius;
                p.weight = std::exp(-0.5 * d * d);
            }
        }
        const auto setMeshPlacement = [&](IsoVertex& v, const MeshPlacement& m) {
            v.meshType = m.type;
            // The normal in the world frame, as the positions: the map's linear part applied
            // to the physical normal's grid-unit steps.
            const Vec3d o = geom.worldFromGrid({0.0, 0.0, 0.0});
            const Vec3d n = geom.worldFromGrid({m.normal[0] / sp[0], m.normal[1] / sp[1], m.normal[2] / sp[2]});
            for (int d = 0; d < 3; ++d) v.meshNormal[d] = static_cast<float>(n[d] - o[d]);
            v.meshPositionMm = geom.worldFromGrid({static_cast<double>(cg.x) + 0.5 + m.x[0] / sp[0],
                                                   static_cast<double>(cg.y) + 0.5 + m.x[1] / sp[1],
                                                   static_cast<double>(cg.z) + 0.5 + m.x[2] / sp[2]});
        };
        MeshPlacement placed;  // the cube's vertex's, of all its crossings
        // The mesh's vertex of a surface component or segment from its crossings (the edges
        // `edges`): their centroid moved onto the selection's plane nearest it (placeForMesh of
        // a smooth vertex); a sharp vertex of the cube stays on the component whose crossings'
        // centroid lies nearest it (`sharp`).
        const auto meshRecord = [&](const IsoVertex& v, unsigned edges, int record, bool sharp) {
            Vec3d own[12], centroid{0.0, 0.0, 0.0};
            std::size_t n = 0;
            for (int i = 0; i < crossings; ++i) {
                if (!(edges >> crossingEdge[i] & 1u)) continue;
                own[n++] = crossing[i];
                for (int d = 0; d < 3; ++d) centroid[d] += crossing[i][d];
            }
            for (int d = 0; d < 3; ++d) centroid[d] /= static_cast<double>(n);
            IsoVertex m;
            if (record == 0) {
                m = v;
            } else {
                m.cube = cg;
                m.belowCorners = v.belowCorners;
                m.selectedCount = v.selectedCount;
                m.meshComponent = static_cast<std::uint8_t>(record);
            }
            m.meshEdges = static_cast<std::uint16_t>(edges);
            const MeshPlacement p = sharp ? placed
                                          : placeForMesh(planes.data(), planes.size(), isovalue, centroid, own, n,
                                                         halfCubeMm, centroid, VertexType::Smooth, {},
                                                         params.eigenThreshold, ownToleranceMm, ownPlanes);
            setMeshPlacement(m, p);
            if (record > 0) {
                for (int d = 0; d < 3; ++d) m.positionGrid[d] = static_cast<double>(cg[d]) + 0.5 + p.x[d] / sp[d];
                m.positionMm = m.meshPositionMm;
            }
            vertices.push_back(m);
        };
        // The cube's vertex v and, for the mesh (mesh.hpp), where its surface has several
        // components one vertex each (v takes the first's mesh position, mesh-only records
        // follow), then a vertex for each segment of a tube face on its upper faces.
        const auto pushWithComponents = [&](IsoVertex& v) {
            if (components <= 1) vertices.push_back(v);
            int sharpComponent = -1;
            if (components > 1 && placed.type != VertexType::Smooth) {
                double nearest = 1e300;
                for (int k = 0; k < components; ++k) {
                    Vec3d centroid{0.0, 0.0, 0.0};
                    int n = 0;
                    for (int i = 0; i < crossings; ++i)
                        if (componentEdges[static_cast<std::size_t>(k)] >> crossingEdge[i] & 1u) {
                            for (int d = 0; d < 3; ++d) centroid[d] += crossing[i][d];
                            ++n;
                        }
                    double d2 = 0.0;
                    for (int d = 0; d < 3; ++d) d2 += (centroid[d] / n - placed.x[d]) * (centroid[d] / n - placed.x[d]);
                    if (d2 < nearest) {
                        nearest = d2;
                        sharpComponent = k;
                    }
                }
            }
            for (int k = 0; k < components && components > 1; ++k)
                meshRecord(v, componentEdges[static_cast<std::size_t>(k)], k, k == sharpComponent);
            if (!meshComponents || !(detail::ambiguousFaces(belowCorners) & 0x2au)) return;
            int record = detail::kFaceVertexRecord;
            for (int axis = 0; axis < 3; ++axis) {
                if (!(detail::ambiguousFaces(belowCorners) >> (2 * axis + 1) & 1u) || c[axis] + 2 >= geom.dims[axis])
                    continue;
                // The corners of the cube beyond: this one's upper face, and the samples past it.
                double next[8];
                for (int b = 0; b < 8; ++b) {
                    if (!(b >> axis & 1)) {
                        next[b] = value[b | 1 << axis];
                        continue;
                    }
                    Index3 p{c.x + (b & 1), c.y + ((b >> 1) & 1), c.z + ((b >> 2) & 1)};
                    p[axis] += 1;
                    next[b] = scalarRow(p.y, p.z).value(p.x);
                }
                std::array<std::uint16_t, 2> segments{};
                if (!detail::tubeFace(value, next, isovalue, axis, segments)) continue;
                for (const std::uint16_t edges : segments) meshRecord(v, edges, record++, false);
            }
        };
        VertexSolve solved;
        if (!settled) {
            solved = solveSmooth ? solveVertex(planes.data(), planes.size(), isovalue, q, params.eigenThreshold)
                                 : solveVertexUnlessSmooth(planes.data(), planes.size(), isovalue, q,
                                                           params.eigenThreshold, nearReachMm);
            if (!solved.solved && !params.smoothVertices) {  // certainly smooth and not far: counted, not placed
                ++counts.smooth;
                return;
            }
            settled = !solved.solved;
        }
        if (settled) {  // a mesh without vertices.ply: the smooth vertex at its mesh position
            IsoVertex v;
            v.cube = cg;
            v.belowCorners = static_cast<std::uint8_t>(belowCorners);
            v.selectedCount = static_cast<std::uint8_t>(std::min<std::size_t>(selected.size(), 255));
            const MeshPlacement& m = placed =
                nearGg > 0.0 ? ontoNearest()
                             : placeForMesh(planes.data(), planes.size(), isovalue, q, crossing,
                                               static_cast<std::size_t>(crossings), halfCubeMm, q, VertexType::Smooth,
                                               {}, params.eigenThreshold, ownToleranceMm, ownPlanes);
            setMeshPlacement(v, m);
            for (int d = 0; d < 3; ++d) v.positionGrid[d] = static_cast<double>(cg[d]) + 0.5 + m.x[d] / sp[d];
            v.positionMm = v.meshPositionMm;
            ++counts.smooth;
            pushWithComponents(v);
            return;
        }

        VertexSolve solve = solved;
        if (solve.solved && solve.largeValues == 3 && params.cornerThreshold > params.eigenThreshold &&
            solve.singularValues[2] <= params.cornerThreshold * solve.singularValues[0])  // an edge
            solve = solveVertex(planes.data(), planes.size(), isovalue, q,
                                solve.singularValues[2] / solve.singularValues[0]);
        if (params.edgeGapDeg > 0.0 && solve.solved && solve.largeValues == 2 &&
            !hasNormalGap(planes, solve.edgeDirection, params.edgeGapDeg, params.edgeGapSpreadFactor))
            solve = solveVertex(planes.data(), planes.size(), isovalue, q, 1.0 - 1e-12);
        IsoVertex v;
        v.cube = cg;
        v.belowCorners = static_cast<std::uint8_t>(belowCorners);
        v.selectedCount = static_cast<std::uint8_t>(std::min<std::size_t>(selected.size(), 255));
        Vec3d x = solve.x;
        int type = solve.largeValues;
        if (planes.empty()) {
            ++counts.fallbackNoGradient;
            v.fallback = true;
            x = q;
            type = 1;
        } else {
            bool far = false;
            for (int d = 0; d < 3; ++d) {
                const double u = x[d] / sp[d] + 0.5;  // grid units from the cube's min corner
                far = far || u < -params.farLimitCubes || u > 1.0 + params.farLimitCubes;
            }
            if (far) {
                ++counts.fallbackFar;
                v.fallback = true;
                x = q;
                type = 1;
            }
        }
        v.type = static_cast<VertexType>(std::clamp(type, 1, 3));
        if (v.type == VertexType::Edge) {
            const Vec3d e = geom.worldVector(solve.edgeDirection);
            v.direction = {static_cast<float>(e[0]), static_cast<float>(e[1]),
                           static_cast<float>(e[2])};
        }
        for (int d = 0; d < 3; ++d)
            v.positionGrid[d] = static_cast<double>(cg[d]) + 0.5 + x[d] / sp[d];
        v.positionMm = geom.worldFromGrid(v.positionGrid);
        if (params.smoothVertices) {
            placed = v.type == VertexType::Smooth && nearGg > 0.0
                         ? ontoNearest()
                         : placeForMesh(planes.data(), planes.size(), isovalue, q, crossing,
                                        static_cast<std::size_t>(crossings), halfCubeMm, x, v.type,
                                        solve.edgeDirection, params.eigenThreshold, ownToleranceMm, ownPlanes);
            setMeshPlacement(v, placed);
        }
        switch (v.type) {
            case VertexType::Smooth: ++counts.smooth; break;
            case VertexType::Edge: ++counts.edge; break;
            case VertexType::Corner: ++counts.corner; break;
        }
        if (v.type != VertexType::Smooth || params.smoothVertices) pushWithComponents(v);
    };

    // Active cubes, found a row of cubes at a time from the below-isovalue bits of its four
    // vertex rows (MarkBits layout: vertex x is bit kPad + x): cube x is active unless its
    // eight corners, bits x and x + 1 of each row, are all below or all above.
    static_assert(MarkBits::kPad == 64, "vertex x in word 1 + x / 64");
    std::vector<Index> activeInRow;
    const T* prefetchRows[36];  // rows y-2 .. y+3, z-2 .. z+3 of a row of cubes, at x = viewX0
    const Index viewX0 = scalars.box().lo.x;
    const Index wordLo = (MarkBits::kPad + cubeBox.lo.x) / 64;
    const Index wordHi = (MarkBits::kPad + cubeBox.hi.x + 63) / 64;  // past the last cube's word
    for (Index z = cubeBox.lo.z; z < cubeBox.hi.z; ++z)
        for (Index y = cubeBox.lo.y; y < cubeBox.hi.y; ++y) {
            if (rowFlags) {  // an active cube has bipolar-edge endpoints among its vertices
                const BoxArray<std::uint8_t>& rf = *rowFlags;
                const std::uint8_t any = rf({0, y, z}) | rf({0, y + 1, z}) | rf({0, y, z + 1}) |
                                         rf({0, y + 1, z + 1});
                if (!(any & kRowHasNear)) continue;
            }
            const BoxArray<std::uint64_t>& below = marks.below;
            const std::uint64_t* rows[4] = {below.data() + below.offset({0, y, z}),
                                            below.data() + below.offset({0, y + 1, z}),
                                            below.data() + below.offset({0, y, z + 1}),
                                            below.data() + below.offset({0, y + 1, z + 1})};
            activeInRow.clear();
            for (Index w = wordLo; w < wordHi; ++w) {
                std::uint64_t allBelow = ~std::uint64_t{0}, anyBelow = 0;
                for (const std::uint64_t* bits : rows) {
                    const std::uint64_t atX = bits[w], atX1 = (bits[w] >> 1) | (bits[w + 1] << 63);
                    allBelow &= atX & atX1;
                    anyBelow |= atX | atX1;
                }
                std::uint64_t active = anyBelow & ~allBelow;
                const Index bit0 = 64 * w - MarkBits::kPad;  // the cube x of bit 0
                if (bit0 < cubeBox.lo.x) active &= ~std::uint64_t{0} << (cubeBox.lo.x - bit0);
                if (bit0 + 64 > cubeBox.hi.x)
                    active &= ~(~std::uint64_t{0} << (cubeBox.hi.x - bit0));
                for (; active; active &= active - 1)
                    activeInRow.push_back(bit0 + detail::lowestBit(active));
            }
            if (activeInRow.empty()) continue;
            // The samples of a cube's rows come from planes written long before (L3 or
            // memory): prefetch those of the active cube two ahead while this one is solved.
            const std::size_t n = activeInRow.size();
            for (int dz = 0; dz < 6 && n > 2; ++dz)
                for (int dy = 0; dy < 6; ++dy) {
                    const Index py = y - 2 + dy, pz = z - 2 + dz;
                    const bool corner = (dy == 0 || dy == 5) && (dz == 0 || dz == 5);
                    const bool inGrid = py >= 0 && py < geom.dims.y && pz >= 0 && pz < geom.dims.z;
                    prefetchRows[dy + 6 * dz] =
                        !corner && inGrid ? scalars.data() + scalars.offset({viewX0, py, pz})
                                          : nullptr;
                }
            for (std::size_t k = 0; k < n; ++k) {
                if (k + 2 < n) {
                    const Index px = activeInRow[k + 2] - viewX0;
                    for (const T* row : prefetchRows)
                        if (row) __builtin_prefetch(row + px);
                }
                vertexOf({activeInRow[k], y, z});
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
