/// @file grid.hpp
/// @brief Index boxes and the geometry of a regular grid (dims, spacing, origin, directions).
///
/// Conventions used everywhere in sharpct:
/// - Every stage works in the grid-aligned frame: voxel (grid vertex) (i,j,k) sits at
///   (i*sx, j*sy, k*sz) millimetres from voxel 0; x is the fastest index in memory.
/// - The world (scanner) position of that voxel is origin + D (i*sx, j*sy, k*sz), D the
///   direction matrix whose columns are the unit world vectors of the grid axes (identity
///   unless the header says otherwise; orthonormal, a flip allowed). Positions and vectors are
///   mapped into the world only where they leave the library, by worldFromGrid / worldVector.
/// - Cube (i,j,k) is the grid cube whose minimum corner is vertex (i,j,k); cubes exist for
///   0 <= i < nx-1 (and likewise for y, z).
/// - Boxes are half-open: [lo, hi).
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>

namespace sharpct {

using Index = std::int64_t;

struct Index3 {
    Index x = 0, y = 0, z = 0;

    Index& operator[](int d) { return d == 0 ? x : (d == 1 ? y : z); }
    Index operator[](int d) const { return d == 0 ? x : (d == 1 ? y : z); }
    friend bool operator==(const Index3& a, const Index3& b) {
        return a.x == b.x && a.y == b.y && a.z == b.z;
    }
    friend bool operator!=(const Index3& a, const Index3& b) { return !(a == b); }
    friend Index3 operator+(const Index3& a, const Index3& b) {
        return {a.x + b.x, a.y + b.y, a.z + b.z};
    }
    friend Index3 operator-(const Index3& a, const Index3& b) {
        return {a.x - b.x, a.y - b.y, a.z - b.z};
    }
    Index volume() const { return x * y * z; }
};

using Vec3d = std::array<double, 3>;

/// Half-open index box [lo, hi).
struct Box {
    Index3 lo, hi;

    Index3 size() const { return hi - lo; }
    Index count() const { return empty() ? 0 : size().volume(); }
    bool empty() const { return hi.x <= lo.x || hi.y <= lo.y || hi.z <= lo.z; }
    bool contains(const Index3& p) const {
        return p.x >= lo.x && p.x < hi.x && p.y >= lo.y && p.y < hi.y && p.z >= lo.z &&
               p.z < hi.z;
    }
    bool contains(const Box& b) const {
        return b.empty() || (b.lo.x >= lo.x && b.lo.y >= lo.y && b.lo.z >= lo.z &&
                             b.hi.x <= hi.x && b.hi.y <= hi.y && b.hi.z <= hi.z);
    }
    /// The box grown by n voxels on every side (shrunk for negative n).
    Box expanded(Index n) const {
        return {{lo.x - n, lo.y - n, lo.z - n}, {hi.x + n, hi.y + n, hi.z + n}};
    }
    Box intersect(const Box& b) const {
        return {{std::max(lo.x, b.lo.x), std::max(lo.y, b.lo.y), std::max(lo.z, b.lo.z)},
                {std::min(hi.x, b.hi.x), std::min(hi.y, b.hi.y), std::min(hi.z, b.hi.z)}};
    }
    friend bool operator==(const Box& a, const Box& b) { return a.lo == b.lo && a.hi == b.hi; }
};

/// Geometry of a regular grid: vertex counts, spacing, origin and axis directions (world
/// millimetres).
struct GridGeometry {
    Index3 dims;
    Vec3d spacingMm{1.0, 1.0, 1.0};
    Vec3d originMm{0.0, 0.0, 0.0};
    /// directions[d]: the unit world vector of grid axis d (column d of D). Readers check
    /// that they are orthonormal (io::openVolume).
    std::array<Vec3d, 3> directions{{{1.0, 0.0, 0.0}, {0.0, 1.0, 0.0}, {0.0, 0.0, 1.0}}};
    /// Where vertex 0 of this grid lies in the grid its results are reported in: zero, unless
    /// the grid is a window of planes of a larger one (a shard, io/plane_window.hpp). The
    /// kernels work on the window's own indices (its edges are grid edges to them); the
    /// feature stage reports cubes and positions at index + indexBase, through the larger
    /// grid's origin and directions (which a window keeps), so they carry its bits.
    Index3 indexBase{0, 0, 0};

    /// D is the identity: world and grid-aligned axes agree.
    bool axisAligned() const {
        for (int c = 0; c < 3; ++c)
            for (int r = 0; r < 3; ++r)
                if (directions[c][r] != (c == r ? 1.0 : 0.0)) return false;
        return true;
    }

    Box vertexBox() const { return {{0, 0, 0}, dims}; }
    /// Cubes are indexed by their minimum vertex; there are dims-1 per axis.
    Box cubeBox() const {
        return {{0, 0, 0},
                {std::max<Index>(dims.x - 1, 0), std::max<Index>(dims.y - 1, 0),
                 std::max<Index>(dims.z - 1, 0)}};
    }
    Index vertexCount() const { return dims.volume(); }
    /// Linear index of vertex p (x fastest).
    Index linearVertex(const Index3& p) const { return p.x + dims.x * (p.y + dims.y * p.z); }
    /// Linear index of cube c over the (nx-1)(ny-1)(nz-1) cube grid (x fastest).
    Index linearCube(const Index3& c) const {
        const Index3 n = cubeBox().hi;
        return c.x + n.x * (c.y + n.y * c.z);
    }
    /// World position (mm) of a point given in grid coordinates (voxel units):
    /// origin + D (g * spacing). The one place grid positions become world positions.
    Vec3d worldFromGrid(const Vec3d& g) const {
        const Vec3d a{g[0] * spacingMm[0], g[1] * spacingMm[1], g[2] * spacingMm[2]};
        const Vec3d w = worldVector(a);
        return {originMm[0] + w[0], originMm[1] + w[1], originMm[2] + w[2]};
    }
    /// A vector of the grid-aligned frame (an edge direction, a gradient in value/mm) in
    /// world axes: D v. For orthonormal D this is right for gradients too (D^-T = D).
    Vec3d worldVector(const Vec3d& v) const {
        if (axisAligned()) return v;  // the same bits, -0 included
        Vec3d w{};
        for (int r = 0; r < 3; ++r)
            w[r] = directions[0][r] * v[0] + directions[1][r] * v[1] + directions[2][r] * v[2];
        return w;
    }
};

/// Visit every index of box b in memory order (x fastest).
template <class F>
inline void forEach(const Box& b, F&& f) {
    for (Index z = b.lo.z; z < b.hi.z; ++z)
        for (Index y = b.lo.y; y < b.hi.y; ++y)
            for (Index x = b.lo.x; x < b.hi.x; ++x) f(Index3{x, y, z});
}

}  // namespace sharpct
