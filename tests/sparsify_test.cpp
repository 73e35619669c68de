// Tests of sparsify.hpp: the grid-based greedy sparsification of Section 6.
#include "sharpct/sparsify.hpp"

#include <gtest/gtest.h>

#include <cstdlib>
#include <algorithm>
#include <cmath>
#include <random>

using namespace sharpct;

namespace {

IsoVertex at(double x, double y, double z, VertexType t) {
    IsoVertex v;
    v.positionGrid = {x, y, z};
    v.cube = {Index(std::floor(x)), Index(std::floor(y)), Index(std::floor(z))};
    v.type = t;
    return v;
}

bool neighbours(const Index3& a, const Index3& b) {
    return std::abs(a.x - b.x) <= 1 && std::abs(a.y - b.y) <= 1 && std::abs(a.z - b.z) <= 1;
}

}  // namespace

TEST(Sparsify, KeptFeaturesAreNeverInNeighbouringCubes) {
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(0.0, 12.0);
    std::vector<IsoVertex> in;
    for (int i = 0; i < 3000; ++i)
        in.push_back(at(u(rng), u(rng), u(rng), i % 7 == 0 ? VertexType::Corner : VertexType::Edge));
    const std::vector<IsoVertex> out = sparsify(in);
    ASSERT_GT(out.size(), 20u);
    for (std::size_t i = 0; i < out.size(); ++i)
        for (std::size_t j = i + 1; j < out.size(); ++j)
            EXPECT_FALSE(neighbours(containingCube(out[i]), containingCube(out[j])));
    // Maximal: every deleted candidate has a kept one in a neighbouring cube.
    for (const IsoVertex& v : in) {
        bool covered = false;
        for (const IsoVertex& k : out) covered = covered || neighbours(containingCube(v), containingCube(k));
        EXPECT_TRUE(covered);
    }
}

TEST(Sparsify, SmoothVerticesAreNeverCandidates) {
    std::vector<IsoVertex> in{at(0.5, 0.5, 0.5, VertexType::Smooth)};
    EXPECT_TRUE(sparsify(in).empty());
}

TEST(Sparsify, CornersComeFirstUnlessThePlainOrderIsAsked) {
    // An edge vertex at its cube centre and a corner vertex off-centre one cube away.
    std::vector<IsoVertex> in{at(2.5, 2.5, 2.5, VertexType::Edge),
                              at(3.9, 2.5, 2.5, VertexType::Corner)};
    const auto cornersFirst = sparsify(in);
    ASSERT_EQ(cornersFirst.size(), 1u);
    EXPECT_EQ(cornersFirst[0].type, VertexType::Corner);
    SparsifyParams plain;
    plain.cornersFirst = false;
    const auto byDistance = sparsify(in, plain);
    ASSERT_EQ(byDistance.size(), 1u);
    EXPECT_EQ(byDistance[0].type, VertexType::Edge);
}

TEST(Sparsify, NearestToCubeCentreWinsAndTiesGoByCubeIndex) {
    std::vector<IsoVertex> in{at(5.1, 5.5, 5.5, VertexType::Edge), at(6.45, 5.5, 5.5, VertexType::Edge),
                              at(7.3, 5.5, 5.5, VertexType::Edge)};
    auto out = sparsify(in);
    ASSERT_EQ(out.size(), 1u);
    EXPECT_DOUBLE_EQ(out[0].positionGrid[0], 6.45);
    // Equal distances: the lower cube index (z, y, x order) is kept.
    std::vector<IsoVertex> tie{at(8.5, 5.5, 5.5, VertexType::Edge), at(7.5, 5.5, 5.5, VertexType::Edge)};
    out = sparsify(tie);
    ASSERT_EQ(out.size(), 1u);
    EXPECT_DOUBLE_EQ(out[0].positionGrid[0], 7.5);
}

TEST(Sparsify, OutputIsInProducingCubeOrderWhateverTheInputOrder) {
    std::vector<IsoVertex> in{at(9.5, 0.5, 0.5, VertexType::Edge), at(0.5, 0.5, 0.5, VertexType::Edge),
                              at(4.5, 0.5, 0.5, VertexType::Corner)};
    const auto out = sparsify(in);
    ASSERT_EQ(out.size(), 3u);
    EXPECT_EQ(out[0].cube.x, 0);
    EXPECT_EQ(out[1].cube.x, 4);
    EXPECT_EQ(out[2].cube.x, 9);
}

TEST(Sparsify, ByDistanceKeptPointsAreApartAndCoverADenseLine) {
    // Candidates every 0.3 voxel along a diagonal line (anisotropic grid: distances in units
    // of the smallest spacing): kept points are at least r apart, every candidate lies within
    // r of a kept one, and consecutive kept points are at most 2r apart.
    const Vec3d spacing{0.5, 0.5, 1.0};
    std::vector<IsoVertex> in;
    for (int i = 0; i < 400; ++i) {
        const double t = 0.3 * i;  // in units of the smallest spacing
        in.push_back(at(0.6 * t + 0.13, 0.48 * t + 0.21, 0.32 * t / 2.0 + 0.37, VertexType::Edge));
    }
    SparsifyParams p;
    p.minDistanceVoxels = 1.25;
    const auto out = sparsify(in, p, spacing);
    auto dist = [&](const IsoVertex& a, const IsoVertex& b) {
        double d2 = 0.0;
        for (int d = 0; d < 3; ++d) {
            const double e = (a.positionGrid[d] - b.positionGrid[d]) * spacing[d] / 0.5;
            d2 += e * e;
        }
        return std::sqrt(d2);
    };
    ASSERT_GT(out.size(), 10u);
    for (std::size_t i = 0; i < out.size(); ++i)
        for (std::size_t j = i + 1; j < out.size(); ++j) EXPECT_GE(dist(out[i], out[j]), 1.25);
    for (const IsoVertex& v : in) {
        double nearest = 1e9;
        for (const IsoVertex& k : out) nearest = std::min(nearest, dist(v, k));
        EXPECT_LT(nearest, 1.25);
    }
    std::vector<double> along;
    for (const IsoVertex& k : out) along.push_back(dist(k, in.front()));
    std::sort(along.begin(), along.end());
    for (std::size_t i = 0; i + 1 < along.size(); ++i) EXPECT_LE(along[i + 1] - along[i], 2.5);
}
