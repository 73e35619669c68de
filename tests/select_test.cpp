// Tests of select.hpp: the three selection tests of Section 4 and the G' boundary rule.
#include "sharpct/select.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <deque>
#include <random>
#include <set>

using namespace sharpct;

namespace {

// f = x (mm), spacing 1, isovalue 10.5: the isosurface is the plane x = 10.5, crossing the
// grid edges between x = 10 and x = 11 only. (f = y or z with `axis`.)
struct PlaneField {
    GridGeometry geom{{24, 24, 24}, {1, 1, 1}, {0, 0, 0}};
    Volume volume{geom, ScalarType::Float64};
    GradientField gradients;
    double isovalue = 10.5;

    explicit PlaneField(int axis = 0) {
        forEach(geom.vertexBox(), [&](const Index3& p) { volume.setValueAt(p, double(p[axis])); });
        gradients = computeGradients(volume, geom.vertexBox(), isovalue, 1e-6);
    }
    std::vector<Index3> select(const Index3& cube, const BoxArray<std::uint8_t>& reliable,
                               const SelectParams& params = {}) {
        MarkBits bits(geom);
        markBitsInto(gradients.flags, reliable, geom.vertexBox(), bits, params.componentNearSurface);
        GradientSelector selector(bits, geom, params);
        std::vector<Index3> out;
        selector.select(
            cube, [&](const Index3& w) { return volume.valueAt(w) - isovalue; },
            [&](const Index3& w) { return gradients.gradient(w); }, out);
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

namespace {

// Section 4's rule 4 written out plainly: a breadth-first search over the region's vertices.
std::vector<Index3> referenceCandidates(const GridGeometry& geom, const Index3& cube,
                                        const BoxArray<std::uint8_t>& reliable,
                                        const GradientField& g, int r) {
    const Box region = Box{{cube.x - r, cube.y - r, cube.z - r},
                           {cube.x + r + 2, cube.y + r + 2, cube.z + r + 2}}
                           .intersect(geom.vertexBox());
    std::set<std::tuple<Index, Index, Index>> inG, boundary;
    std::deque<Index3> queue;
    for (int b = 0; b < 8; ++b) {
        const Index3 v{cube.x + (b & 1), cube.y + ((b >> 1) & 1), cube.z + ((b >> 2) & 1)};
        inG.insert({v.z, v.y, v.x});
        queue.push_back(v);
    }
    while (!queue.empty()) {
        const Index3 u = queue.front();
        queue.pop_front();
        for (int d = 0; d < 3; ++d)
            for (int s : {-1, 1}) {
                Index3 w = u;
                w[d] += s;
                if (!region.contains(w) || inG.count({w.z, w.y, w.x})) continue;
                if (reliable(w)) {
                    boundary.insert({w.z, w.y, w.x});
                } else {
                    inG.insert({w.z, w.y, w.x});
                    queue.push_back(w);
                }
            }
    }
    std::set<std::tuple<Index, Index, Index>> all = boundary;
    for (int b = 0; b < 8; ++b)
        all.insert({cube.z + ((b >> 2) & 1), cube.y + ((b >> 1) & 1), cube.x + (b & 1)});
    std::vector<Index3> out;
    for (const auto& [z, y, x] : all)
        if (reliable({x, y, z}) && (g.flags({x, y, z}) & kNearIsosurface)) out.push_back({x, y, z});
    return out;
}

}  // namespace

TEST(Select, BitParallelSearchEqualsAPlainBreadthFirstSearch) {
    // A plane at x = 10.5 tilted so that every tangent plane meets every cube's scaled box:
    // with a huge cubeScale the plane test passes and the selection is exactly the candidates.
    // Random marks (dense and sparse) make G' wander; cubes at the grid's faces clip the region.
    PlaneField f;
    std::mt19937 rng(7);
    SelectParams wide;
    wide.cubeScale = 1e6;
    int wandering = 0;
    // Density 1: every neighbourhood is reliable, the selector's short cut (no search).
    for (const double density : {0.3, 0.55, 0.8, 0.95, 1.0}) {
        for (const int r : {1, 4, 7}) {
            wide.regionRadius = r;
            BoxArray<std::uint8_t> reliable(f.geom.vertexBox(), 0);
            std::bernoulli_distribution on(density);
            // Only defined gradients can be reliable (grid-face vertices have none here).
            forEach(f.geom.vertexBox(), [&](const Index3& p) {
                reliable(p) = on(rng) && (f.gradients.flags(p) & kGradientDefined) ? 1 : 0;
            });
            for (const Index3 cube : {Index3{10, 11, 12}, Index3{10, 0, 3}, Index3{10, 22, 22},
                                      Index3{10, 5, 20}, Index3{10, 17, 1}}) {
                const auto expected = referenceCandidates(f.geom, cube, reliable, f.gradients, r);
                const auto got = f.select(cube, reliable, wide);
                EXPECT_EQ(got, expected) << "density " << density << " r " << r;
                wandering += expected.size() > 30 ? 1 : 0;
            }
        }
    }
    EXPECT_GT(wandering, 5);  // the patterns did exercise long searches
}

TEST(Select, BitParallelSearchHandlesWideGridsAndBothEnds) {
    // Rows longer than one word, and cubes at x = 0 and x = nx - 2, where the region window
    // reads the zero pad on either side of a row.
    GridGeometry geom{{150, 12, 12}, {1, 1, 1}, {0, 0, 0}};
    Volume volume{geom, ScalarType::Float64};
    // f = y: the isosurface y = 5.5 meets every row of x.
    forEach(geom.vertexBox(), [&](const Index3& p) { volume.setValueAt(p, double(p.y)); });
    const GradientField g = computeGradients(volume, geom.vertexBox(), 5.5, 1e-6);
    std::mt19937 rng(3);
    std::bernoulli_distribution on(0.6);
    BoxArray<std::uint8_t> reliable(geom.vertexBox(), 0);
    forEach(geom.vertexBox(), [&](const Index3& p) {
        reliable(p) = on(rng) && (g.flags(p) & kGradientDefined) ? 1 : 0;
    });
    MarkBits bits(geom);
    markBitsInto(g.flags, reliable, geom.vertexBox(), bits);
    SelectParams wide;
    wide.cubeScale = 1e6;
    GradientSelector selector(bits, geom, wide);
    for (const Index cx : {Index(0), Index(1), Index(60), Index(63), Index(64), Index(127),
                           Index(128), Index(147), Index(148)}) {
        const Index3 cube{cx, 5, 5};
        std::vector<Index3> got;
        selector.select(
            cube, [&](const Index3& w) { return volume.valueAt(w) - 5.5; },
            [&](const Index3& w) { return g.gradient(w); }, got);
        EXPECT_EQ(got, referenceCandidates(geom, cube, reliable, g, 4)) << "cube x " << cx;
    }
}

TEST(Select, EachUnreliableNeighbourOfTheCubeGrowsTheComponent) {
    // All marks set but one of the 24 grid neighbours of the cube's vertices: G' then takes
    // that vertex, and its neighbour beyond (on the isosurface, which runs along the step)
    // becomes a candidate. Checks every position the selector's all-reliable short cut
    // inspects.
    SelectParams wide;
    wide.cubeScale = 1e6;
    const Index3 cube{10, 10, 10};
    int checked = 0;
    for (int b = 0; b < 8; ++b) {
        const Index3 v{cube.x + (b & 1), cube.y + ((b >> 1) & 1), cube.z + ((b >> 2) & 1)};
        for (int d = 0; d < 3; ++d) {
            PlaneField f((d + 1) % 3);
            Index3 w = v;
            w[d] += ((v[d] == cube[d]) ? -1 : 1);  // the neighbour outside the cube
            BoxArray<std::uint8_t> reliable(f.geom.vertexBox(), 0);
            forEach(f.geom.vertexBox(), [&](const Index3& p) {
                reliable(p) = (f.gradients.flags(p) & kGradientDefined) ? 1 : 0;
            });
            reliable(w) = 0;
            const auto expected = referenceCandidates(f.geom, cube, reliable, f.gradients, 4);
            Index3 beyond = w;
            beyond[d] += w[d] < cube[d] ? -1 : 1;
            EXPECT_TRUE(has(expected, beyond));  // the case does grow the selection
            EXPECT_EQ(f.select(cube, reliable, wide), expected)
                << "unreliable " << w.x << "," << w.y << "," << w.z;
            ++checked;
        }
    }
    EXPECT_EQ(checked, 24);
}

TEST(Select, NearTheSurfaceTheComponentDoesNotGoRoundThroughUnreliableSpace) {
    // The isosurface x = 10.5 has near vertices at x = 10, 11; one step off it lies in x 9-12.
    // Everything is unreliable but a fence at y = 13 across that band and candidates at
    // y = 15. The paper's G' goes round the fence through the unreliable space beyond x 9-12
    // and reaches y = 15; near the surface it stops at the fence.
    PlaneField f;
    BoxArray<std::uint8_t> reliable(f.geom.vertexBox(), 0);
    forEach(f.geom.vertexBox(), [&](const Index3& p) {
        reliable(p) = (p.y == 13 && p.x >= 9 && p.x <= 12) || (p.y == 15 && (p.x == 10 || p.x == 11));
    });
    const Index3 cube{10, 11, 12};
    const auto paper = f.select(cube, reliable);
    EXPECT_TRUE(has(paper, {10, 15, 12}));
    EXPECT_TRUE(has(paper, {10, 13, 12}));
    SelectParams near;
    near.componentNearSurface = true;
    const auto ct = f.select(cube, reliable, near);
    EXPECT_TRUE(has(ct, {10, 13, 12}));
    for (const Index3& w : ct) EXPECT_LE(w.y, 13) << w.x << "," << w.y << "," << w.z;
}
