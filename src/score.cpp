#include "sharpct/score.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_map>

namespace sharpct {

namespace {

using V3 = Eigen::Vector3d;

V3 v3(const Vec3d& p) { return {p[0], p[1], p[2]}; }

/// Items (points or segments) hashed into cubic cells by their bounding boxes, for "is
/// anything within r of p" queries with r at most the cell size.
class CellIndex {
public:
    explicit CellIndex(double cellMm) : mCell(cellMm) {}

    void add(const V3& lo, const V3& hi, std::size_t item) {
        const auto a = cell(lo), b = cell(hi);
        for (long z = a[2]; z <= b[2]; ++z)
            for (long y = a[1]; y <= b[1]; ++y)
                for (long x = a[0]; x <= b[0]; ++x) mCells[key(x, y, z)].push_back(item);
    }
    /// Calls f(item) for every item hashed within one cell of p's (each at most once per
    /// cell it was added to; callers take minima, so repeats do not matter).
    template <class F>
    void near(const V3& p, F&& f) const {
        const auto c = cell(p);
        for (long z = c[2] - 1; z <= c[2] + 1; ++z)
            for (long y = c[1] - 1; y <= c[1] + 1; ++y)
                for (long x = c[0] - 1; x <= c[0] + 1; ++x) {
                    const auto it = mCells.find(key(x, y, z));
                    if (it != mCells.end())
                        for (std::size_t item : it->second) f(item);
                }
    }

private:
    std::array<long, 3> cell(const V3& p) const {
        return {static_cast<long>(std::floor(p.x() / mCell)), static_cast<long>(std::floor(p.y() / mCell)),
                static_cast<long>(std::floor(p.z() / mCell))};
    }
    static std::uint64_t key(long x, long y, long z) {
        const auto u = [](long v) { return static_cast<std::uint64_t>(v + (1l << 20)) & 0x1FFFFFull; };
        return u(x) | (u(y) << 21) | (u(z) << 42);
    }
    double mCell;
    std::unordered_map<std::uint64_t, std::vector<std::size_t>> mCells;
};

double segmentDistance(const V3& p, const V3& a, const V3& b) {
    const V3 ab = b - a;
    const double len2 = ab.squaredNorm();
    const double t = len2 > 0.0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
    return (p - (a + t * ab)).norm();
}

Percentiles percentiles(std::vector<double> v) {
    Percentiles p;
    if (v.empty()) return p;
    std::sort(v.begin(), v.end());
    auto at = [&](double q) { return v[static_cast<std::size_t>(std::floor(q * static_cast<double>(v.size() - 1)))]; };
    p.p50 = at(0.5);
    p.p90 = at(0.9);
    p.p99 = at(0.99);
    p.max = v.back();
    return p;
}

/// Segments of the true edges, for distance queries out to `reach`.
struct EdgeSegments {
    std::vector<std::pair<V3, V3>> segments;
    CellIndex index;
    double reach;

    EdgeSegments(const PhantomTruth& truth, double reachMm) : index(reachMm), reach(reachMm) {
        for (const TruthEdge& e : truth.edges) {
            const std::size_t n = e.pointsMm.size();
            const std::size_t count = e.closed ? n : n - 1;
            for (std::size_t k = 0; k < count; ++k) {
                const V3 a = v3(e.pointsMm[k]), b = v3(e.pointsMm[(k + 1) % n]);
                index.add(a.cwiseMin(b), a.cwiseMax(b), segments.size());
                segments.emplace_back(a, b);
            }
        }
    }
    /// Distance to the nearest edge (+infinity without edges): by the index within `reach`,
    /// by every segment beyond it.
    double distance(const V3& p) const {
        double best = std::numeric_limits<double>::infinity();
        index.near(p, [&](std::size_t i) {
            best = std::min(best, segmentDistance(p, segments[i].first, segments[i].second));
        });
        if (best <= reach) return best;
        for (const auto& [a, b] : segments) best = std::min(best, segmentDistance(p, a, b));
        return best;
    }
};

std::string dihedralBin(double deg) { return deg < 100.0 ? "<100" : (deg < 150.0 ? "100-150" : ">=150"); }

/// Recall: the true edges' length, sampled every s/4, with a feature point within tol.
void scoreRecall(const PhantomTruth& truth, const std::vector<V3>& sharp, double s, double tolMm,
                 FeatureScore& score) {
    CellIndex points(tolMm);
    for (std::size_t i = 0; i < sharp.size(); ++i) points.add(sharp[i], sharp[i], i);
    auto covered = [&](const V3& p) {
        bool hit = false;
        points.near(p, [&](std::size_t i) { hit = hit || (sharp[i] - p).norm() <= tolMm; });
        return hit;
    };
    std::map<std::string, std::pair<double, double>> by;  // bin -> (covered, total) length
    double coveredLength = 0.0, total = 0.0;
    for (const TruthEdge& e : truth.edges) {
        const std::size_t n = e.pointsMm.size();
        const std::size_t count = e.closed ? n : n - 1;
        for (std::size_t k = 0; k < count; ++k) {
            const V3 a = v3(e.pointsMm[k]), b = v3(e.pointsMm[(k + 1) % n]);
            const double len = (b - a).norm();
            const int pieces = std::max(1, static_cast<int>(std::ceil(len / (0.25 * s))));
            for (int q = 0; q < pieces; ++q) {
                const double piece = len / pieces;
                const bool hit = covered(a + ((q + 0.5) / pieces) * (b - a));
                for (const std::string& key : {dihedralBin(e.dihedralDeg), std::string(e.convex ? "convex" : "concave")}) {
                    by[key].first += hit ? piece : 0.0;
                    by[key].second += piece;
                }
                coveredLength += hit ? piece : 0.0;
                total += piece;
            }
        }
    }
    score.trueEdgeLengthMm = total;
    score.edgeRecall = total > 0.0 ? coveredLength / total : 1.0;
    for (const auto& [key, v] : by) score.recallBy[key] = v.second > 0.0 ? v.first / v.second : 1.0;
}

/// Points at a fillet: between its end planes, from its surface (radius R about the axis)
/// out to the sharp edge it rounds off (R sqrt 2), within tol: where a method that takes the
/// fillet for an edge puts its points.
bool onFillet(const PhantomTruth& truth, const V3& p, double tolMm) {
    for (const TruthFillet& f : truth.fillets) {
        const V3 a = v3(f.axisFromMm), b = v3(f.axisToMm);
        const V3 axis = (b - a).normalized();
        const double t = (p - a).dot(axis);
        if (t < 0.0 || t > (b - a).norm()) continue;
        const double r = (p - a - t * axis).norm();
        if (r >= f.radiusMm - tolMm && r <= std::sqrt(2.0) * f.radiusMm + tolMm) return true;
    }
    return false;
}

}  // namespace

FeatureScore scoreFeatures(const PhantomTruth& truth, const std::vector<IsoVertex>& features,
                           const ScoreTolerances& tol) {
    FeatureScore score;
    const Vec3d& sp = truth.geometry.spacingMm;
    const double s = std::min({sp[0], sp[1], sp[2]});
    score.spacingMm = s;
    const double reach = s * std::max({tol.edgePrecision, tol.edgeRecall, tol.corner, 8.0});
    const EdgeSegments edges(truth, reach);

    std::vector<V3> sharp;
    std::vector<double> edgeDist, cornerDist;
    Index edgeHits = 0, cornerHits = 0;
    for (const IsoVertex& v : features) {
        if (v.type == VertexType::Smooth) continue;
        const V3 p = v3(v.positionMm);
        sharp.push_back(p);
        const double toEdge = edges.distance(p);
        if (toEdge > tol.edgeRecall * s && onFillet(truth, p, tol.fillet * s)) ++score.filletFeatures;
        if (v.type == VertexType::Edge) {
            ++score.edgePoints;
            edgeDist.push_back(toEdge / s);
            edgeHits += toEdge <= tol.edgePrecision * s;
        } else {
            ++score.cornerPoints;
            double best = std::numeric_limits<double>::infinity();
            for (const TruthCorner& c : truth.corners) best = std::min(best, (v3(c.positionMm) - p).norm());
            cornerDist.push_back(best / s);
            cornerHits += best <= tol.corner * s;
        }
    }
    if (score.edgePoints) score.edgePrecision = static_cast<double>(edgeHits) / static_cast<double>(score.edgePoints);
    if (score.cornerPoints) score.cornerPrecision = static_cast<double>(cornerHits) / static_cast<double>(score.cornerPoints);
    score.edgeDistance = percentiles(edgeDist);
    score.cornerDistance = percentiles(cornerDist);

    score.trueCorners = static_cast<Index>(truth.corners.size());
    Index found = 0;
    for (const TruthCorner& c : truth.corners) {
        bool hit = false;
        for (const IsoVertex& v : features)
            hit = hit || (v.type == VertexType::Corner && (v3(v.positionMm) - v3(c.positionMm)).norm() <= tol.corner * s);
        found += hit;
    }
    if (score.trueCorners) score.cornerRecall = static_cast<double>(found) / static_cast<double>(score.trueCorners);
    scoreRecall(truth, sharp, s, tol.edgeRecall * s, score);
    return score;
}

nlohmann::json scoreJson(const FeatureScore& s) {
    auto pct = [](const Percentiles& p) { return nlohmann::json{{"p50", p.p50}, {"p90", p.p90}, {"p99", p.p99}, {"max", p.max}}; };
    nlohmann::json j;
    j["edge_precision"] = s.edgePrecision;
    j["edge_recall"] = s.edgeRecall;
    j["corner_precision"] = s.cornerPrecision;
    j["corner_recall"] = s.cornerRecall;
    j["fillet_features"] = s.filletFeatures;
    j["recall_by"] = s.recallBy;
    j["edge_distance_voxels"] = pct(s.edgeDistance);
    j["corner_distance_voxels"] = pct(s.cornerDistance);
    j["counts"] = {{"edge_points", s.edgePoints},
                   {"corner_points", s.cornerPoints},
                   {"true_corners", s.trueCorners},
                   {"true_edge_length_mm", s.trueEdgeLengthMm}};
    j["spacing_mm"] = s.spacingMm;
    return j;
}

}  // namespace sharpct
