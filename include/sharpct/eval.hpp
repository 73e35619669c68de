/// @file eval.hpp
/// @brief The paper's quantitative metrics (Section 7.2) against exact gradients:
///        Table 2 (maximum angle between marked and exact gradients) and Table 3 (maximum L1
///        grid distance to the nearest marked vertex), over the vertices of the cubes that meet
///        the isosurface.
#pragma once

#include "sharpct/brick.hpp"
#include "sharpct/gradient.hpp"
#include "sharpct/reliable.hpp"
#include "sharpct/volume.hpp"

#include <string>
#include <vector>

namespace sharpct {

/// Metrics of one way of marking gradients (central differences, Algorithm 1, ...).
struct MethodMetrics {
    std::string name;
    Index marked = 0;           ///< marked vertices among the evaluated ones
    double markedFraction = 0;  ///< marked / evaluated
    Index compared = 0;         ///< marked vertices with a non-zero exact gradient
    double maxAngleDeg = 0;     ///< Table 2
    double p50AngleDeg = 0, p90AngleDeg = 0, p99AngleDeg = 0;
    Index maxL1Distance = -1;   ///< Table 3 (-1: nothing marked anywhere)
};

struct EvalReport {
    Index evaluatedVertices = 0;  ///< vertices of active cubes
    std::vector<MethodMetrics> methods;
};

/// Vertices of active cubes (cubes with a bipolar edge) as a 0/1 array over the grid.
BoxArray<std::uint8_t> activeCubeVertices(const GradientField& gradients, const GridGeometry& geom);

/// Metrics of `marks` (1 = this method trusts the gradient at the vertex) on the evaluated
/// vertices, comparing `gradients`' directions with `exact` (components-3 volume, zero where
/// the exact gradient is discontinuous; such vertices are left out of the angle statistics).
MethodMetrics evaluateMarks(const std::string& name, const GradientField& gradients,
                            const BoxArray<std::uint8_t>& marks, const Volume& exact,
                            const BoxArray<std::uint8_t>& evaluated, bool withDistance);

/// All of Table 2's columns, recomputed from `scalar`: central differences, Algorithm 1,
/// Algorithm 2, FINDRELIABLE and RELIGRAD.
EvalReport evaluateAll(const Volume& scalar, const Volume& exact, double isovalue,
                       double minGradient, const ReliableParams& params);

}  // namespace sharpct
