/// @file score.hpp
/// @brief Scores detected sharp features against a phantom's ground truth (phantom.hpp).
///
/// With s the smallest voxel spacing (tolerances are in units of s):
/// - edge precision: share of edge points (type 2) within 1.0 s of a true edge;
/// - edge recall: share of the true edges' length (sampled every s/4) with an edge or corner
///   point (type 2 or 3) within 1.5 s; also per dihedral bin (< 100, 100-150, >= 150 deg) and
///   for convex and concave edges;
/// - corner precision: share of corner points (type 3) within 2.0 s of a true corner; corner
///   recall: share of true corners with a corner point within 2.0 s;
/// - fillet features: edge and corner points at a fillet (from its surface out to the sharp
///   edge it rounds off, within 1.0 s) and more than 1.5 s from every true edge (a correct
///   method has none);
/// - distance percentiles of edge points to the nearest true edge and of corner points to the
///   nearest true corner, in units of s.
/// A score with nothing to measure (no edge points, no true corners) reports 1 for that
/// share and says so in its counts.
#pragma once

#include "sharpct/phantom.hpp"
#include "sharpct/vertex.hpp"

#include <nlohmann/json.hpp>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace sharpct {

struct ScoreTolerances {
    double edgePrecision = 1.0;  ///< units of s
    double edgeRecall = 1.5;
    double corner = 2.0;
    double fillet = 1.0;
};

struct Percentiles {
    double p50 = 0.0, p90 = 0.0, p99 = 0.0, max = 0.0;
};

struct FeatureScore {
    double spacingMm = 0.0;  ///< s
    Index edgePoints = 0, cornerPoints = 0, trueCorners = 0;
    double trueEdgeLengthMm = 0.0;
    double edgePrecision = 1.0, edgeRecall = 1.0, cornerPrecision = 1.0, cornerRecall = 1.0;
    /// Recall of the edges in each dihedral bin ("<100", "100-150", ">=150") and of
    /// "convex" and "concave" edges; bins without edges are absent.
    std::map<std::string, double> recallBy;
    Index filletFeatures = 0;
    Percentiles edgeDistance, cornerDistance;  ///< units of s
};

/// Score `features` (IsoVertex positionMm and type) against `truth`.
FeatureScore scoreFeatures(const PhantomTruth& truth, const std::vector<IsoVertex>& features,
                           const ScoreTolerances& tol = {});

nlohmann::json scoreJson(const FeatureScore& score);

}  // namespace sharpct
