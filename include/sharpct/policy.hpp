/// @file policy.hpp
/// @brief The choices a run makes from its volume when the caller leaves them open (the
///        isovalue, the smoothing, the z resampling) and the check of every parameter: the
///        rules that `sharpct run` and findFeatures (sharpct.hpp) apply, in one sequence that
///        both call (src/policy.cpp).
#pragma once

#include "sharpct/grid.hpp"
#include "sharpct/io/gradients_h5.hpp"
#include "sharpct/pipeline.hpp"
#include "sharpct/stats.hpp"

#include <optional>
#include <string>

namespace sharpct {

/// Isovalue for a volume: the option if given, else the header's hint, else ISO-50 (the
/// midpoint of the two main histogram peaks). Throws ValueError if it is outside the data
/// range (min, max], where no grid edge could be bipolar.
IsovalueChoice chooseIsovalue(const std::string& source, std::optional<double> hint,
                              std::optional<double> option, double minValue, double maxValue,
                              double iso50);

/// Profile curvature (stats.hpp, SampledPlanes) at or above which a run smooths by default: the
/// field is not linear across its isosurface (a blurred step, noise). Below it (a distance
/// field, linear between its creases) central differences are exact and smoothing would only
/// round its creases off.
constexpr double kSmoothingProfileCurvature = 0.1;
/// The default smoothing where z is resampled (Parameters::resampleZ), in voxels of the
/// resampled grid: its interpolated and z-sharpened samples want more than a grid as read
/// (docs/ct-accuracy.md, step 14).
constexpr double kSmoothingResampledVoxels = 0.8;
/// The default smoothing of a run where the sample planes' profile curvature reaches
/// kSmoothingProfileCurvature (or they cross no isosurface): Parameters' 0.6 voxel on the grid
/// as read, kSmoothingResampledVoxels where z is resampled by `resampleZFactor` > 1; else none.
Vec3d chooseSmoothing(const SampledPlanes& sample, double resampleZFactor = 1.0);

/// The default z resampling of a run (Parameters::resampleZ): io::isotropicZFactor where the
/// sample planes' profile curvature reaches kSmoothingProfileCurvature (a blurred scan:
/// interpolated planes put its coarse slices on the pixels' spacing), else 1 (a distance
/// field's central differences are exact on its own grid; interpolation would only round its
/// creases).
double chooseResampleZ(const GridGeometry& geometry, const SampledPlanes& sample);

/// The z sharpening's amount where it is chosen from the data (kSharpenZFromData): the
/// unsharp mask of `sigmaSlices` that undoes, to first order, the blur the slices carry beyond
/// the pixels', b^2 = sigma_z^2 - sigma_xy^2 as the sample planes measured it
/// (SampledPlanes::blurSigmaZ): (b / (h_z sigmaSlices))^2 on the grid as read, at most
/// kSharpenZMaxAmount, 0 where the slices are no blurrier; kSharpenZUnmeasured where the
/// blur was not measured (docs/ct-accuracy.md, step 15).
constexpr double kSharpenZMaxAmount = 2.0;
constexpr double kSharpenZUnmeasured = 0.6;
double chooseSharpenZAmount(const SampledPlanes& sample, const GridGeometry& geometry, double sigmaSlices);

/// gradients.h5's storage by default: deflate at level 1 on a scan (on a noisy scan as fast as
/// none: the writer's literal-only blocks), none where the sample planes show a field linear
/// across its isovalue (a distance field, whose byte planes want LZ77: 5x smaller for 1.7x the
/// run's time) or there are none (bench/README.md).
io::GradientCompression chooseGradientCompression(const std::optional<SampledPlanes>& sample);

/// Check parameter ranges before any work; throws ValueError naming the parameter (by its
/// command-line option).
void validateParameters(const Parameters& params);

}  // namespace sharpct
