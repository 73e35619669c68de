#include "sharpct/mesh.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace sharpct {

namespace {

Vec3d sub(const Vec3d& a, const Vec3d& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3d cross(const Vec3d& a, const Vec3d& b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double dot(const Vec3d& a, const Vec3d& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec3d normalOf(const Vec3d& a, const Vec3d& b, const Vec3d& c) { return cross(sub(b, a), sub(c, a)); }

/// Whether x -> worldFromGrid(x) reverses orientation (its Jacobian's determinant < 0).
bool mirrored(const GridGeometry& g) {
    const Vec3d o = g.worldFromGrid({0.0, 0.0, 0.0});
    const Vec3d ex = sub(g.worldFromGrid({1.0, 0.0, 0.0}), o);
    const Vec3d ey = sub(g.worldFromGrid({0.0, 1.0, 0.0}), o);
    const Vec3d ez = sub(g.worldFromGrid({0.0, 0.0, 1.0}), o);
    return dot(cross(ex, ey), ez) < 0.0;
}

}  // namespace

namespace detail {

namespace {

/// A face of the cube (bit 2 a + s of joinedFaces) as a cycle: edge i joins corner i and i + 1.
struct CubeFace {
    unsigned corner[4];
    int edge[4];
};

constexpr CubeFace cubeFace(int f) {
    const int a = f / 2, lo = a == 0 ? 1 : 0, hi = a == 2 ? 1 : 2;
    const unsigned c0 = static_cast<unsigned>(f % 2) << a, c1 = c0 | 1u << lo, c2 = c1 | 1u << hi,
                   c3 = c0 | 1u << hi;
    return {{c0, c1, c2, c3}, {cubeEdge(lo, c0), cubeEdge(hi, c1), cubeEdge(lo, c3), cubeEdge(hi, c0)}};
}

constexpr bool below(unsigned corners, unsigned c) { return ((corners >> c) & 1u) != 0; }

constexpr unsigned ambiguousFacesOf(unsigned corners) {
    unsigned faces = 0;
    for (int f = 0; f < 6; ++f) {
        const CubeFace F = cubeFace(f);
        const bool b0 = below(corners, F.corner[0]);
        if (b0 == below(corners, F.corner[2]) && b0 != below(corners, F.corner[1]) &&
            b0 != below(corners, F.corner[3]))
            faces |= 1u << f;
    }
    return faces;
}

/// surfaceComponents by union-find over the 12 edges' crossings.
constexpr int componentsOf(unsigned corners, unsigned joined, std::array<std::uint16_t, 4>& edges) {
    int parent[12] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11};
    const auto root = [&](int e) {
        while (parent[e] != e) e = parent[e] = parent[parent[e]];
        return e;
    };
    const auto join = [&](int e0, int e1) { parent[root(e0)] = root(e1); };
    const unsigned ambiguous = ambiguousFacesOf(corners);
    for (int f = 0; f < 6; ++f) {
        const CubeFace F = cubeFace(f);
        if (ambiguous >> f & 1u) {
            // Two segments, each cutting off a corner of the side that is not joined.
            const bool cutBelow = (joined >> f & 1u) == 0;
            for (int i = 0; i < 4; ++i)
                if (below(corners, F.corner[i]) == cutBelow) join(F.edge[(i + 3) % 4], F.edge[i]);
            continue;
        }
        int bipolar[2] = {0, 0}, n = 0;  // an unambiguous face has none or two
        for (int i = 0; i < 4 && n < 2; ++i)
            if (below(corners, F.corner[i]) != below(corners, F.corner[(i + 1) % 4])) bipolar[n++] = F.edge[i];
        if (n == 2) join(bipolar[0], bipolar[1]);
    }
    int count = 0, id[12] = {};
    edges = {};
    for (int e = 0; e < 12; ++e) {
        if (below(corners, static_cast<unsigned>(kCubeEdgeCorners[e][0])) ==
            below(corners, static_cast<unsigned>(kCubeEdgeCorners[e][1])))
            continue;
        const int r = root(e);
        if (id[r] == 0) id[r] = ++count;  // the root's first (lowest) edge opens its component
        edges[static_cast<std::size_t>(id[r] - 1)] |= static_cast<std::uint16_t>(1u << e);
    }
    return count;
}

/// Per configuration of below corners: its ambiguous faces, and its components where it has none.
struct Configuration {
    std::uint8_t ambiguousFaces = 0, components = 0;
    std::array<std::uint16_t, 4> edges{};
};

constexpr std::array<Configuration, 256> makeConfigurations() {
    std::array<Configuration, 256> table{};
    for (unsigned c = 0; c < 256; ++c) {
        table[c].ambiguousFaces = static_cast<std::uint8_t>(ambiguousFacesOf(c));
        table[c].components = static_cast<std::uint8_t>(componentsOf(c, 0, table[c].edges));
    }
    return table;
}

constexpr std::array<Configuration, 256> kConfigurations = makeConfigurations();

}  // namespace

unsigned joinedFaces(const double* value, double isovalue) {
    unsigned corners = 0;
    for (unsigned b = 0; b < 8; ++b) corners |= (value[b] < isovalue ? 1u : 0u) << b;
    const unsigned ambiguous = kConfigurations[corners].ambiguousFaces;
    unsigned joined = 0;
    for (int f = 0; f < 6; ++f) {
        if (!(ambiguous >> f & 1u)) continue;
        const CubeFace F = cubeFace(f);
        // The bilinear interpolant's saddle: (v0 v2 - v1 v3) / (v0 + v2 - v1 - v3), values
        // relative to the isovalue (the denominator is not zero: v0, v2 on one side, v1, v3
        // on the other).
        const double v0 = value[F.corner[0]] - isovalue, v1 = value[F.corner[1]] - isovalue,
                     v2 = value[F.corner[2]] - isovalue, v3 = value[F.corner[3]] - isovalue;
        if ((v0 * v2 - v1 * v3) / (v0 + v2 - v1 - v3) < 0.0) joined |= 1u << f;
    }
    return joined;
}

unsigned ambiguousFaces(unsigned belowCorners) { return kConfigurations[belowCorners & 0xffu].ambiguousFaces; }

namespace {

unsigned belowOf(const double* value, double isovalue) {
    unsigned corners = 0;
    for (unsigned b = 0; b < 8; ++b) corners |= (value[b] < isovalue ? 1u : 0u) << b;
    return corners;
}

/// Whether one component of the cube holds all four edges of face f.
bool oneComponentHolds(const double* value, double isovalue, int f) {
    const CubeFace F = cubeFace(f);
    unsigned faceEdges = 0;
    for (const int e : F.edge) faceEdges |= 1u << e;
    std::array<std::uint16_t, 4> edges{};
    const int n = surfaceComponents(belowOf(value, isovalue), joinedFaces(value, isovalue), edges);
    for (int k = 0; k < n; ++k)
        if ((edges[static_cast<std::size_t>(k)] & faceEdges) == faceEdges) return true;
    return false;
}

}  // namespace

bool tubeFace(const double* value, const double* next, double isovalue, int axis,
              std::array<std::uint16_t, 2>& segments) {
    const int f = 2 * axis + 1;
    const unsigned corners = belowOf(value, isovalue);
    if (!(ambiguousFaces(corners) >> f & 1u)) return false;
    if (!oneComponentHolds(value, isovalue, f) || !oneComponentHolds(next, isovalue, f - 1)) return false;
    // The segments cut off the corners of the side the face does not join.
    const CubeFace F = cubeFace(f);
    const bool cutBelow = (joinedFaces(value, isovalue) >> f & 1u) == 0;
    int n = 0;
    for (int i = 0; i < 4; ++i)
        if (below(corners, F.corner[i]) == cutBelow)
            segments[static_cast<std::size_t>(n++)] =
                static_cast<std::uint16_t>(1u << F.edge[(i + 3) % 4] | 1u << F.edge[i]);
    return true;
}

int segmentFaceAxis(unsigned edges) {
    int axes = 0;  // the bits of the two edges' axes
    for (int e = 0; e < 12; ++e)
        if (edges >> e & 1u) axes |= 1 << (e / 4);
    return axes == 3 ? 2 : axes == 5 ? 1 : 0;
}

int surfaceComponents(unsigned belowCorners, unsigned joined, std::array<std::uint16_t, 4>& edges) {
    const Configuration& c = kConfigurations[belowCorners & 0xffu];
    if (c.ambiguousFaces == 0) {
        edges = c.edges;
        return c.components;
    }
    return componentsOf(belowCorners & 0xffu, joined, edges);
}

int splitDiagonal(const std::array<Vec3d, 4>& q, const std::array<bool, 4>& sharp,
                  const std::array<Vec3d, 4>& normal, const Vec3d& facing) {
    // Split d's triangles: (q_d, q_d+1, q_d+2) and (q_d, q_d+2, q_d+3); each triangle's
    // normal and length once.
    static constexpr int kTriangles[2][2][3] = {{{0, 1, 2}, {0, 2, 3}}, {{1, 2, 3}, {1, 3, 0}}};
    double normalLength[4];
    for (int i = 0; i < 4; ++i) normalLength[i] = std::sqrt(dot(normal[i], normal[i]));
    Vec3d n[2][2];
    double length[2][2];
    bool faces[2], allSharp[2];
    double agree[2];  // the least cosine between a triangle's normal and its vertices' normals
    for (int d = 0; d < 2; ++d) {
        faces[d] = true;
        allSharp[d] = false;
        agree[d] = 1.0;
        for (int k = 0; k < 2; ++k) {
            const int* t = kTriangles[d][k];
            n[d][k] = normalOf(q[t[0]], q[t[1]], q[t[2]]);
            length[d][k] = std::sqrt(dot(n[d][k], n[d][k]));
            faces[d] = faces[d] && dot(n[d][k], facing) > 0.0;
            allSharp[d] = allSharp[d] || (sharp[t[0]] && sharp[t[1]] && sharp[t[2]]);
            for (int j = 0; j < 3; ++j) {
                const int i = t[j];
                if (normalLength[i] == 0.0) continue;
                const double l = length[d][k] * normalLength[i];
                agree[d] = std::min(agree[d], l > 0.0 ? dot(n[d][k], normal[i]) / l : -1.0);
            }
        }
    }
    if (std::min(agree[0], agree[1]) <= 0.0 && agree[0] != agree[1]) return agree[0] > agree[1] ? 0 : 1;
    if (faces[0] != faces[1]) return faces[0] ? 0 : 1;
    if (sharp[0] && sharp[2] && !sharp[1] && !sharp[3]) return 0;
    if (sharp[1] && sharp[3] && !sharp[0] && !sharp[2]) return 1;
    if (allSharp[0] != allSharp[1]) return allSharp[0] ? 1 : 0;
    // The fold: the cosine between a split's two normals, -1 where one is degenerate.
    double fold[2];
    for (int d = 0; d < 2; ++d) {
        const double l = length[d][0] * length[d][1];
        fold[d] = l > 0.0 ? dot(n[d][0], n[d][1]) / l : -1.0;
    }
    return fold[1] > fold[0] ? 1 : 0;
}

}  // namespace detail

MeshBuilder::MeshBuilder(const GridGeometry& geometry)
    : mCubes(geometry.cubeBox().hi), mMirrored(mirrored(geometry)) {
    const Vec3d o = geometry.worldFromGrid({0.0, 0.0, 0.0});
    for (int a = 0; a < 3; ++a)
        mAxis[a] = sub(geometry.worldFromGrid({a == 0 ? 1.0 : 0.0, a == 1 ? 1.0 : 0.0, a == 2 ? 1.0 : 0.0}), o);
}

const MeshBuilder::Entry& MeshBuilder::find(Index3 cube, int edge) const {
    // The cursor of the cube's plane and row: at or before its entries (add() keeps it there).
    const bool current = cube.z == mPlane;
    const std::vector<Entry>& plane = current ? mCurrent : mPrevious;
    const Index key = cube.y * mCubes.x + cube.x;
    std::size_t i = key >= mLastKey - 1 ? (current ? mCursor[0] : mCursor[1]) : (current ? mCursor[2] : mCursor[3]);
    for (; i < plane.size() && plane[i].key < key; ++i) {}
    for (; i < plane.size() && plane[i].key == key; ++i)  // the cube's components
        if (plane[i].face < 0 && plane[i].edges >> edge & 1u) return plane[i];
    throw std::logic_error("MeshBuilder: no vertex for cube (" + std::to_string(cube.x) + ", " +
                           std::to_string(cube.y) + ", " + std::to_string(cube.z) +
                           ") of a bipolar edge: every active cube's vertex is needed");
}

const MeshBuilder::Entry* MeshBuilder::findFace(Index3 cube, int edge, int axis) const {
    const bool current = cube.z == mPlane;
    if (mFaceRecords[current ? 0 : 1] == 0) return nullptr;
    const std::vector<Entry>& plane = current ? mCurrent : mPrevious;
    const Index key = cube.y * mCubes.x + cube.x;
    std::size_t i = key >= mLastKey - 1 ? (current ? mCursor[0] : mCursor[1]) : (current ? mCursor[2] : mCursor[3]);
    for (; i < plane.size() && plane[i].key < key; ++i) {}
    for (; i < plane.size() && plane[i].key == key; ++i)
        if (plane[i].face == axis && plane[i].edges >> edge & 1u) return &plane[i];
    return nullptr;
}

void MeshBuilder::advanceCursors(Index key) {
    // The quad's other cubes have keys key - 1, key - cubes.x and key - cubes.x - 1 in this
    // plane and key, key - 1, key - cubes.x, key - cubes.x - 1 in the one before: each cursor
    // moves to the first entry of the lower of its row's keys, so a lookup scans a few entries.
    const auto advance = [](std::size_t& at, const std::vector<Entry>& plane, Index k) {
        while (at < plane.size() && plane[at].key < k) ++at;
    };
    advance(mCursor[0], mCurrent, key - 1);
    advance(mCursor[1], mPrevious, key - 1);
    advance(mCursor[2], mCurrent, key - mCubes.x - 1);
    advance(mCursor[3], mPrevious, key - mCubes.x - 1);
}

void MeshBuilder::add(const IsoVertex* vertices, std::size_t n, std::vector<MeshTriangle>& out) {
    for (std::size_t i = 0; i < n; ++i) addOne(vertices[i], out);
}

void MeshBuilder::addOne(const IsoVertex& v, std::vector<MeshTriangle>& out) {
    const Index3 c = v.cube;
    const Index key = c.y * mCubes.x + c.x;
    if (c.z != mPlane) {
        if (c.z < mPlane) throw std::logic_error("MeshBuilder: vertices out of cube order");
        if (c.z == mPlane + 1) {
            mPrevious.swap(mCurrent);
            mFaceRecords[1] = mFaceRecords[0];
        } else {
            mPrevious.clear();
            mFaceRecords[1] = 0;
        }
        mCurrent.clear();
        mFaceRecords[0] = 0;
        mPlane = c.z;
        mLastKey = -1;
        mCursor = {};
    }
    // A cube's records: its vertex, then its further components and face vertices in order.
    if (key < mLastKey || (key == mLastKey ? v.meshComponent <= mLastComponent : v.meshComponent != 0))
        throw std::logic_error("MeshBuilder: vertices out of cube order");
    mLastKey = key;
    mLastComponent = v.meshComponent;
    advanceCursors(key);
    const unsigned edges = v.meshEdges != 0 ? v.meshEdges : 0xfffu;
    const int face = v.meshComponent >= detail::kFaceVertexRecord ? detail::segmentFaceAxis(edges) : -1;
    mCurrent.push_back({key, mCount++, v.meshPositionMm,
                        {v.meshNormal[0], v.meshNormal[1], v.meshNormal[2]},
                        v.meshType != VertexType::Smooth, static_cast<std::uint16_t>(edges),
                        static_cast<std::int8_t>(face)});
    if (face >= 0) {  // a face vertex makes no quad of its own
        ++mFaceRecords[0];
        return;
    }
    // The three grid edges from the cube's minimum corner that this record's component holds;
    // corner bit 0 is that corner, bit 1 << a the edge's other end along axis a.
    const bool lowBelow = (v.belowCorners & 1u) != 0;
    for (int a = 0; a < 3; ++a) {
        if (lowBelow == ((v.belowCorners >> (1 << a) & 1u) != 0)) continue;  // not bipolar
        if (!(edges >> detail::cubeEdge(a, 0) & 1u)) continue;            // another component's
        const int u = (a + 1) % 3, w = (a + 2) % 3;
        if (c[u] == 0 || c[w] == 0) continue;  // a cube of the quad lies outside the grid
        addQuad(c, a, lowBelow, out);
    }
}

void MeshBuilder::addQuad(Index3 c, int a, bool lowBelow, std::vector<MeshTriangle>& out) const {
    // Cubes at (u, w) offsets (-1,-1), (0,-1), (0,0), (-1,0): counter-clockwise about +a
    // (u x w = a), so the quad faces +a, where the values fall when the low end is above.
    // The grid edge is each one's edge along a from its corner at the edge's low end.
    const int u = (a + 1) % 3, w = (a + 2) % 3;
    Index3 cubes[4] = {c, c, c, c};
    cubes[0][u] -= 1;
    cubes[0][w] -= 1;
    cubes[1][w] -= 1;
    cubes[3][u] -= 1;
    const unsigned corner[4] = {1u << u | 1u << w, 1u << w, 0u, 1u << u};
    std::array<const Entry*, 4> e{};
    for (int k = 0; k < 4; ++k)
        e[static_cast<std::size_t>(k)] = k == 2 ? &mCurrent.back() : &find(cubes[k], detail::cubeEdge(a, corner[k]));
    // A tube face between two neighbours of the quad (mesh.hpp): its segment's vertex goes
    // between theirs. Neighbours k, k + 1 share the face across axis u or w; its lower cube
    // (never the owner, which is last in cube order) holds the vertex.
    const Entry* between[4] = {nullptr, nullptr, nullptr, nullptr};
    bool tube = false;
    if (mFaceRecords[0] + mFaceRecords[1] > 0) {
        constexpr int kLower[4] = {0, 1, 3, 0};
        const int across[4] = {u, w, u, w};
        for (int k = 0; k < 4; ++k) {
            const int l = kLower[k];
            between[k] = findFace(cubes[l], detail::cubeEdge(a, corner[l]), across[k]);
            tube = tube || between[k];
        }
    }
    const bool outwardMinusA = lowBelow != mMirrored;  // the quad's order reversed
    if (tube) {
        addPolygon(e, between, outwardMinusA, out);
        return;
    }
    if (outwardMinusA) std::swap(e[1], e[3]);
    const std::array<Vec3d, 4> q = {e[0]->positionMm, e[1]->positionMm, e[2]->positionMm,
                                    e[3]->positionMm};
    const Vec3d& axis = mAxis[a];
    const Vec3d facing = lowBelow ? Vec3d{-axis[0], -axis[1], -axis[2]} : axis;
    const int d = detail::splitDiagonal(q, {e[0]->sharp, e[1]->sharp, e[2]->sharp, e[3]->sharp},
                                        {e[0]->normal, e[1]->normal, e[2]->normal, e[3]->normal}, facing);
    // Diagonal 0: (0,1,2), (0,2,3); diagonal 1: (1,2,3), (1,3,0) — both keep the quad's order.
    for (const std::array<int, 3> t : {std::array<int, 3>{d, d + 1, d + 2},
                                       std::array<int, 3>{d, d + 2, (d + 3) % 4}}) {
        MeshTriangle& tri = out.emplace_back();
        for (int k = 0; k < 3; ++k) {
            const Entry& x = *e[static_cast<std::size_t>(t[static_cast<std::size_t>(k)])];
            tri.vertex[static_cast<std::size_t>(k)] = x.index;
            tri.positionMm[static_cast<std::size_t>(k)] = x.positionMm;
        }
    }
}

void MeshBuilder::addPolygon(const std::array<const Entry*, 4>& e, const Entry* const* between, bool reversed,
                             std::vector<MeshTriangle>& out) {
    // The quad's cubes with the face vertices between them, in the quad's order, then a fan
    // from the first face vertex: each face vertex's two sides are the sides its segment's
    // other quad has too, and the fan's diagonals are this polygon's alone.
    const Entry* p[8];
    int m = 0;
    for (int k = 0; k < 4; ++k) {
        p[m++] = e[static_cast<std::size_t>(k)];
        if (between[k]) p[m++] = between[k];
    }
    if (reversed) std::reverse(p + 1, p + m);
    int first = 0;
    while (p[first]->face < 0) ++first;
    for (int t = 1; t + 1 < m; ++t) {
        MeshTriangle& tri = out.emplace_back();
        const Entry* x[3] = {p[first], p[(first + t) % m], p[(first + t + 1) % m]};
        for (int k = 0; k < 3; ++k) {
            tri.vertex[static_cast<std::size_t>(k)] = x[k]->index;
            tri.positionMm[static_cast<std::size_t>(k)] = x[k]->positionMm;
        }
    }
}

std::vector<MeshTriangle> buildMesh(const std::vector<IsoVertex>& vertices,
                                    const GridGeometry& geometry) {
    MeshBuilder builder(geometry);
    std::vector<MeshTriangle> triangles;
    builder.add(vertices.data(), vertices.size(), triangles);
    return triangles;
}

}  // namespace sharpct
