#include "sharpct/sparsify.hpp"

#include <algorithm>
#include <cmath>
#include <tuple>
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

}  // namespace

std::vector<IsoVertex> sparsify(const std::vector<IsoVertex>& vertices,
                                const SparsifyParams& params) {
    std::vector<Candidate> candidates;
    for (std::size_t i = 0; i < vertices.size(); ++i) {
        const IsoVertex& v = vertices[i];
        if (v.type == VertexType::Smooth) continue;
        const int rank = (params.cornersFirst && v.type == VertexType::Corner) ? 0 : 1;
        candidates.push_back({rank, distanceToCubeCentre2(v), containingCube(v), v.cube, i});
    }
    std::sort(candidates.begin(), candidates.end(),
              [](const Candidate& a, const Candidate& b) { return a.key() < b.key(); });

    // A candidate is deleted iff its containing cube neighbours (or is) a kept one's.
    std::unordered_set<Index3, CubeHash> blocked;
    std::vector<std::size_t> kept;
    for (const Candidate& c : candidates) {
        if (blocked.count(c.cube)) continue;
        kept.push_back(c.index);
        for (Index dz = -1; dz <= 1; ++dz)
            for (Index dy = -1; dy <= 1; ++dy)
                for (Index dx = -1; dx <= 1; ++dx)
                    blocked.insert({c.cube.x + dx, c.cube.y + dy, c.cube.z + dz});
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
