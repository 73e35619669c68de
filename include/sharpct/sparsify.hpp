/// @file sparsify.hpp
/// @brief Grid-based sparsification of sharp isosurface vertices (Section 6).
///
/// Candidates are the edge and corner vertices. They are ordered corners first, then edges
/// (or all together, the paper's plain order), each by increasing distance in grid units from
/// the vertex to the centre of the cube that contains it, ties broken by that cube's index and
/// then the producing cube's index. Greedily: keep the first, delete every later candidate whose
/// containing cube is that cube or one of its 26 neighbours; repeat. Kept vertices therefore
/// lie in cubes that are not neighbours: at least one cube width apart per axis.
/// Cost: O(n log n) for n candidates.
#pragma once

#include "sharpct/grid.hpp"
#include "sharpct/vertex.hpp"

#include <vector>

namespace sharpct {

struct SparsifyParams {
    bool cornersFirst = true;  ///< false: the paper's plain order (one list by distance)
    /// > 0 (beyond the paper): delete the candidates closer than this to a kept one instead
    /// of those in its 27 cubes, in units of the smallest spacing. Kept points are then at
    /// least this far apart and, along a densely sampled edge, at most twice as far; the
    /// paper's cube rule leaves gaps of up to about 3.5 voxels along diagonal edges.
    double minDistanceVoxels = 0.0;
};

/// The cube containing a vertex: floor of its grid position (may lie just outside the grid).
Index3 containingCube(const IsoVertex& v);

/// Squared distance (grid units) from the vertex to the centre of its containing cube.
double distanceToCubeCentre2(const IsoVertex& v);

/// The sparse feature set, returned in order of producing cube (z, y, x). `spacingMm` is
/// the grid's (for SparsifyParams::minDistanceVoxels).
std::vector<IsoVertex> sparsify(const std::vector<IsoVertex>& vertices,
                                const SparsifyParams& params = {},
                                const Vec3d& spacingMm = {1.0, 1.0, 1.0});

}  // namespace sharpct
