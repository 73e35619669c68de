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

/// Optional per-row flags (over x [0,1), the grid's y and z; z-rings allowed) that let the
/// feature stage skip rows: neither changes a result.
struct RowHints {
    /// candidateRowsInto (select.hpp): rows holding a reliable near-isosurface vertex.
    const BoxArray<std::uint8_t>* candidates = nullptr;
    /// band.hpp RowFlag bits: a row of cubes whose four vertex rows lack kRowHasNear has no
    /// active cube.
    const BoxArray<std::uint8_t>* rowFlags = nullptr;
};

/// Isosurface vertices of the active cubes in `cubeBox`, in cube memory order (z, y, x).
/// `gradients` (normals and flags; physical gradients are recomputed from the scalars) and
/// `reliable` must cover the cubes' selection regions: vertices from cubeBox.lo - regionRadius
/// to cubeBox.hi + regionRadius (inclusive), clipped to the grid; `scalars` one voxel more.
template <class T>
std::vector<IsoVertex> computeIsoVertices(const BoxView<T>& scalars,
                                          const GradientField& gradients,
                                          const BoxArray<std::uint8_t>& reliable,
                                          const GridGeometry& geom, const Box& cubeBox,
                                          double isovalue, const FeatureParams& params,
                                          FeatureCounts& counts,
                                          const RowHints& hints = {});

/// Type-dispatching entry for an in-memory volume.
class Volume;
std::vector<IsoVertex> computeIsoVertices(const Volume& volume, const GradientField& gradients,
                                          const BoxArray<std::uint8_t>& reliable,
                                          const Box& cubeBox, double isovalue,
                                          const FeatureParams& params, FeatureCounts& counts,
                                          const RowHints& hints = {});

}  // namespace sharpct
