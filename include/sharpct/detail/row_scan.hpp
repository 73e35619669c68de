/// @file row_scan.hpp
/// @brief Whole-row byte reductions the compiler vectorises (min, or): the cheap tests that let
///        stage kernels skip rows with nothing to do.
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

}  // namespace sharpct::detail
