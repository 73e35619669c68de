/// @file io/plane_window.hpp
/// @brief A VolumeReader over planes [z0, z1) (or any box) of another: the volume a shard
///        (or a column) works on.
#pragma once

#include "sharpct/io/reader.hpp"

#include <memory>

namespace sharpct::io {

/// A reader of planes [z0, z1) of `source` (0 <= z0 < z1 <= nz, at least 2 planes) as a
/// volume of z1 - z0 planes: box z of the window is box z + z0 of the source. Its geometry
/// keeps the source's spacing, origin and directions and sets indexBase.z += z0, so the
/// feature stage reports the source's cube indices and positions with the same bits as a
/// run over the whole source (grid.hpp).
std::unique_ptr<VolumeReader> planeWindow(std::unique_ptr<VolumeReader> source, Index z0, Index z1);

/// The same for any box of the source's vertices (at least 2 along each axis): a column of
/// the grid (stream.hpp's runStreamingColumns) as a volume of its own.
std::unique_ptr<VolumeReader> boxWindow(std::unique_ptr<VolumeReader> source, const Box& box);

}  // namespace sharpct::io
