/// @file features.hpp
/// @brief The feature stage: for every active cube of a box, select gradients (Section 4) and
///        place its isosurface vertex (Section 5, Appendix B), classified smooth/edge/corner.
///
/// Fallbacks (both counted): a cube with no selected gradient, or whose solution lies more than
/// `farLimitCubes` cube widths outside the cube (L-infinity, grid units), gets its vertex at q,
/// the centroid of its bipolar-edge intersections, typed smooth.
#pragma once

#include "sharpct/brick.hpp"
#include "sharpct/gradient.hpp"
#include "sharpct/select.hpp"
#include "sharpct/vertex.hpp"

#include <cstdint>
#include <vector>

namespace sharpct {

struct FeatureParams {
    SelectParams select;
    double eigenThreshold = 0.1;  ///< epsilon: singular values <= eps * sigma_1 are dropped
    double farLimitCubes = 1.0;   ///< solutions farther than this outside the cube fall back
    /// false (a run that writes no vertices.ply): smooth vertices are counted but not kept, and
    /// not placed where solveVertexUnlessSmooth settles them without the eigensolve. Edge and
    /// corner vertices, and every count, are the same either way.
    bool smoothVertices = true;
    /// false (a run that writes the mesh but no vertices.ply): a smooth vertex whose solve the
    /// bounds settle (as with smoothVertices false) is not solved; its positionMm is its mesh
    /// position (placeForMesh, which needs no solve for a smooth vertex). The mesh and every
    /// count are the same either way.
    bool solveSmoothVertices = true;
    /// true (a run that writes the mesh), with smoothVertices: a cube whose surface has several
    /// components (mesh.hpp detail::surfaceComponents) is followed by a mesh-only record per
    /// component after its first (IsoVertex::meshComponent), and its records say which of its
    /// edges each holds. Every other output, and every count, is the same either way.
    bool meshComponents = false;
    /// Beyond the paper: each plane passes through the isosurface crossings of its vertex's
    /// bipolar edges (linear interpolation) instead of the vertex's first-order extrapolation
    /// g.(x - p) + s = sigma, which is off by a fraction of a voxel on a blurred step.
    bool crossingAnchors = false;
    /// Beyond the paper: > 0 weights each plane by exp(-d^2 / (2 rho^2)), d its vertex's
    /// distance from the cube centre in units of the smallest spacing, rho this radius; local
    /// planes then decide curved surfaces, whose far tangent planes meet off the surface.
    double planeWeightRadiusVoxels = 0.0;
    /// Beyond the paper: > 0 keeps an edge only if its planes' normals, as angles about the
    /// edge direction, leave a gap of at least this many degrees: the two faces of an edge
    /// (their unreliable blend between them) rather than one curved surface's continuum.
    double edgeGapDeg = 0.0;
    /// The gap must also be this many times the angular spread of the normals on either side:
    /// two flat faces leave a gap wide against their own spread; a curved surface whose
    /// unreliable band (curvature near the bound) splits its normals leaves one no wider than
    /// the arc on each side.
    double edgeGapSpreadFactor = 1.0;
    /// > 0: nor may the normals on the two sides of the gap turn steadily with their position
    /// across the edge, as one cylinder's do (the residual of one line, angle against
    /// position, under this many times that of the two sides' constant angles).
    double edgeTurnRatio = 0.0;
    /// Beyond the paper: > eigenThreshold, the bound the third singular value must pass for a
    /// corner (a vertex below it is an edge). 0: eigenThreshold, as in the paper.
    double cornerThreshold = 0.0;
};

struct FeatureCounts {
    Index activeCubes = 0;
    Index smooth = 0, edge = 0, corner = 0;
    Index fallbackNoGradient = 0, fallbackFar = 0;

    FeatureCounts& operator+=(const FeatureCounts& o) {
        activeCubes += o.activeCubes;
        smooth += o.smooth;
        edge += o.edge;
        corner += o.corner;
        fallbackNoGradient += o.fallbackNoGradient;
        fallbackFar += o.fallbackFar;
        return *this;
    }
};

/// Isosurface vertices of the active cubes in `cubeBox`, in cube memory order (z, y, x).
/// `marks` (markBitsInto's bits: the final reliable marks, and classify's near and below
/// flags) must cover the cubes' selection regions: vertices from cubeBox.lo - regionRadius to
/// cubeBox.hi + regionRadius (inclusive), clipped to the grid; `scalars` one voxel more (the
/// physical gradients are recomputed from them). With `rowFlags` (band.hpp RowFlag bits), a row of
/// cubes whose four vertex rows lack kRowHasNear is skipped: it has no active cube. The vertices
/// are appended to `out` (a caller that keeps it keeps its memory).
template <class T>
void appendIsoVertices(const BoxView<T>& scalars, const MarkBits& marks, const GridGeometry& geom,
                       const Box& cubeBox, double isovalue, const FeatureParams& params,
                       FeatureCounts& counts, std::vector<IsoVertex>& out,
                       const BoxArray<std::uint8_t>* rowFlags = nullptr);

/// As appendIsoVertices, into a new vector.
template <class T>
std::vector<IsoVertex> computeIsoVertices(const BoxView<T>& scalars, const MarkBits& marks,
                                          const GridGeometry& geom, const Box& cubeBox,
                                          double isovalue, const FeatureParams& params,
                                          FeatureCounts& counts,
                                          const BoxArray<std::uint8_t>* rowFlags = nullptr) {
    std::vector<IsoVertex> out;
    appendIsoVertices(scalars, marks, geom, cubeBox, isovalue, params, counts, out, rowFlags);
    return out;
}

/// Type-dispatching entry for an in-memory volume.
class Volume;
std::vector<IsoVertex> computeIsoVertices(const Volume& volume, const MarkBits& marks,
                                          const Box& cubeBox, double isovalue,
                                          const FeatureParams& params, FeatureCounts& counts);

/// As above from byte marks covering the whole grid (builds the bits; tests and tools).
std::vector<IsoVertex> computeIsoVertices(const Volume& volume, const GradientField& gradients,
                                          const BoxArray<std::uint8_t>& reliable,
                                          const Box& cubeBox, double isovalue,
                                          const FeatureParams& params, FeatureCounts& counts);

}  // namespace sharpct
