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

/// Cosine between the normals of triangles (a, b, c) and (a, c, d); -1 when one is degenerate.
double foldCosine(const Vec3d& a, const Vec3d& b, const Vec3d& c, const Vec3d& d) {
    const Vec3d n0 = normalOf(a, b, c), n1 = normalOf(a, c, d);
    const double l = std::sqrt(dot(n0, n0) * dot(n1, n1));
    return l > 0.0 ? dot(n0, n1) / l : -1.0;
}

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

int splitDiagonal(const std::array<Vec3d, 4>& q, const std::array<bool, 4>& sharp,
                  const std::array<Vec3d, 4>& normal, const Vec3d& facing) {
    // Split d's triangles: (q_d, q_d+1, q_d+2) and (q_d, q_d+2, q_d+3).
    const auto triangle = [&](int d, int k) {
        const int i = d, j = (d + 1 + k) % 4, l = (d + 2 + k) % 4;
        return std::array<int, 3>{i, j, l};
    };
    bool faces[2], allSharp[2];
    double agree[2];  // the least cosine between a triangle's normal and its vertices' normals
    for (int d = 0; d < 2; ++d) {
        faces[d] = true;
        allSharp[d] = false;
        agree[d] = 1.0;
        for (int k = 0; k < 2; ++k) {
            const auto t = triangle(d, k);
            const Vec3d n = normalOf(q[t[0]], q[t[1]], q[t[2]]);
            faces[d] = faces[d] && dot(n, facing) > 0.0;
            allSharp[d] = allSharp[d] || (sharp[t[0]] && sharp[t[1]] && sharp[t[2]]);
            for (const int i : t) {
                const double l = std::sqrt(dot(n, n) * dot(normal[i], normal[i]));
                if (dot(normal[i], normal[i]) > 0.0)
                    agree[d] = std::min(agree[d], l > 0.0 ? dot(n, normal[i]) / l : -1.0);
            }
        }
    }
    if (std::min(agree[0], agree[1]) <= 0.0 && agree[0] != agree[1]) return agree[0] > agree[1] ? 0 : 1;
    if (faces[0] != faces[1]) return faces[0] ? 0 : 1;
    if (sharp[0] && sharp[2] && !sharp[1] && !sharp[3]) return 0;
    if (sharp[1] && sharp[3] && !sharp[0] && !sharp[2]) return 1;
    if (allSharp[0] != allSharp[1]) return allSharp[0] ? 1 : 0;
    const double along02 = foldCosine(q[0], q[1], q[2], q[3]);
    const double along13 = foldCosine(q[1], q[2], q[3], q[0]);
    return along13 > along02 ? 1 : 0;
}

}  // namespace detail

MeshBuilder::MeshBuilder(const GridGeometry& geometry)
    : mWorld(geometry), mCubes(geometry.cubeBox().hi), mMirrored(mirrored(geometry)) {}

const MeshBuilder::Entry& MeshBuilder::find(Index3 cube) const {
    const std::vector<Entry>& plane = cube.z == mPlane ? mCurrent : mPrevious;
    const Index key = cube.y * mCubes.x + cube.x;
    const auto it = std::lower_bound(plane.begin(), plane.end(), key,
                                     [](const Entry& e, Index k) { return e.key < k; });
    if (it == plane.end() || it->key != key)
        throw std::logic_error("MeshBuilder: no vertex for cube (" + std::to_string(cube.x) + ", " +
                               std::to_string(cube.y) + ", " + std::to_string(cube.z) +
                               ") of a bipolar edge: every active cube's vertex is needed");
    return *it;
}

void MeshBuilder::add(const IsoVertex* vertices, std::size_t n, std::vector<MeshTriangle>& out) {
    for (std::size_t i = 0; i < n; ++i) addOne(vertices[i], out);
}

void MeshBuilder::addOne(const IsoVertex& v, std::vector<MeshTriangle>& out) {
    const Index3 c = v.cube;
    const Index key = c.y * mCubes.x + c.x;
    if (c.z != mPlane) {
        if (c.z < mPlane) throw std::logic_error("MeshBuilder: vertices out of cube order");
        if (c.z == mPlane + 1) mPrevious.swap(mCurrent);
        else mPrevious.clear();
        mCurrent.clear();
        mPlane = c.z;
        mLastKey = -1;
    }
    if (key <= mLastKey) throw std::logic_error("MeshBuilder: vertices out of cube order");
    mLastKey = key;
    mCurrent.push_back({key, mCount++, v.meshPositionMm,
                        {v.meshNormal[0], v.meshNormal[1], v.meshNormal[2]},
                        v.meshType != VertexType::Smooth});

    // The three grid edges from the cube's minimum corner; corner bit 0 is that corner, bit
    // 1 << a the edge's other end along axis a.
    const bool lowBelow = (v.belowCorners & 1u) != 0;
    for (int a = 0; a < 3; ++a) {
        if (lowBelow == ((v.belowCorners >> (1 << a) & 1u) != 0)) continue;  // not bipolar
        const int u = (a + 1) % 3, w = (a + 2) % 3;
        if (c[u] == 0 || c[w] == 0) continue;  // a cube of the quad lies outside the grid
        // Cubes at (u, w) offsets (-1,-1), (0,-1), (0,0), (-1,0): counter-clockwise about +a
        // (u x w = a), so the quad faces +a, where the values fall when the low end is above.
        Index3 cubes[4] = {c, c, c, c};
        cubes[0][u] -= 1;
        cubes[0][w] -= 1;
        cubes[1][w] -= 1;
        cubes[3][u] -= 1;
        std::array<const Entry*, 4> e{};
        for (int k = 0; k < 4; ++k) e[static_cast<std::size_t>(k)] = &find(cubes[k]);
        if (lowBelow != mMirrored) std::swap(e[1], e[3]);  // outward is -a (or mirrored)
        const std::array<Vec3d, 4> q = {e[0]->positionMm, e[1]->positionMm, e[2]->positionMm,
                                        e[3]->positionMm};
        Vec3d facing = sub(mWorld.worldFromGrid(Vec3d{a == 0 ? 1.0 : 0.0, a == 1 ? 1.0 : 0.0, a == 2 ? 1.0 : 0.0}),
                           mWorld.worldFromGrid(Vec3d{0.0, 0.0, 0.0}));
        if (lowBelow) facing = {-facing[0], -facing[1], -facing[2]};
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
}

std::vector<MeshTriangle> buildMesh(const std::vector<IsoVertex>& vertices,
                                    const GridGeometry& geometry) {
    MeshBuilder builder(geometry);
    std::vector<MeshTriangle> triangles;
    builder.add(vertices.data(), vertices.size(), triangles);
    return triangles;
}

}  // namespace sharpct
