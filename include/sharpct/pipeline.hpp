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

/// Parameters::sharpenZAmount: chosen by the run from the data.
constexpr double kSharpenZFromData = -1.0;

/// Every parameter of a run. Default-constructed: the method for CT (what measured best on
/// the phantoms of phantom.hpp, see ARCHITECTURE.md and docs/ct-accuracy.md); paper(): the
/// paper's exact algorithm with its Section 7 values.
struct Parameters {
    /// The CT method: slices coarser than the pixels resampled along z, sharpened along z
    /// first (unsharp mask of 0.8 slices, its amount from the slices' measured blur,
    /// chooseSharpenZAmount); Gaussian pre-smoothing of 0.6 voxel (0.8 on a resampled grid,
    /// chooseSmoothing); reliability by a curvature bound (radius 10 voxels, 2 degrees for
    /// noise, two steps) without EXTENDRELIABLE; planes weighted by distance (1.5 voxels
    /// beyond the nearest); edges with a 15-degree gap in their normals, wider than either
    /// side's spread, whose normals do not turn steadily with position (turn ratio 1.25);
    /// cube scale 3, far limit 2; sharp points kept 0.75 voxel apart. The rest is the
    /// paper's (region radius 4, eigen threshold 0.1, first-order planes, G' through every
    /// unreliable vertex).
    Parameters();
    /// The paper's algorithm, exactly: central differences, FINDRELIABLE and two EXTEND
    /// passes with alpha1 5, alpha2 20, tangent angle 20, region radius 4, cube scale 1.5,
    /// eigen threshold 0.1, far limit 1, the 27-cube sparsification.
    static Parameters paper();

    double isovalue = 0.0;     ///< sigma (resolved by the caller; see chooseIsovalue)
    double minGradient = 0.0;  ///< gradients below this magnitude are undefined
    Vec3d smoothSigmaVoxels{0.0, 0.0, 0.0};  ///< Gaussian pre-smoothing (smooth.hpp); 0: off
    /// Where z is coarser than x and y and the field is not linear across its isovalue (a
    /// scan, chooseResampleZ), read the volume resampled along z to their spacing
    /// (io/resample_z.hpp) and work on that grid. Applied where the volume is opened (runJob, findFeatures);
    /// runInCore and runStreaming work on the grid they are given.
    bool resampleZ = false;
    /// With the z resampling, sharpen the slices along z first: an unsharp mask of this
    /// sigma (slices) and amount (io/resample_z.hpp's ZSharpen; amount 0: off;
    /// kSharpenZFromData: the amount that the slices' measured blur wants, policy.hpp's
    /// chooseSharpenZAmount).
    double sharpenZSigma = 0.0, sharpenZAmount = 0.0;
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
    std::vector<IsoVertex> vertices;     ///< one per active cube, cube order (each followed by its
                                         ///< mesh-only records, FeatureParams::meshComponents)
    std::vector<IsoVertex> features;     ///< sparse edge/corner set, cube order
    FeatureCounts counts;
    NearIsosurfaceCounts nearIsosurface;
    std::map<std::string, double> stageSeconds;  ///< gradient, reliability, extend, feature, sparsify
};

/// Near-isosurface counts over `box` of (ring) arrays covering it.
NearIsosurfaceCounts countNearIsosurface(const BoxArray<std::uint8_t>& flags,
                                         const BoxArray<std::uint8_t>& findReliable,
                                         const BoxArray<std::uint8_t>& reliable, const Box& box);

/// Largest `Parameters::threads` accepted.
inline constexpr int kMaxThreads = 4096;

/// The worker threads a run uses for `requested` (0: all): at most the hardware threads TBB
/// runs here, since more would only wait (results never depend on the count).
int workerThreads(int requested);

/// Run the method on `volume` (a scalar volume of any sample type).
RunResult runInCore(const Volume& volume, const Parameters& params);

/// How the isovalue of a run was chosen.
struct IsovalueChoice {
    double value = 0.0;
    std::string source;  ///< "option", "header" or "iso50"
};

}  // namespace sharpct
