/// @file vertex.hpp
/// @brief Isosurface vertex of one active cube from selected gradients: the SVD solve of
///        Section 5 / Appendix B, with edge/corner classification.
#pragma once

#include "sharpct/grid.hpp"

#include <array>
#include <cstdint>
#include <vector>

namespace sharpct {

/// Number of large singular values of A = M^T M: 3 corner, 2 edge, 1 smooth (Appendix B).
enum class VertexType : std::uint8_t { Smooth = 1, Edge = 2, Corner = 3 };

/// One isosurface vertex, produced for one active cube.
struct IsoVertex {
    Index3 cube;                         ///< the active cube that produced it (min vertex)
    Vec3d positionMm{};                  ///< world position, millimetres
    std::array<float, 3> direction{};    ///< unit edge direction (u1 x u2) for edges, else 0
    VertexType type = VertexType::Smooth;
    std::uint8_t selectedCount = 0;      ///< gradients used (saturated at 255)
    bool fallback = false;               ///< no gradient, or solution too far: placed at q
};

}  // namespace sharpct
