// Tests of detail/row_scan.hpp: the vectorised row reductions against plain loops.
#include "sharpct/detail/row_scan.hpp"

#include "sharpct/gradient.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

using namespace sharpct;

TEST(RowScan, CountNearEqualsAPlainLoopAcrossItsBlocks) {
    static_assert(kNearIsosurface == 2 && kGradientDefined == 1, "the bits countNear reads");
    // Random flag bytes (all bits, so that other bits must not count) and marks, for lengths
    // around the 16-bit blocks' boundary and with every vertex near (the sums' largest).
    std::uint32_t state = 2024;
    auto next = [&] {
        state = state * 1664525u + 1013904223u;
        return static_cast<std::uint8_t>(state >> 24);
    };
    for (const Index n : {Index(0), Index(1), Index(17), Index(65535), Index(65536), Index(200001)}) {
        for (const bool allNear : {false, true}) {
            std::vector<std::uint8_t> flags(static_cast<std::size_t>(n)), marks(flags.size());
            for (std::size_t i = 0; i < flags.size(); ++i) {
                flags[i] = allNear ? static_cast<std::uint8_t>(next() | kNearIsosurface) : next();
                marks[i] = next() % 3 == 0 ? 0 : next();
            }
            Index near = 0, defined = 0, marked = 0;
            for (std::size_t i = 0; i < flags.size(); ++i) {
                if (!(flags[i] & kNearIsosurface)) continue;
                ++near;
                defined += (flags[i] & kGradientDefined) ? 1 : 0;
                marked += marks[i] ? 1 : 0;
            }
            const detail::RowNearCounts c = detail::countNear(flags.data(), marks.data(), n);
            EXPECT_EQ(c.near, near) << n;
            EXPECT_EQ(c.defined, defined) << n;
            EXPECT_EQ(c.marked, marked) << n;
            if (allNear) EXPECT_EQ(c.near, n);
        }
    }
}
