/// @file grid.hpp
/// @brief Index boxes and the geometry of a regular grid (dims, spacing, origin).
///
/// Conventions used everywhere in sharpct:
/// - Voxel (grid vertex) (i,j,k) sits at world position origin + (i*sx, j*sy, k*sz) in
///   millimetres; x is the fastest index in memory.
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

/// Geometry of a regular grid: vertex counts, spacing and origin (world millimetres).
struct GridGeometry {
    Index3 dims;
    Vec3d spacingMm{1.0, 1.0, 1.0};
    Vec3d originMm{0.0, 0.0, 0.0};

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
    /// World position (mm) of a point given in grid coordinates.
    Vec3d worldFromGrid(const Vec3d& g) const {
        return {originMm[0] + g[0] * spacingMm[0], originMm[1] + g[1] * spacingMm[1],
                originMm[2] + g[2] * spacingMm[2]};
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
