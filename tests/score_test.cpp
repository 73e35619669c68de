// Tests of score.hpp on hand-made truths and detections, where every share is known.
#include "sharpct/score.hpp"

#include <gtest/gtest.h>

#include <cmath>

using namespace sharpct;

namespace {

/// A truth on a 1 mm grid: a straight convex 90-degree edge from (0,0,0) to (20,0,0) mm, a
/// concave 135-degree one from (0,10,0) to (0,10,10), corners at both ends of the first.
PhantomTruth handMade() {
    PhantomTruth t;
    t.geometry.dims = {32, 32, 32};
    t.geometry.spacingMm = {1.0, 1.0, 2.0};  // s = 1 mm: the smallest spacing
    TruthEdge a;
    for (int i = 0; i <= 200; ++i) a.pointsMm.push_back({0.1 * i, 0.0, 0.0});
    TruthEdge b;
    b.convex = false;
    b.dihedralDeg = 135.0;
    for (int i = 0; i <= 100; ++i) b.pointsMm.push_back({0.0, 10.0, 0.1 * i});
    t.edges = {a, b};
    t.corners = {{{0.0, 0.0, 0.0}, 2, 0}, {{20.0, 0.0, 0.0}, 2, 0}};
    return t;
}

IsoVertex point(double x, double y, double z, VertexType type) {
    IsoVertex v;
    v.positionMm = {x, y, z};
    v.type = type;
    return v;
}

}  // namespace

TEST(Score, PointsOnEveryEdgeEveryTwoMillimetresScorePerfectly) {
    std::vector<IsoVertex> f;
    for (int i = 1; i < 10; ++i) f.push_back(point(2.0 * i, 0.0, 0.0, VertexType::Edge));
    for (int i = 0; i <= 5; ++i) f.push_back(point(0.0, 10.0, 2.0 * i, VertexType::Edge));
    f.push_back(point(0.3, 0.2, 0.0, VertexType::Corner));
    f.push_back(point(19.0, 0.5, 0.0, VertexType::Corner));
    const FeatureScore s = scoreFeatures(handMade(), f);
    EXPECT_DOUBLE_EQ(s.edgePrecision, 1.0);
    EXPECT_DOUBLE_EQ(s.edgeRecall, 1.0);
    EXPECT_DOUBLE_EQ(s.cornerPrecision, 1.0);
    EXPECT_DOUBLE_EQ(s.cornerRecall, 1.0);
    EXPECT_EQ(s.edgePoints, 15);
    EXPECT_EQ(s.cornerPoints, 2);
    EXPECT_NEAR(s.trueEdgeLengthMm, 30.0, 1e-9);
    EXPECT_DOUBLE_EQ(s.recallBy.at("<100"), 1.0);
    EXPECT_DOUBLE_EQ(s.recallBy.at("100-150"), 1.0);
    EXPECT_DOUBLE_EQ(s.recallBy.at("convex"), 1.0);
    EXPECT_DOUBLE_EQ(s.recallBy.at("concave"), 1.0);
    EXPECT_EQ(s.recallBy.count(">=150"), 0u);
    EXPECT_DOUBLE_EQ(s.edgeDistance.max, 0.0);
}

TEST(Score, ToleranceEdgesAreSharp) {
    // 1.2 mm off the first edge, every millimetre: not precise (> 1.0 s), still recalling it
    // (each point covers the edge within sqrt(1.5^2 - 1.2^2) = 0.9 mm of its foot).
    std::vector<IsoVertex> f;
    for (int i = 0; i <= 20; ++i) f.push_back(point(i, 1.2, 0.0, VertexType::Edge));
    FeatureScore s = scoreFeatures(handMade(), f);
    EXPECT_DOUBLE_EQ(s.edgePrecision, 0.0);
    EXPECT_NEAR(s.recallBy.at("convex"), 1.0, 1e-9);
    // Every 2 mm they leave 0.2 mm of each 2 mm uncovered.
    std::vector<IsoVertex> sparse;
    for (int i = 0; i <= 10; ++i) sparse.push_back(point(2.0 * i, 1.2, 0.0, VertexType::Edge));
    EXPECT_NEAR(scoreFeatures(handMade(), sparse).recallBy.at("convex"), 0.9, 0.25 / 20.0);
    EXPECT_NEAR(s.edgeDistance.p50, 1.2, 1e-9);
    // 1.6 mm off: recalls nothing.
    for (IsoVertex& v : f) v.positionMm[1] = 1.6;
    s = scoreFeatures(handMade(), f);
    EXPECT_DOUBLE_EQ(s.recallBy.at("convex"), 0.0);
    EXPECT_DOUBLE_EQ(s.edgeRecall, 0.0);
}

TEST(Score, RecallIsTheCoveredShareOfTheLength) {
    // One point at x = 5 on the 20 mm edge covers x in [3.5, 6.5]: 3 mm of its 30 mm total.
    const FeatureScore s = scoreFeatures(handMade(), {point(5.0, 0.0, 0.0, VertexType::Edge)});
    EXPECT_NEAR(s.edgeRecall, 3.0 / 30.0, 0.25 / 30.0);  // sampled every s/4
    EXPECT_NEAR(s.recallBy.at("convex"), 3.0 / 20.0, 0.25 / 20.0);
    EXPECT_DOUBLE_EQ(s.recallBy.at("concave"), 0.0);
    EXPECT_DOUBLE_EQ(s.cornerRecall, 0.0);
    EXPECT_DOUBLE_EQ(s.cornerPrecision, 1.0);  // no corner point: nothing to be wrong
}

TEST(Score, CornerSharesCountPointsAndTrueCorners) {
    // One corner point near the first corner (1.9 mm), one 2.1 mm from the second, one far.
    const std::vector<IsoVertex> f = {point(1.9, 0.0, 0.0, VertexType::Corner),
                                      point(20.0, 2.1, 0.0, VertexType::Corner),
                                      point(10.0, 5.0, 5.0, VertexType::Corner)};
    const FeatureScore s = scoreFeatures(handMade(), f);
    EXPECT_NEAR(s.cornerPrecision, 1.0 / 3.0, 1e-12);
    EXPECT_NEAR(s.cornerRecall, 0.5, 1e-12);
    EXPECT_EQ(s.trueCorners, 2);
    EXPECT_NEAR(s.cornerDistance.p50, 2.1, 1e-9);
}

TEST(Score, SmoothVerticesAreIgnoredAndFilletPointsCounted) {
    PhantomTruth t = handMade();
    // A fillet of radius 3 about the axis (10, 20, 0)-(10, 20, 10).
    t.fillets.push_back({{10.0, 20.0, 0.0}, {10.0, 20.0, 10.0}, 3.0});
    const std::vector<IsoVertex> f = {
        point(13.0, 20.0, 5.0, VertexType::Edge),       // on the fillet's surface
        point(12.0, 22.0, 5.0, VertexType::Corner),     // where its rounded-off edge would be
        point(10.0, 20.0, 5.0, VertexType::Edge),       // on the axis: not at the fillet
        point(13.0, 20.0, 12.0, VertexType::Edge),      // beyond its end
        point(13.0, 20.0, 5.0, VertexType::Smooth)};    // smooth: not a feature
    const FeatureScore s = scoreFeatures(t, f);
    EXPECT_EQ(s.filletFeatures, 2);
    EXPECT_EQ(s.edgePoints, 3);
    EXPECT_EQ(s.cornerPoints, 1);
}

TEST(Score, JsonHasEveryShare) {
    const nlohmann::json j = scoreJson(scoreFeatures(handMade(), {point(5.0, 0.0, 0.0, VertexType::Edge)}));
    for (const char* key : {"edge_precision", "edge_recall", "corner_precision", "corner_recall",
                            "fillet_features", "recall_by", "edge_distance_voxels", "corner_distance_voxels",
                            "counts", "spacing_mm"})
        EXPECT_TRUE(j.contains(key)) << key;
    EXPECT_EQ(j["counts"]["edge_points"], 1);
    EXPECT_DOUBLE_EQ(j["spacing_mm"].get<double>(), 1.0);
}
