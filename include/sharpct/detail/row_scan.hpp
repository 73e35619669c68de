/// @file row_scan.hpp
/// @brief Whole-row byte reductions the compiler vectorises (min, or, counts): the cheap tests
///        that let stage kernels skip rows with nothing to do, and the near-isosurface counts.
#pragma once

#include "sharpct/grid.hpp"

#include <cstdint>

namespace sharpct::detail {

/// Smallest byte of p[0, n) (255 for an empty row).
inline std::uint8_t rowMin(const std::uint8_t* p, Index n) {
    std::uint8_t m = 255;
    for (Index i = 0; i < n; ++i) m = p[i] < m ? p[i] : m;
    return m;
}

/// Bitwise or of p[0, n).
inline std::uint8_t rowOr(const std::uint8_t* p, Index n) {
    std::uint8_t m = 0;
    for (Index i = 0; i < n; ++i) m = static_cast<std::uint8_t>(m | p[i]);
    return m;
}

/// Over a row of n vertices: those near the isosurface (flags bit 1, kNearIsosurface), and of
/// them those with flags bit 0 (kGradientDefined) and those with a non-zero mark.
struct RowNearCounts {
    Index near = 0, defined = 0, marked = 0;
};
inline RowNearCounts countNear(const std::uint8_t* flags, const std::uint8_t* marks, Index n) {
    RowNearCounts c;
    // 16-bit sums over blocks they cannot overflow in: the loop vectorises 8 or 16 wide.
    for (Index x0 = 0; x0 < n; x0 += 65535) {
        const Index x1 = n - x0 < 65535 ? n : x0 + 65535;
        std::uint16_t near = 0, defined = 0, marked = 0;
        for (Index x = x0; x < x1; ++x) {
            const auto isNear = static_cast<std::uint16_t>((flags[x] >> 1) & 1);
            near = static_cast<std::uint16_t>(near + isNear);
            defined = static_cast<std::uint16_t>(defined + (isNear & flags[x]));
            marked = static_cast<std::uint16_t>(marked + (isNear & (marks[x] != 0)));
        }
        c.near += near;
        c.defined += defined;
        c.marked += marked;
    }
    return c;
}

}  // namespace sharpct::detail
