/// @file pipeline.hpp
/// @brief The whole method on one in-memory volume: central differences -> FINDRELIABLE ->
///        EXTENDRELIABLE -> selection + isosurface vertex per active cube -> sparsification.
///
/// This in-core path is the reference: every stage runs as a kernel over a brick view, here
/// one brick per z-slab of a volume held in memory, so streamed results can equal it bit for
/// bit. Slabs run in parallel (oneTBB); results never depend on the thread count.
#pragma once

#include "sharpct/band.hpp"
#include "sharpct/features.hpp"
#include "sharpct/gradient.hpp"
#include "sharpct/reliable.hpp"
#include "sharpct/sparsify.hpp"
#include "sharpct/volume.hpp"

#include <map>
#include <string>
#include <vector>

namespace sharpct {

/// Every parameter of a run, with the paper's defaults.
struct Parameters {
    double isovalue = 0.0;     ///< sigma (resolved by the caller; see chooseIsovalue)
    double minGradient = 0.0;  ///< gradients below this magnitude are undefined
    Vec3d smoothSigmaVoxels{0.0, 0.0, 0.0};  ///< Gaussian pre-smoothing (smooth.hpp); 0: off
    ReliableParams reliable;
    FeatureParams features;
    SparsifyParams sparsify;
    int threads = 0;           ///< 0: all hardware threads
    /// Skip the vertices that cannot influence an active cube (band.hpp): the same vertices
    /// and features; marks are 0 (normals undefined) outside the band's spans. Off when every
    /// vertex's marks are wanted (gradients.h5).
    bool bandLimited = true;
};

/// Counts over the vertices at the isosurface (bipolar-edge endpoints): the same whether or
/// not the work is band-limited.
struct NearIsosurfaceCounts {
    Index vertices = 0;          ///< endpoints of bipolar edges
    Index gradientsDefined = 0;  ///< of those, with a gradient
    Index findReliable = 0;      ///< marked by FINDRELIABLE
    Index reliable = 0;          ///< marked after EXTENDRELIABLE
};

struct RunResult {
    GradientField gradients;             ///< whole grid
    BoxArray<std::uint8_t> findReliable; ///< marks after FINDRELIABLE
    BoxArray<std::uint8_t> reliable;     ///< marks after RELIGRAD (EXTENDRELIABLE)
    std::vector<IsoVertex> vertices;     ///< one per active cube, cube order
    std::vector<IsoVertex> features;     ///< sparse edge/corner set, cube order
    FeatureCounts counts;
    NearIsosurfaceCounts nearIsosurface;
    std::map<std::string, double> stageSeconds;  ///< gradient, reliability, extend, feature, sparsify
};

/// Near-isosurface counts over `box` of (ring) arrays covering it.
NearIsosurfaceCounts countNearIsosurface(const BoxArray<std::uint8_t>& flags,
                                         const BoxArray<std::uint8_t>& findReliable,
                                         const BoxArray<std::uint8_t>& reliable, const Box& box);

/// Run the method on `volume` (a scalar volume of any sample type).
RunResult runInCore(const Volume& volume, const Parameters& params);

/// How the isovalue of a run was chosen.
struct IsovalueChoice {
    double value = 0.0;
    std::string source;  ///< "option", "header" or "iso50"
};

}  // namespace sharpct
