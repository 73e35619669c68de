#include "sharpct/eval.hpp"

#include <algorithm>
#include <cmath>

namespace sharpct {

BoxArray<std::uint8_t> activeCubeVertices(const GradientField& gradients,
                                          const GridGeometry& geom) {
    BoxArray<std::uint8_t> out(geom.vertexBox(), 0);
    forEach(geom.cubeBox(), [&](const Index3& c) {
        int below = 0;
        for (int b = 0; b < 8; ++b)
            below += (gradients.flags({c.x + (b & 1), c.y + ((b >> 1) & 1), c.z + (b >> 2)}) &
                      kBelowIsovalue)
                         ? 1
                         : 0;
        if (below == 0 || below == 8) return;
        for (int b = 0; b < 8; ++b) out({c.x + (b & 1), c.y + ((b >> 1) & 1), c.z + (b >> 2)}) = 1;
    });
    return out;
}

namespace {

/// L1 (6-connected) grid distance from every vertex to the nearest marked one: multi-source
/// breadth-first search, exact for the L1 metric on a box grid.
std::vector<Index> l1DistanceToMarked(const BoxArray<std::uint8_t>& marks, const GridGeometry& geom) {
    std::vector<Index> dist(marks.size(), -1);
    std::vector<Index3> queue;
    forEach(geom.vertexBox(), [&](const Index3& p) {
        if (marks(p)) {
            dist[marks.offset(p)] = 0;
            queue.push_back(p);
        }
    });
    for (std::size_t head = 0; head < queue.size(); ++head) {
        const Index3 u = queue[head];
        const Index du = dist[marks.offset(u)];
        for (int d = 0; d < 3; ++d)
            for (int step : {-1, 1}) {
                Index3 w = u;
                w[d] += step;
                if (w[d] < 0 || w[d] >= geom.dims[d]) continue;
                Index& dw = dist[marks.offset(w)];
                if (dw >= 0) continue;
                dw = du + 1;
                queue.push_back(w);
            }
    }
    return dist;
}

double percentile(std::vector<double> v, double q) {
    if (v.empty()) return 0.0;
    const std::size_t k = std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size() - 1) + 0.5));
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
    return v[k];
}

}  // namespace

MethodMetrics evaluateMarks(const std::string& name, const GradientField& gradients,
                            const BoxArray<std::uint8_t>& marks, const Volume& exact,
                            const BoxArray<std::uint8_t>& evaluated, bool withDistance) {
    const GridGeometry& geom = exact.geometry();
    if (exact.components() != 3 || exact.dims() != gradients.box().size())
        throw ValueError(exact.sourcePath + ": exact gradients must be 3 x the scalar volume's dims");
    MethodMetrics m;
    m.name = name;
    std::vector<double> angles;
    Index evaluatedCount = 0;
    forEach(geom.vertexBox(), [&](const Index3& p) {
        if (!evaluated(p)) return;
        ++evaluatedCount;
        if (!marks(p)) return;
        ++m.marked;
        const Vec3d e{exact.valueAt(p, 0), exact.valueAt(p, 1), exact.valueAt(p, 2)};
        if (dot(e, e) == 0.0 || !gradients.defined(p)) return;
        angles.push_back(angleDeg(toVec3d(gradients.normal(p)), e));
    });
    m.markedFraction = evaluatedCount ? double(m.marked) / double(evaluatedCount) : 0.0;
    m.compared = static_cast<Index>(angles.size());
    if (!angles.empty()) m.maxAngleDeg = *std::max_element(angles.begin(), angles.end());
    m.p50AngleDeg = percentile(angles, 0.5);
    m.p90AngleDeg = percentile(angles, 0.9);
    m.p99AngleDeg = percentile(angles, 0.99);
    if (withDistance) {
        const std::vector<Index> dist = l1DistanceToMarked(marks, geom);
        forEach(geom.vertexBox(), [&](const Index3& p) {
            if (evaluated(p)) m.maxL1Distance = std::max(m.maxL1Distance, dist[marks.offset(p)]);
        });
    }
    return m;
}

EvalReport evaluateAll(const Volume& scalar, const Volume& exact, double isovalue,
                       double minGradient, const ReliableParams& params) {
    const GridGeometry& geom = scalar.geometry();
    const Box all = geom.vertexBox();
    const GradientField g = computeGradients(scalar, all, isovalue, minGradient);
    const BoxArray<std::uint8_t> evaluated = activeCubeVertices(g, geom);
    EvalReport r;
    r.evaluatedVertices = static_cast<Index>(std::count(evaluated.data(), evaluated.data() + evaluated.size(), 1));

    BoxArray<std::uint8_t> defined(all, 0);
    forEach(all, [&](const Index3& p) { defined(p) = g.defined(p) ? 1 : 0; });
    r.methods.push_back(evaluateMarks("central_difference", g, defined, exact, evaluated, false));
    r.methods.push_back(evaluateMarks(
        "algorithm1", g, findReliable(g, geom, all, params, ReliabilityTest::Algorithm1), exact,
        evaluated, true));
    r.methods.push_back(evaluateMarks(
        "algorithm2", g, findReliable(g, geom, all, params, ReliabilityTest::Algorithm2), exact,
        evaluated, true));
    const ReligradResult rg = religrad(g, geom, params);
    r.methods.push_back(evaluateMarks("findreliable", g, rg.findReliable, exact, evaluated, true));
    r.methods.push_back(evaluateMarks("religrad", g, rg.reliable, exact, evaluated, true));
    return r;
}

}  // namespace sharpct
