/// @file io/resample_z.hpp
/// @brief A VolumeReader that resamples another along z onto denser planes (cubic
///        convolution), so that a scan whose slices are coarser than its pixels is processed
///        on a grid as fine along z as along x and y.
#pragma once

#include "sharpct/io/reader.hpp"

#include <memory>

namespace sharpct::io {

/// An unsharp mask along z applied to the source planes before they are interpolated:
/// s + amount (s - G_sigma * s), sigma in source planes (edge planes repeated). It undoes
/// part of the wider blur that coarse slices carry along z. Off while amount is 0.
struct ZSharpen {
    double sigma = 0.0, amount = 0.0;
    bool active() const { return amount > 0.0 && sigma > 0.0; }
};

/// The factor that makes z as fine as the finer of x and y: h_z / min(h_x, h_y) where that
/// exceeds 1.05, else 1 (nothing to resample).
double isotropicZFactor(const GridGeometry& geometry);

/// The header of a volume resampled along z by `factor` (> 1), as resampleZ's reader gives it.
VolumeInfo resampledZInfo(const VolumeInfo& source, double factor);

/// A reader of `source` on planes `factor` (> 1) times as dense along z: plane k lies at
/// source plane k / factor, the last at or before the source's last, spacing h_z / factor,
/// the same origin, x and y. Samples are float32, Keys' cubic convolution (a = -1/2) of the
/// four nearest source planes (edge planes repeated); a plane on a source plane is a copy.
/// Each sample depends on its position only, so every box decomposition reads the same
/// values. Reads the source's planes in z order (a forward-only reader steps back at most
/// two planes between calls, two more than the sharpening's radius with it).
/// With `sharpen` active the source planes are sharpened along z first (their radius more
/// planes are read around each box).
std::unique_ptr<VolumeReader> resampleZ(std::unique_ptr<VolumeReader> source, double factor,
                                        const ZSharpen& sharpen = {});

}  // namespace sharpct::io
