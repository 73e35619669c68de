// Tests of mesh.hpp: the dual surface on the isosurface vertices, on analytic fields (a sphere,
// the paper's synthetic fields) and a CT phantom, checked for topology (closed, manifold,
// Euler characteristic), orientation against the true gradient, and accuracy at sharp edges.
#include "sharpct/mesh.hpp"

#include "sharpct/io/mesh_writer.hpp"
#include "sharpct/job.hpp"
#include "sharpct/phantom.hpp"
#include "sharpct/pipeline.hpp"
#include "sharpct/stats.hpp"
#include "sharpct/synth.hpp"

#include "support/temp_dir.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>
#include <utility>

using namespace sharpct;

namespace {

Vec3d sub(const Vec3d& a, const Vec3d& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3d cross(const Vec3d& a, const Vec3d& b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double dot(const Vec3d& a, const Vec3d& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
double norm(const Vec3d& a) { return std::sqrt(dot(a, a)); }
Vec3d unit(const Vec3d& a) {
    const double l = norm(a);
    return {a[0] / l, a[1] / l, a[2] / l};
}
Vec3d normalOf(const MeshTriangle& t) {
    return cross(sub(t.positionMm[1], t.positionMm[0]), sub(t.positionMm[2], t.positionMm[0]));
}
Vec3d centroid(const MeshTriangle& t) {
    Vec3d c{};
    for (const Vec3d& p : t.positionMm)
        for (int d = 0; d < 3; ++d) c[d] += p[d] / 3.0;
    return c;
}
double degrees(double cosine) { return std::acos(std::clamp(cosine, -1.0, 1.0)) * 180.0 / M_PI; }

struct Mesh {
    std::vector<IsoVertex> vertices;
    std::vector<MeshTriangle> triangles;
    GridGeometry geometry;
};

/// The in-core pipeline's vertices (every active cube's) and their mesh, smoothed so.
Mesh meshWithSmoothing(const Volume& volume, double isovalue, const Vec3d& smoothing) {
    Parameters p;
    p.isovalue = isovalue;
    p.minGradient = 1e-3;
    p.smoothSigmaVoxels = smoothing;
    p.features.meshComponents = true;
    Mesh m;
    m.vertices = runInCore(volume, p).vertices;
    m.geometry = volume.geometry();
    m.triangles = buildMesh(m.vertices, m.geometry);
    return m;
}

/// ... with the job's default smoothing for the volume.
Mesh meshOf(const Volume& volume, double isovalue) {
    return meshWithSmoothing(volume, isovalue, chooseSmoothing(samplePlanes(volume, isovalue)));
}

/// Edges and their use: each undirected edge's triangle count, and whether its two uses run
/// in opposite directions (consistent orientation).
struct Topology {
    Index vertices = 0, edges = 0, faces = 0;
    Index boundaryEdges = 0, nonManifoldEdges = 0, misorientedEdges = 0;
    Index euler() const { return vertices - edges + faces; }
};

Topology topologyOf(const std::vector<MeshTriangle>& triangles) {
    std::map<std::pair<std::uint64_t, std::uint64_t>, std::pair<int, int>> edges;  // uses, forward
    std::vector<std::uint64_t> used;
    for (const MeshTriangle& t : triangles)
        for (int k = 0; k < 3; ++k) {
            const std::uint64_t a = t.vertex[k], b = t.vertex[(k + 1) % 3];
            auto& e = edges[{std::min(a, b), std::max(a, b)}];
            e.first += 1;
            e.second += a < b ? 1 : 0;
            used.push_back(a);
        }
    std::sort(used.begin(), used.end());
    Topology topo;
    topo.vertices = std::unique(used.begin(), used.end()) - used.begin();
    topo.edges = static_cast<Index>(edges.size());
    topo.faces = static_cast<Index>(triangles.size());
    for (const auto& [key, e] : edges) {
        topo.boundaryEdges += e.first == 1;
        topo.nonManifoldEdges += e.first > 2;
        topo.misorientedEdges += e.first == 2 && e.second != 1;
    }
    return topo;
}

void expectClosedManifold(const Topology& t, Index euler, const std::string& what) {
    EXPECT_EQ(t.boundaryEdges, 0) << what;
    EXPECT_EQ(t.nonManifoldEdges, 0) << what;
    EXPECT_EQ(t.misorientedEdges, 0) << what;
    EXPECT_EQ(t.euler(), euler) << what << ": V " << t.vertices << " E " << t.edges << " F " << t.faces;
}

/// Triangles whose normal is not against the true gradient (outward: towards lower values) at
/// their centroid; those where gradient is undefined are skipped. Also the smallest area.
struct Orientation {
    Index flipped = 0, checked = 0, over91 = 0, over100 = 0, over135 = 0;
    double minAreaMm2 = 1e300;
};
template <class Gradient>
Orientation orientationOf(const std::vector<MeshTriangle>& triangles, Gradient gradient) {
    Orientation o;
    for (const MeshTriangle& t : triangles) {
        const Vec3d n = normalOf(t);
        o.minAreaMm2 = std::min(o.minAreaMm2, norm(n) / 2.0);
        const Vec3d g = gradient(centroid(t));
        if (norm(g) == 0.0) continue;
        ++o.checked;
        o.flipped += dot(n, g) >= 0.0;
        const double angle = degrees(-dot(n, g) / (norm(n) * norm(g)));
        o.over91 += angle > 91.0;
        o.over100 += angle > 100.0;
        o.over135 += angle > 135.0;
    }
    return o;
}

/// The float field f(x) on an n^3 grid of 1 mm (x the vertex's position).
template <class Field>
Volume fieldVolume(Index n, Field&& f) {
    GridGeometry g;
    g.dims = {n, n, n};
    Volume v(g, ScalarType::Float32);
    float* s = v.data<float>();
    forEach(g.vertexBox(), [&](const Index3& p) {
        const Vec3d x{static_cast<double>(p.x), static_cast<double>(p.y), static_cast<double>(p.z)};
        s[g.linearVertex(p)] = static_cast<float>(f(x));
    });
    return v;
}

Volume sphereVolume(Index n, double radius, const Vec3d& centre) {
    return fieldVolume(n, [&](const Vec3d& x) { return norm(sub(x, centre)) - radius; });
}

// ------------------------------------------------------------------------------------------
// The split rule

const std::array<Vec3d, 4> kNoNormals{};  // as at sharp vertices: no face normal

TEST(MeshSplit, ACreaseThroughTwoOppositeSharpVerticesIsKept) {
    // A 90-degree crease along z through q0 and q2; q1 on the face y = 0, q3 on x = 0. The
    // quad faces out of the corner, (1, 1, 0) (counter-clockwise seen from there).
    const std::array<Vec3d, 4> q = {Vec3d{0, 0, 0}, Vec3d{0, 1, 0.5}, Vec3d{0, 0, 1}, Vec3d{1, 0, 0.5}};
    const Vec3d facing{1, 1, 0};
    EXPECT_EQ(detail::splitDiagonal(q, {true, false, true, false}, kNoNormals, facing), 0);
    // The same crease through q1 and q3 (the quad's vertices rotated by one).
    const std::array<Vec3d, 4> r = {q[3], q[0], q[1], q[2]};
    EXPECT_EQ(detail::splitDiagonal(r, {false, true, false, true}, kNoNormals, facing), 1);
}

TEST(MeshSplit, ACreaseAlongTheSidesKeepsThemAndMakesNoSliver) {
    // q0, q1, q2 on a crease in the plane z = 0 (zigzagging a little, as placed vertices do),
    // q3 on the face: the split along q1-q3 keeps the crease on the quad's sides; along q0-q2
    // it would make the sliver (q0, q1, q2).
    const std::array<Vec3d, 4> q = {Vec3d{0, 0, 0}, Vec3d{1, 0.05, 0}, Vec3d{2, 0, 0}, Vec3d{1, 1, 0}};
    const Vec3d facing{0, 0, -1};  // the order above is clockwise seen from +z
    EXPECT_EQ(detail::splitDiagonal(q, {true, true, true, false}, kNoNormals, facing), 1);
}

TEST(MeshSplit, ASplitWithATriangleFacingBackIsAvoided) {
    // A non-convex quad (q2 pulled in past the diagonal q1-q3): along q1-q3 the triangle
    // (q1, q2, q3) faces back, along q0-q2 both face +z. The crease rule would take q1-q3.
    const std::array<Vec3d, 4> q = {Vec3d{0, 0, 0}, Vec3d{1, 0, 0}, Vec3d{0.3, 0.3, 0}, Vec3d{0, 1, 0}};
    EXPECT_EQ(detail::splitDiagonal(q, {false, true, false, true}, kNoNormals, Vec3d{0, 0, 1}), 0);
}

TEST(MeshSplit, ASmoothQuadTakesTheSplitThatFoldsLeast) {
    // A flat quad (a tie), and one with q2 lifted.
    const std::array<Vec3d, 4> flat = {Vec3d{0, 0, 0}, Vec3d{1, 0, 0}, Vec3d{1, 1, 0}, Vec3d{0, 1, 0}};
    const Vec3d up{0, 0, 1};
    EXPECT_EQ(detail::splitDiagonal(flat, {false, false, false, false}, kNoNormals, up), 0);  // tie: q0-q2
    const std::array<Vec3d, 4> folded = {Vec3d{0, 0, 0}, Vec3d{1, 0, 0}, Vec3d{1, 1, 1}, Vec3d{0, 1, 0}};
    // Along q0-q2 the triangles' normals are (0,-1,1) and (-1,0,1) (cos 0.5); along q1-q3,
    // (-1,-1,1) and (0,0,1) (cos 0.577).
    EXPECT_EQ(detail::splitDiagonal(folded, {false, false, false, false}, kNoNormals, up), 1);
}

TEST(MeshSplit, ATwistedQuadAtACreaseTakesTheSplitThatAgreesWithItsFaceNormals) {
    // A crease along y at x = z = 0 between the faces z = 0 (x > 0, outward +z) and x = 0
    // (z < 0, outward -x); c0, c1 on it, f0 on the top face at c0's y, f1 on the side face at
    // c1's y. The quad (f0, f1, c1, c0) is twisted across the crease: split f0-c1 leaves
    // (f0, c1, c0) lying on the top face upside down; split f1-c0 puts (f1, c1, c0) on the side face.
    const std::array<Vec3d, 4> q = {Vec3d{0.5, 1, 0}, Vec3d{0, 0, -0.5}, Vec3d{0, 0, 0}, Vec3d{0, 1, 0}};
    const std::array<Vec3d, 4> n = {Vec3d{0, 0, 1}, Vec3d{-1, 0, 0}, Vec3d{}, Vec3d{}};
    const std::array<bool, 4> sharp = {false, false, true, true};
    EXPECT_EQ(detail::splitDiagonal(q, sharp, n, Vec3d{-1, 0, 1}), 1);
}

// ------------------------------------------------------------------------------------------
// Surface components of a cube (detail::surfaceComponents, joinedFaces)

int popcount(unsigned x) { return __builtin_popcount(x); }

TEST(MeshComponents, OneCornerBelowIsOneComponentOfItsThreeEdges) {
    std::array<std::uint16_t, 4> e{};
    ASSERT_EQ(detail::surfaceComponents(1u << 5, 0, e), 1);
    EXPECT_EQ(e[0], (1u << detail::cubeEdge(0, 4)) | (1u << detail::cubeEdge(1, 5)) | (1u << detail::cubeEdge(2, 1)));
    EXPECT_EQ(detail::surfaceComponents(0, 0, e), 0);
    EXPECT_EQ(detail::surfaceComponents(0xff, 0, e), 0);
}

TEST(MeshComponents, ACheckerboardFaceIsOneComponentOrTwoAsItsRuleSays) {
    // Corners 0 and 3 below: the face z = 0 (bit 4) is ambiguous.
    const unsigned below = 1u << 0 | 1u << 3;
    std::array<std::uint16_t, 4> e{};
    ASSERT_EQ(detail::surfaceComponents(below, 0, e), 2);  // separated: a cap on each corner
    EXPECT_EQ(e[0], (1u << 0) | (1u << 4) | (1u << 8));     // corner 0's edges (x, y, z)
    EXPECT_EQ(e[1], (1u << 1) | (1u << 5) | (1u << 11));    // corner 3's: 2-3, 1-3, 3-7
    ASSERT_EQ(detail::surfaceComponents(below, 1u << 4, e), 1);  // joined through the face
    EXPECT_EQ(popcount(e[0]), 6);
    // Bits of other faces do not matter: only ambiguous faces are read.
    EXPECT_EQ(detail::surfaceComponents(below, 1u << 5 | 1u << 1, e), 2);
}

TEST(MeshComponents, TwoCornersOnABodyDiagonalAreTwoComponents) {
    std::array<std::uint16_t, 4> e{};
    ASSERT_EQ(detail::surfaceComponents(1u << 0 | 1u << 7, 0, e), 2);
    EXPECT_EQ(popcount(e[0]), 3);
    EXPECT_EQ(popcount(e[1]), 3);
    EXPECT_EQ(e[0] & e[1], 0);
}

TEST(MeshComponents, FourCornersApartOnEveryFaceAreFourComponentsWhicheverWayTheFacesGo) {
    // Corners 0, 3, 5, 6 (no two share an edge): every face is ambiguous.
    const unsigned below = 1u << 0 | 1u << 3 | 1u << 5 | 1u << 6;
    std::array<std::uint16_t, 4> e{};
    EXPECT_EQ(detail::surfaceComponents(below, 0, e), 4);     // a cap on each below corner
    EXPECT_EQ(detail::surfaceComponents(below, 0x3f, e), 4);  // a cap on each corner above
    for (const std::uint16_t x : e) EXPECT_EQ(popcount(x), 3);
    EXPECT_EQ(e[0] | e[1] | e[2] | e[3], 0xfff);
}

TEST(MeshComponents, TheDeciderReadsAFacesFourSamplesAlike) {
    // Corners 0, 3 below on the face z = 0; the saddle of the bilinear interpolant
    // (v0 v3 - v1 v2) / (v0 + v3 - v1 - v2) decides: -0.25 joined, +0.25 apart.
    double value[8] = {-1.0, 0.5, 0.5, -1.0, 2.0, 2.0, 2.0, 2.0};
    EXPECT_EQ(detail::joinedFaces(value, 0.0), 1u << 4);
    value[1] = value[2] = 1.5;
    EXPECT_EQ(detail::joinedFaces(value, 0.0), 0u);
    // The same face as the top face (z = 1) of the cube below it: decided alike.
    double under[8] = {2.0, 2.0, 2.0, 2.0, -1.0, 0.5, 0.5, -1.0};
    EXPECT_EQ(detail::joinedFaces(under, 0.0), 1u << 5);
    // A face that is not ambiguous has no bit, whatever its saddle.
    double plain[8] = {-1.0, -1.0, 0.5, 0.5, 2.0, 2.0, 2.0, 2.0};
    EXPECT_EQ(detail::joinedFaces(plain, 0.0), 0u);
}

// ------------------------------------------------------------------------------------------
// Mesh placement (vertex.hpp placeForMesh)

/// Planes of the wedge {z <= 0} and {x <= 0} meeting on the y axis (field: max(x, z), the
/// isovalue 0), as unit-gradient samples at points on the faces.
std::vector<PlaneSample> wedgePlanes() {
    std::vector<PlaneSample> planes;
    for (double t : {0.5, 1.5, 2.5}) {
        planes.push_back({{-t, 0.0, 0.0}, {0.0, 0.0, 1.0}, 0.0});  // top face z = 0, x < 0
        planes.push_back({{0.0, 0.0, -t}, {1.0, 0.0, 0.0}, 0.0});  // side face x = 0, z < 0
    }
    return planes;
}

TEST(MeshPlacement, ACreaseVertexInItsCubeIsKept) {
    const std::vector<PlaneSample> planes = wedgePlanes();
    std::vector<PlaneSample> own;
    // The cube centred at (0.2, 0, 0.1): the crease line crosses it.
    const Vec3d c{0.2, 0.0, 0.1};
    const auto local = [&](Vec3d p) { return sub(p, c); };
    std::vector<PlaneSample> shifted = planes;
    for (PlaneSample& p : shifted) p.pointMm = local(p.pointMm);
    const Vec3d x = local({0.0, 0.0, 0.0});
    const MeshPlacement m = placeForMesh(shifted.data(), shifted.size(), 0.0, {0, 0, 0}, nullptr, 0,
                                         {0.5, 0.5, 0.5}, x, VertexType::Edge, {0, 1, 0}, 0.1, 0.25, own);
    EXPECT_EQ(m.type, VertexType::Edge);
    EXPECT_NEAR(norm(sub(m.x, x)), 0.0, 1e-12);
}

TEST(MeshPlacement, ANeighbourOfTheCreaseGoesOntoItsOwnFace) {
    // The cube centred at (-1.3, 0, 0.2): only the top face z = 0 crosses it; the edge solve
    // put its vertex on the crease, 1.3 outside. Its crossings lie on z = 0.
    const Vec3d c{-1.3, 0.0, 0.2};
    std::vector<PlaneSample> planes = wedgePlanes();
    for (PlaneSample& p : planes) p.pointMm = sub(p.pointMm, c);
    const std::vector<Vec3d> crossings = {sub({-1.8, -0.5, 0.0}, c), sub({-0.8, -0.5, 0.0}, c),
                                          sub({-1.8, 0.5, 0.0}, c), sub({-0.8, 0.5, 0.0}, c)};
    const Vec3d q = sub({-1.3, 0.0, 0.0}, c);
    std::vector<PlaneSample> own;
    const MeshPlacement m = placeForMesh(planes.data(), planes.size(), 0.0, q, crossings.data(), crossings.size(),
                                         {0.5, 0.5, 0.5}, sub({0.0, 0.0, 0.0}, c), VertexType::Edge,
                                         {0, 1, 0}, 0.1, 0.25, own);
    EXPECT_EQ(m.type, VertexType::Smooth);
    EXPECT_NEAR(m.x[2] + c[2], 0.0, 1e-12);  // on the top face
    EXPECT_NEAR(m.x[0] + c[0], -1.3, 1e-12);
    EXPECT_NEAR(m.normal[2], -1.0, 1e-12);   // outward: towards lower values
}

TEST(MeshPlacement, ACreaseThatClipsTheCubeKeepsItsPointInTheCube) {
    // The crease along (1, 1, 1) through the origin; the cube centred at (0.3, -0.3, 0): the
    // line's point nearest the centre, (0, 0, 0), lies inside; for the cube centred at
    // (0.45, -0.45, 0.45) the nearest point (0.15, 0.15, 0.15) lies outside (x = 0.15 is
    // beyond the cube's y range), but the line crosses the cube: the point is clipped into it.
    const Vec3d d{1 / std::sqrt(3.0), 1 / std::sqrt(3.0), 1 / std::sqrt(3.0)};
    const Vec3d c{0.45, -0.45, 0.45};
    const Vec3d foot = sub({0.15, 0.15, 0.15}, c);
    std::vector<PlaneSample> own;
    const PlaneSample plane{{0, 0, 0}, {1, 0, 0}, 0.0};
    const MeshPlacement m = placeForMesh(&plane, 1, 0.0, {0, 0, 0}, nullptr, 0, {0.5, 0.5, 0.5}, foot,
                                         VertexType::Edge, d, 0.1, 0.25, own);
    EXPECT_EQ(m.type, VertexType::Edge);
    for (int k = 0; k < 3; ++k) EXPECT_LE(std::abs(m.x[k]), 0.5 + 1e-12);
    const Vec3d onLine = sub(m.x, foot);  // still on the line
    EXPECT_NEAR(norm(cross(onLine, d)), 0.0, 1e-12);
}

// ------------------------------------------------------------------------------------------
// Topology and orientation

TEST(Mesh, ASphereIsClosedManifoldGenusZeroAndFacesOutward) {
    const Vec3d c{20.3, 19.7, 20.1};
    const Volume v = sphereVolume(41, 12.0, c);
    const Mesh m = meshOf(v, 0.0);
    const Topology t = topologyOf(m.triangles);
    expectClosedManifold(t, 2, "sphere");
    EXPECT_EQ(t.vertices, static_cast<Index>(m.vertices.size()));
    // The field grows outward, so "towards lower values" is inward here: normals against the
    // gradient x - c.
    const Orientation o = orientationOf(m.triangles, [&](const Vec3d& p) { return sub(p, c); });
    EXPECT_EQ(o.flipped, 0);
    EXPECT_EQ(o.checked, t.faces);
    double maxDist = 0.0, sumDist = 0.0, meshMax = 0.0, meshSum = 0.0;
    for (const IsoVertex& x : m.vertices) {
        const double d = std::abs(norm(sub(x.positionMm, c)) - 12.0);
        const double dm = std::abs(norm(sub(x.meshPositionMm, c)) - 12.0);
        maxDist = std::max(maxDist, d);
        sumDist += d;
        meshMax = std::max(meshMax, dm);
        meshSum += dm;
    }
    std::printf("sphere r 12: %lld triangles, vertex distance mean %.4f max %.4f voxel, mesh vertices "
                "mean %.4f max %.4f, min area %.3g\n",
                static_cast<long long>(t.faces), sumDist / m.vertices.size(), maxDist,
                meshSum / m.vertices.size(), meshMax, o.minAreaMm2);
    // Measured (0.0078 / 0.0269): the nearest tangent plane at q (placeForMesh), against
    // 0.070 / 0.084 for the vertices' least-squares point.
    EXPECT_LE(meshSum / static_cast<double>(m.vertices.size()), 0.008);
    EXPECT_LE(meshMax, 0.027);
}

/// Two balls of radius r (a distance field, min over the two), on an n^3 grid of 1 mm.
Volume twoBallsVolume(Index n, const Vec3d& c0, const Vec3d& c1, double r) {
    return fieldVolume(n, [&](const Vec3d& x) { return std::min(norm(sub(x, c0)), norm(sub(x, c1))) - r; });
}

/// The mesh of hand-made configurations, unsmoothed (smoothing would change their samples).
Mesh rawMeshOf(const Volume& volume) { return meshWithSmoothing(volume, 0.0, {0.0, 0.0, 0.0}); }

Index meshOnlyRecords(const std::vector<IsoVertex>& vertices) {
    return std::count_if(vertices.begin(), vertices.end(), [](const IsoVertex& v) { return v.meshOnly(); });
}

TEST(MeshAmbiguous, TwoGridPointsDiagonalOnAFaceMakeTwoClosedSurfaces) {
    // One grid point inside each ball: (4, 4, 4) and (5, 5, 4), diagonal on the face z = 4 of
    // the cubes (4, 4, 3) and (4, 4, 4). Its saddle, (1 - 2r) / 2, is above 0: the face keeps
    // them apart, and each of the two cubes has a vertex for each ball.
    const Mesh m = rawMeshOf(twoBallsVolume(10, {4, 4, 4}, {5, 5, 4}, 0.45));
    const Topology t = topologyOf(m.triangles);
    expectClosedManifold(t, 4, "two points diagonal on a face");
    EXPECT_EQ(t.faces, 2 * 12);  // six quads around each point
    EXPECT_EQ(t.vertices, 16);
    EXPECT_EQ(t.vertices, static_cast<Index>(m.vertices.size()));
    EXPECT_EQ(meshOnlyRecords(m.vertices), 2);
}

TEST(MeshAmbiguous, ATubeThroughOneFaceGetsAVertexPerSegmentAndStaysManifold) {
    // The same points with r = 0.6: the saddle (1 - 2r) / 2 is below 0, the face joins them,
    // and each of its two cubes has one component holding both of the face's segments (a tube
    // through the face). A vertex on each segment keeps every edge in two triangles.
    const Mesh m = rawMeshOf(twoBallsVolume(10, {4, 4, 4}, {5, 5, 4}, 0.6));
    const Topology t = topologyOf(m.triangles);
    expectClosedManifold(t, 2, "a tube through a face");
    EXPECT_EQ(t.vertices, static_cast<Index>(m.vertices.size()));
    Index faceVertices = 0;
    for (const IsoVertex& x : m.vertices) faceVertices += x.meshComponent >= detail::kFaceVertexRecord;
    EXPECT_EQ(faceVertices, 2);
    EXPECT_EQ(meshOnlyRecords(m.vertices), 2);
    const Orientation o = orientationOf(m.triangles, [](const Vec3d&) { return Vec3d{}; });
    EXPECT_GT(o.minAreaMm2, 0.0);
}

TEST(MeshAmbiguous, TwoGridPointsOnABodyDiagonalMakeTwoClosedSurfaces) {
    // (4, 4, 4) and (5, 5, 5): opposite corners of the cube (4, 4, 4), no ambiguous face.
    const Mesh m = rawMeshOf(twoBallsVolume(10, {4, 4, 4}, {5, 5, 5}, 0.45));
    const Topology t = topologyOf(m.triangles);
    expectClosedManifold(t, 4, "two points on a body diagonal");
    EXPECT_EQ(t.vertices, 16);
    EXPECT_EQ(meshOnlyRecords(m.vertices), 1);
}

TEST(MeshAmbiguous, MeshOnlyRecordsChangeNoOtherOutput) {
    // The same volume with and without the components: the cube's vertices (all but the
    // mesh-only records) and the counts are the same, bit for bit.
    const Volume v = twoBallsVolume(10, {4, 4, 4}, {5, 5, 4}, 0.45);
    Parameters p;
    p.isovalue = 0.0;
    p.minGradient = 1e-3;
    p.smoothSigmaVoxels = {0.0, 0.0, 0.0};
    const RunResult without = runInCore(v, p);
    p.features.meshComponents = true;
    const RunResult with = runInCore(v, p);
    std::vector<IsoVertex> kept;
    for (const IsoVertex& x : with.vertices)
        if (!x.meshOnly()) kept.push_back(x);
    ASSERT_EQ(kept.size(), without.vertices.size());
    for (std::size_t i = 0; i < kept.size(); ++i) {
        EXPECT_EQ(kept[i].cube, without.vertices[i].cube);
        EXPECT_EQ(std::memcmp(&kept[i].positionMm, &without.vertices[i].positionMm, sizeof(Vec3d)), 0);
        EXPECT_EQ(kept[i].type, without.vertices[i].type);
    }
    EXPECT_EQ(with.counts.activeCubes, without.counts.activeCubes);
    EXPECT_EQ(with.features.size(), without.features.size());
}

TEST(MeshAmbiguous, NoisyUnsmoothedFieldsAreClosedManifolds) {
    // Strong noise, unsmoothed: dozens of cubes of several components, blobs and tubes through
    // single faces (measured: 31, 19, 23 mesh-only records, 6, 4, 4 of them on tube faces),
    // every surface closed and manifold.
    for (const char* name : {"cube", "cone", "annulus"}) {
        SynthSpec spec = defaultSynthSpec(name);
        spec.dims = {40, 36, 32};
        spec.type = ScalarType::UInt16;
        spec.noise = 12000.0;
        const SynthField f = synthesize(spec);
        Parameters p;
        p.isovalue = f.isovalue;
        p.minGradient = 1e-3;
        p.features.meshComponents = true;
        Mesh m;
        m.vertices = runInCore(f.scalar, p).vertices;
        m.triangles = buildMesh(m.vertices, f.scalar.geometry());
        const Topology t = topologyOf(m.triangles);
        Index faceVertices = 0;
        for (const IsoVertex& x : m.vertices) faceVertices += x.meshComponent >= detail::kFaceVertexRecord;
        std::printf("noisy %s: V %lld (%lld mesh-only, %lld on tube faces) F %lld, Euler %lld\n", name,
                    (long long)t.vertices, (long long)meshOnlyRecords(m.vertices), (long long)faceVertices,
                    (long long)t.faces, (long long)t.euler());
        EXPECT_GT(meshOnlyRecords(m.vertices), 10) << name;
        EXPECT_GT(faceVertices, 0) << name;
        EXPECT_EQ(t.vertices, static_cast<Index>(m.vertices.size())) << name;
        EXPECT_EQ(t.boundaryEdges, 0) << name;
        EXPECT_EQ(t.nonManifoldEdges, 0) << name;
        EXPECT_EQ(t.misorientedEdges, 0) << name;
        EXPECT_EQ(t.euler() % 2, 0) << name;
    }
}

struct FieldCase {
    const char* name;
    Index euler;            // 2 - 2 genus, where the mesh is manifold
    double flippedShare;    // measured bound (defaults): triangles > 91 degrees off the true normal
    double meshMaxDistMm;   // measured bound: the mesh vertices' largest |f| (a distance field)
    double meshMeanDistMm;  // measured bound: their mean |f|
};

class MeshOnSynth : public ::testing::TestWithParam<FieldCase> {};

TEST_P(MeshOnSynth, IsClosedAndFacesAgainstTheGradient) {
    const FieldCase fc = GetParam();
    const SynthSpec spec = defaultSynthSpec(fc.name);
    const SynthField f = synthesize(spec);
    const SynthFunction fn(spec);
    const Mesh m = meshOf(f.scalar, f.isovalue);
    const Topology t = topologyOf(m.triangles);
    const Orientation o = orientationOf(m.triangles, [&](const Vec3d& p) { return fn.gradient(p); });
    double maxDist = 0.0, sumDist = 0.0, meshMax = 0.0, meshSum = 0.0;
    for (const IsoVertex& x : m.vertices) {
        const double d = std::abs(fn.fieldMm(x.positionMm)), dm = std::abs(fn.fieldMm(x.meshPositionMm));
        maxDist = std::max(maxDist, d);
        sumDist += d;
        meshMax = std::max(meshMax, dm);
        meshSum += dm;
    }
    std::printf("%s: V %lld E %lld F %lld (Euler %lld), non-manifold edges %lld; triangles off the true "
                "normal by > 91 deg %lld, > 100 %lld, > 135 %lld of %lld; min area %.3g mm2; |f| mean %.4f "
                "max %.4f mm, mesh vertices mean %.4f max %.4f mm\n",
                fc.name, (long long)t.vertices, (long long)t.edges, (long long)t.faces, (long long)t.euler(),
                (long long)t.nonManifoldEdges, (long long)o.over91, (long long)o.over100,
                (long long)o.over135, (long long)o.checked, o.minAreaMm2, sumDist / m.vertices.size(), maxDist,
                meshSum / m.vertices.size(), meshMax);
    EXPECT_EQ(t.vertices, static_cast<Index>(m.vertices.size())) << fc.name;  // every vertex used
    EXPECT_EQ(t.boundaryEdges, 0) << fc.name;
    EXPECT_EQ(t.misorientedEdges, 0) << fc.name;
    EXPECT_EQ(t.nonManifoldEdges, 0) << fc.name;
    EXPECT_EQ(t.euler(), fc.euler) << fc.name;
    EXPECT_LE(static_cast<double>(o.over91), fc.flippedShare * static_cast<double>(o.checked)) << fc.name;
    EXPECT_LE(meshMax, fc.meshMaxDistMm) << fc.name;
    EXPECT_LE(meshSum / static_cast<double>(m.vertices.size()), fc.meshMeanDistMm) << fc.name;
    EXPECT_GT(o.minAreaMm2, 0.0) << fc.name;
}

INSTANTIATE_TEST_SUITE_P(Fields, MeshOnSynth,
                         ::testing::Values(FieldCase{"cube", 2, 0.0003, 0.001, 1e-4},
                                           FieldCase{"twocube", 2, 0.0, 0.007, 1e-4},
                                           FieldCase{"annulus", 0, 0.0, 0.09, 0.0035},
                                           FieldCase{"flange", 0, 0.0004, 0.09, 0.0011},
                                           FieldCase{"cone", 2, 0.0, 0.73, 0.0025},
                                           FieldCase{"cannon", 2, 0.0, 0.14, 0.004}),
                         [](const auto& p) { return std::string(p.param.name); });

// ------------------------------------------------------------------------------------------
// Sharp features: the tilted cube of Table 1

/// The cube of synth.hpp (frame and size as its file comment states): corners and edges.
struct TrueCube {
    Vec3d centre, u, v, w;
    double a;
    Vec3d corner(int b) const {
        Vec3d p = centre;
        for (int d = 0; d < 3; ++d)
            p[d] += a * ((b & 1 ? 1 : -1) * u[d] + (b & 2 ? 1 : -1) * v[d] + (b & 4 ? 1 : -1) * w[d]);
        return p;
    }
};

TrueCube trueCube(const SynthSpec& spec) {
    TrueCube c;
    c.w = unit(spec.axis);
    int e = 0;
    for (int d = 1; d < 3; ++d)
        if (std::abs(c.w[d]) < std::abs(c.w[e])) e = d;
    Vec3d ue{};
    ue[e] = 1.0;
    for (int d = 0; d < 3; ++d) ue[d] -= c.w[e] * c.w[d];
    c.u = unit(ue);
    c.v = cross(c.w, c.u);
    double s = 1e300;
    for (int d = 0; d < 3; ++d) {
        const double extent = static_cast<double>(spec.dims[d] - 1) * spec.spacingMm[d];
        c.centre[d] = extent / 2.0;
        s = std::min(s, extent / 2.0 - kSynthMarginVoxels * spec.spacingMm[d]);
    }
    c.a = 0.55 * s;
    return c;
}

/// Distance from p to the segment [a, b] and the parameter of its nearest point.
std::pair<double, double> segmentDistance(const Vec3d& p, const Vec3d& a, const Vec3d& b) {
    const Vec3d ab = sub(b, a);
    const double t = std::clamp(dot(sub(p, a), ab) / dot(ab, ab), 0.0, 1.0);
    const Vec3d q{a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]};
    return {norm(sub(p, q)), t};
}

TEST(MeshTiltedCube, CornersAreOnTheTrueCornersAndEdgesStayRightAngles) {
    const SynthSpec spec = defaultSynthSpec("cube");  // 100^3, 1 mm, axis (1,1,1)
    const SynthField f = synthesize(spec);
    const Mesh m = meshOf(f.scalar, f.isovalue);
    const TrueCube cube = trueCube(spec);

    double worstCorner = 0.0;
    for (int b = 0; b < 8; ++b) {
        double best = 1e300;
        for (const IsoVertex& x : m.vertices)
            best = std::min({best, norm(sub(x.positionMm, cube.corner(b))), norm(sub(x.meshPositionMm, cube.corner(b)))});
        worstCorner = std::max(worstCorner, best);
    }
    // The 12 edges: corners differing in one bit.
    std::vector<std::pair<Vec3d, Vec3d>> edges;
    for (int b = 0; b < 8; ++b)
        for (int d = 0; d < 3; ++d)
            if (!(b & (1 << d))) edges.push_back({cube.corner(b), cube.corner(b | (1 << d))});
    // Mesh edges along a true edge: both ends within 0.1 voxel of it, 2 voxels from its ends;
    // the dihedral of their two triangles, whose third vertices lie off the edge.
    std::map<std::pair<std::uint64_t, std::uint64_t>, std::vector<std::size_t>> uses;
    for (std::size_t i = 0; i < m.triangles.size(); ++i)
        for (int k = 0; k < 3; ++k) {
            const std::uint64_t a = m.triangles[i].vertex[k], b = m.triangles[i].vertex[(k + 1) % 3];
            uses[{std::min(a, b), std::max(a, b)}].push_back(i);
        }
    double minDihedral = 180.0, maxDihedral = 0.0, maxOnEdge = 0.0;
    Index alongEdges = 0, slivers = 0, nonManifold = 0, offRightAngle = 0;
    std::vector<double> edgeLength(edges.size(), 0.0);
    for (const auto& [key, tris] : uses) {
        const Vec3d& p = m.vertices[key.first].meshPositionMm;
        const Vec3d& q = m.vertices[key.second].meshPositionMm;
        for (std::size_t e = 0; e < edges.size(); ++e) {
            const auto [dp, tp] = segmentDistance(p, edges[e].first, edges[e].second);
            const auto [dq, tq] = segmentDistance(q, edges[e].first, edges[e].second);
            const double len = norm(sub(edges[e].second, edges[e].first));
            if (dp > 0.1 || dq > 0.1 || std::min(tp, tq) * len < 2.0 || (1 - std::max(tp, tq)) * len < 2.0)
                continue;
            if (tris.size() != 2) {
                ++nonManifold;
                continue;
            }
            bool offEdge = true;
            for (std::size_t t : tris)
                for (const Vec3d& x : m.triangles[t].positionMm)
                    offEdge = offEdge && (norm(sub(x, p)) < 1e-12 || norm(sub(x, q)) < 1e-12 ||
                                          segmentDistance(x, edges[e].first, edges[e].second).first > 0.2);
            if (!offEdge) {
                ++slivers;
                continue;
            }
            const double between = degrees(dot(unit(normalOf(m.triangles[tris[0]])), unit(normalOf(m.triangles[tris[1]]))));
            const double dihedral = 180.0 - between;
            offRightAngle += std::abs(dihedral - 90.0) > 2.0;
            minDihedral = std::min(minDihedral, dihedral);
            maxDihedral = std::max(maxDihedral, dihedral);
            maxOnEdge = std::max({maxOnEdge, dp, dq});
            edgeLength[e] += norm(sub(p, q));
            ++alongEdges;
        }
    }
    double minCovered = 1.0;
    for (std::size_t e = 0; e < edges.size(); ++e)
        minCovered = std::min(minCovered, edgeLength[e] / (norm(sub(edges[e].second, edges[e].first)) - 4.0));
    Index components = 0, faceVertices = 0;
    for (const IsoVertex& x : m.vertices) {
        components += x.meshComponent > 0 && x.meshComponent < detail::kFaceVertexRecord;
        faceVertices += x.meshComponent >= detail::kFaceVertexRecord;
    }
    std::printf("tilted cube: %lld component and %lld face vertices\n", (long long)components, (long long)faceVertices);
    std::printf("tilted cube: %zu triangles; corners within %.4f voxel; %lld mesh edges on true edges "
                "(within %.4f), dihedral %.3f .. %.3f deg, %lld with a triangle along the edge, %lld "
                "non-manifold, %lld off 90 +- 2 deg; least covered edge %.3f\n",
                m.triangles.size(), worstCorner, (long long)alongEdges, maxOnEdge, minDihedral, maxDihedral,
                (long long)slivers, (long long)nonManifold, (long long)offRightAngle, minCovered);
    // The vertices are the feature stage's: on a distance field its corners are exact, and
    // the corner cubes' mesh vertices keep them (the worst of both is checked).
    EXPECT_LT(worstCorner, 0.05);
    // Measured: every mesh edge along a true edge keeps the right angle (to 1e-3 degrees);
    // where the crease crosses a cube with no bipolar edge (it clips the cube's corner), its
    // neighbours are joined through a face vertex, so some stretches have no such edge.
    EXPECT_EQ(offRightAngle, 0);
    // Measured 338 (396 with one vertex per cube, whose 62 ambiguous cubes joined both sheets
    // there: a sharp vertex now stays on one of its cube's components).
    EXPECT_GE(alongEdges, 338);
    EXPECT_EQ(nonManifold, 0);
    EXPECT_LE(slivers, 200);
    EXPECT_GE(minCovered, 0.33);
}

TEST(MeshPhantom, ARotatedBoxScanIsClosedAndConsistentlyOriented) {
    PhantomSpec spec;
    spec.part = "box";
    spec.dims = {64, 64, 64};
    spec.rotationAxis = {1.0, 2.0, 3.0};
    spec.rotationDeg = 37.0;
    const Volume v = makePhantom(spec);
    const double iso = phantomTruth(spec).isovalue;
    const Mesh m = meshOf(v, iso);
    const Topology t = topologyOf(m.triangles);
    std::printf("box phantom: V %lld E %lld F %lld (Euler %lld), boundary %lld, non-manifold %lld\n",
                (long long)t.vertices, (long long)t.edges, (long long)t.faces, (long long)t.euler(),
                (long long)t.boundaryEdges, (long long)t.nonManifoldEdges);
    EXPECT_EQ(t.vertices, static_cast<Index>(m.vertices.size()));
    EXPECT_EQ(t.boundaryEdges, 0);
    EXPECT_EQ(t.misorientedEdges, 0);
    EXPECT_EQ(t.nonManifoldEdges, 0);
    EXPECT_EQ(t.euler(), 2);
}

}  // namespace

