#include "sharpct/sparsify.hpp"

#include <algorithm>
#include <cmath>
#include <tuple>
#include <array>
#include <unordered_map>
#include <unordered_set>

namespace sharpct {

Index3 containingCube(const IsoVertex& v) {
    return {static_cast<Index>(std::floor(v.positionGrid[0])),
            static_cast<Index>(std::floor(v.positionGrid[1])),
            static_cast<Index>(std::floor(v.positionGrid[2]))};
}

double distanceToCubeCentre2(const IsoVertex& v) {
    const Index3 c = containingCube(v);
    double d2 = 0.0;
    for (int d = 0; d < 3; ++d) {
        const double e = v.positionGrid[d] - (static_cast<double>(c[d]) + 0.5);
        d2 += e * e;
    }
    return d2;
}

namespace {

struct Candidate {
    int rank;          // 0 corners (when first), 1 otherwise
    double distance2;  // to the containing cube's centre, grid units
    Index3 cube;       // containing cube
    Index3 producer;   // producing cube
    std::size_t index;

    auto key() const {
        return std::make_tuple(rank, distance2, cube.z, cube.y, cube.x, producer.z, producer.y,
                               producer.x);
    }
};

struct CubeHash {
    std::size_t operator()(const Index3& c) const {
        std::size_t h = static_cast<std::size_t>(c.x) * 0x9E3779B97F4A7C15ull;
        h ^= static_cast<std::size_t>(c.y) * 0xC2B2AE3D27D4EB4Full + (h << 6) + (h >> 2);
        h ^= static_cast<std::size_t>(c.z) * 0x165667B19E3779F9ull + (h << 6) + (h >> 2);
        return h;
    }
};

/// The greedy pass by distance: a candidate is kept unless a kept one lies within `radius`
/// (units of the smallest spacing); kept points are hashed in cells of that size.
std::vector<std::size_t> keepApart(const std::vector<IsoVertex>& vertices,
                                   const std::vector<Candidate>& candidates, double radius,
                                   const Vec3d& spacingMm) {
    const double unit = std::min({spacingMm[0], spacingMm[1], spacingMm[2]});
    auto scaled = [&](const IsoVertex& v) {
        return std::array<double, 3>{v.positionGrid[0] * spacingMm[0] / unit,
                                     v.positionGrid[1] * spacingMm[1] / unit,
                                     v.positionGrid[2] * spacingMm[2] / unit};
    };
    auto cellOf = [&](const std::array<double, 3>& p) {
        return Index3{static_cast<Index>(std::floor(p[0] / radius)),
                      static_cast<Index>(std::floor(p[1] / radius)),
                      static_cast<Index>(std::floor(p[2] / radius))};
    };
    std::unordered_map<Index3, std::vector<std::array<double, 3>>, CubeHash> cells;
    std::vector<std::size_t> kept;
    for (const Candidate& c : candidates) {
        const std::array<double, 3> p = scaled(vertices[c.index]);
        const Index3 cell = cellOf(p);
        bool near = false;
        for (Index dz = -1; dz <= 1 && !near; ++dz)
            for (Index dy = -1; dy <= 1 && !near; ++dy)
                for (Index dx = -1; dx <= 1 && !near; ++dx) {
                    const auto it = cells.find({cell.x + dx, cell.y + dy, cell.z + dz});
                    if (it == cells.end()) continue;
                    for (const auto& q : it->second) {
                        const double d0 = p[0] - q[0], d1 = p[1] - q[1], d2 = p[2] - q[2];
                        if (d0 * d0 + d1 * d1 + d2 * d2 < radius * radius) near = true;
                    }
                }
        if (near) continue;
        kept.push_back(c.index);
        cells[cell].push_back(p);
    }
    return kept;
}

}  // namespace

std::vector<IsoVertex> sparsify(const std::vector<IsoVertex>& vertices,
                                const SparsifyParams& params, const Vec3d& spacingMm) {
    std::vector<Candidate> candidates;
    for (std::size_t i = 0; i < vertices.size(); ++i) {
        const IsoVertex& v = vertices[i];
        if (v.type == VertexType::Smooth) continue;
        const int rank = (params.cornersFirst && v.type == VertexType::Corner) ? 0 : 1;
        candidates.push_back({rank, distanceToCubeCentre2(v), containingCube(v), v.cube, i});
    }
    std::sort(candidates.begin(), candidates.end(),
              [](const Candidate& a, const Candidate& b) { return a.key() < b.key(); });

    std::vector<std::size_t> kept;
    if (params.minDistanceVoxels > 0.0) {
        kept = keepApart(vertices, candidates, params.minDistanceVoxels, spacingMm);
    } else {
        // A candidate is deleted iff its containing cube neighbours (or is) a kept one's.
        std::unordered_set<Index3, CubeHash> blocked;
        for (const Candidate& c : candidates) {
            if (blocked.count(c.cube)) continue;
            kept.push_back(c.index);
            for (Index dz = -1; dz <= 1; ++dz)
                for (Index dy = -1; dy <= 1; ++dy)
                    for (Index dx = -1; dx <= 1; ++dx)
                        blocked.insert({c.cube.x + dx, c.cube.y + dy, c.cube.z + dz});
        }
    }
    // Output order is defined by the producing cube, never by the greedy order.
    std::sort(kept.begin(), kept.end(), [&](std::size_t a, std::size_t b) {
        const Index3 &ca = vertices[a].cube, &cb = vertices[b].cube;
        return std::tie(ca.z, ca.y, ca.x) < std::tie(cb.z, cb.y, cb.x);
    });
    std::vector<IsoVertex> out;
    out.reserve(kept.size());
    for (std::size_t i : kept) out.push_back(vertices[i]);
    return out;
}

}  // namespace sharpct
