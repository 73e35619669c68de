// Tests of select.hpp: the three selection tests of Section 4 and the G' boundary rule.
#include "sharpct/select.hpp"

#include <gtest/gtest.h>

#include <algorithm>

using namespace sharpct;

namespace {

// f = x (mm), spacing 1, isovalue 10.5: the isosurface is the plane x = 10.5, crossing the
// grid edges between x = 10 and x = 11 only.
struct PlaneField {
    GridGeometry geom{{24, 24, 24}, {1, 1, 1}, {0, 0, 0}};
    Volume volume{geom, ScalarType::Float64};
    GradientField gradients;
    double isovalue = 10.5;

    PlaneField() {
        forEach(geom.vertexBox(), [&](const Index3& p) { volume.setValueAt(p, double(p.x)); });
        gradients = computeGradients(volume, geom.vertexBox(), isovalue, 1e-6);
    }
    std::vector<Index3> select(const Index3& cube, const BoxArray<std::uint8_t>& reliable) {
        GradientSelector selector(gradients, reliable, geom, SelectParams{});
        std::vector<Index3> out;
        selector.select(cube, [&](const Index3& w) { return volume.valueAt(w) - isovalue; }, out);
        return out;
    }
};

bool has(const std::vector<Index3>& v, const Index3& p) {
    return std::find(v.begin(), v.end(), p) != v.end();
}

}  // namespace

TEST(Select, AllReliableGivesTheCubeAndItsBipolarNeighbours) {
    PlaneField f;
    const BoxArray<std::uint8_t> reliable(f.geom.vertexBox(), 1);
    const Index3 cube{10, 11, 12};
    EXPECT_TRUE(isActiveCube(f.gradients, cube));
    EXPECT_FALSE(isActiveCube(f.gradients, {11, 11, 12}));
    const auto s = f.select(cube, reliable);
    // G' = the 8 cube vertices; its boundary = their 24 outside neighbours. Of those, only the
    // 16 on the y and z sides are bipolar-edge endpoints (x = 10 or 11). 8 + 16 = 24.
    EXPECT_EQ(s.size(), 24u);
    EXPECT_TRUE(has(s, {10, 10, 12}));   // y- side
    EXPECT_TRUE(has(s, {11, 13, 13}));   // y+ side
    EXPECT_FALSE(has(s, {9, 11, 12}));   // x- side: not near the isosurface
    EXPECT_FALSE(has(s, {10, 9, 12}));   // two steps away: not on G's boundary
    EXPECT_TRUE(std::is_sorted(s.begin(), s.end(), [](const Index3& a, const Index3& b) {
        return std::tie(a.z, a.y, a.x) < std::tie(b.z, b.y, b.x);
    }));
}

TEST(Select, UnreliableVerticesPushTheBoundaryOutward) {
    PlaneField f;
    BoxArray<std::uint8_t> reliable(f.geom.vertexBox(), 1);
    const Index3 cube{10, 11, 12};
    // Make a 4x6x6 block around the cube unreliable: G' grows through it, the selected
    // vertices are the reliable ones just outside, up to 2 steps away in y and z.
    forEach(Box{{9, 9, 10}, {13, 15, 16}}, [&](const Index3& p) { reliable(p) = 0; });
    const auto s = f.select(cube, reliable);
    ASSERT_FALSE(s.empty());
    for (const Index3& w : s) {
        EXPECT_TRUE(reliable(w));
        EXPECT_TRUE(w.x == 10 || w.x == 11);
        EXPECT_TRUE(w.y == 8 || w.y == 15 || w.z == 9 || w.z == 16) << w.x << "," << w.y << "," << w.z;
    }
    EXPECT_TRUE(has(s, {10, 8, 12}));
    EXPECT_TRUE(has(s, {11, 12, 16}));
}

TEST(Select, NothingBeyondTheRegionIsSelected) {
    PlaneField f;
    BoxArray<std::uint8_t> reliable(f.geom.vertexBox(), 0);
    const Index3 cube{10, 11, 12};
    // Reliable only at distance 5 from the cube: outside the 9x9x9-cube region (c-4..c+5).
    forEach(f.geom.vertexBox(), [&](const Index3& p) { reliable(p) = p.y == 6 || p.y == 17; });
    EXPECT_TRUE(f.select(cube, reliable).empty());
    forEach(f.geom.vertexBox(), [&](const Index3& p) { reliable(p) = p.y == 7 || p.y == 16; });
    const auto s = f.select(cube, reliable);
    EXPECT_FALSE(s.empty());  // distance 4 is inside
    for (const Index3& w : s) EXPECT_TRUE(w.y == 7 || w.y == 16);
}

TEST(Select, TangentPlanesThatMissTheScaledCubeAreDropped) {
    PlaneField f;
    const BoxArray<std::uint8_t> reliable(f.geom.vertexBox(), 1);
    const Index3 cube{10, 11, 12};
    // Give three vertices (all with s - sigma = -0.5) a +y gradient: the plane through w is
    // then y = w.y + 0.5. The 1.5x cube spans y in [11.5 - 0.75, 11.5 + 0.75] = [10.75, 12.25].
    // (10,10,12): y = 10.5 misses; (10,13,12): y = 13.5 misses; (10,11,12): y = 11.5 meets.
    f.gradients.gradient({10, 10, 12}) = {0, 1, 0};
    f.gradients.gradient({10, 13, 12}) = {0, 1, 0};
    f.gradients.gradient({10, 11, 12}) = {0, 1, 0};
    const auto s = f.select(cube, reliable);
    EXPECT_FALSE(has(s, {10, 10, 12}));
    EXPECT_FALSE(has(s, {10, 13, 12}));
    EXPECT_TRUE(has(s, {10, 11, 12}));
    EXPECT_EQ(s.size(), 22u);
}
