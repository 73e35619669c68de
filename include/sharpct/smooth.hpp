/// @file smooth.hpp
/// @brief Gaussian pre-smoothing of the scalars, in grid units per axis: the gradient
///        estimator for CT (a derivative of Gaussian, beyond the paper).
///
/// Central differences of a blurred step are direction-exact only for linear fields: on a
/// tilted face blurred by a PSF of about a voxel their direction error changes by several
/// degrees from vertex to vertex, and noise adds more. Smoothing by a Gaussian of sigma s
/// (voxels) makes the total blur sqrt(psf^2 + s^2): the direction error of the central
/// difference falls as the square of that blur, and the noise as s^(3/2). The smoothed field
/// is float; every later stage (classification, gradients, plane offsets) reads it.
///
/// The filter is separable: x, then y within a plane (smoothPlaneXYInto), then z over planes
/// (smoothPlanesZInto), each a sum of taps in a fixed order with the grid's edge samples
/// repeated, so a sample depends only on its global index and the input: the streaming
/// engine's planes are the in-memory volume's bit for bit. Cost: 2r+1 multiply-adds per axis
/// and sample (r = ceil(3 s)).
#pragma once

#include "sharpct/brick.hpp"
#include "sharpct/grid.hpp"
#include "sharpct/volume.hpp"

#include <array>
#include <vector>

namespace sharpct {

/// Normalised Gaussian taps per axis; an axis with sigma 0 is left as it is.
class SmoothKernel {
public:
    SmoothKernel() = default;
    /// sigma in voxels per axis, each 0 (off) or in [0.25, 4]; radius ceil(3 sigma).
    explicit SmoothKernel(const Vec3d& sigmaVoxels);

    bool active() const { return mRadius[0] + mRadius[1] + mRadius[2] > 0; }
    int radius(int d) const { return mRadius[static_cast<std::size_t>(d)]; }
    const std::vector<float>& taps(int d) const { return mTaps[static_cast<std::size_t>(d)]; }
    const Vec3d& sigmaVoxels() const { return mSigma; }

private:
    Vec3d mSigma{0.0, 0.0, 0.0};
    std::array<int, 3> mRadius{0, 0, 0};
    std::array<std::vector<float>, 3> mTaps;
};

/// The x and y passes of plane z: reads plane z of `in` (whole plane), writes plane z of
/// `out` (float, may be a ring). `scratch` is reused between calls.
template <class T>
void smoothPlaneXYInto(const BoxView<T>& in, const GridGeometry& geom, Index z,
                       const SmoothKernel& kernel, BoxArray<float>& out,
                       std::vector<float>& scratch);

/// The z pass of rows [y0, y1) of planes [z0, z1): reads planes z0 - r .. z1 - 1 + r of `xy`
/// (clamped to the grid), writes those planes of `out`.
void smoothPlanesZInto(const BoxView<float>& xy, const GridGeometry& geom, Index z0, Index z1,
                       Index y0, Index y1, const SmoothKernel& kernel, BoxArray<float>& out);

/// The whole volume smoothed (in parallel over planes), as float with the same geometry and
/// metadata.
Volume smoothVolume(const Volume& volume, const SmoothKernel& kernel);

}  // namespace sharpct
