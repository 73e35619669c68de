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
};

/// The cube containing a vertex: floor of its grid position (may lie just outside the grid).
Index3 containingCube(const IsoVertex& v);

/// Squared distance (grid units) from the vertex to the centre of its containing cube.
double distanceToCubeCentre2(const IsoVertex& v);

/// The sparse feature set, returned in order of producing cube (z, y, x).
std::vector<IsoVertex> sparsify(const std::vector<IsoVertex>& vertices,
                                const SparsifyParams& params = {});

}  // namespace sharpct
