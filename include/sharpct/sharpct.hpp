/// @file sharpct.hpp
/// @brief The entry point of the library: the sharp edges and corners of an isosurface of a
///        volume in memory, in one call, with the run policy of `sharpct run`.
///
/// @code
///     #include <sharpct/sharpct.hpp>
///     const sharpct::VolumeView view = sharpct::viewOf(samples, {nx, ny, nz}, {0.1, 0.1, 0.2});
///     const sharpct::Features f = sharpct::findFeatures(view);
///     for (const sharpct::IsoVertex& v : f.features) use(v.positionMm, v.type, v.direction);
/// @endcode
///
/// findFeatures decides what `sharpct run` decides for a file, in the same one place (the
/// rules of policy.hpp, in one sequence both call): the isovalue (the option, else ISO-50; one statistics pass over the samples),
/// the minimum gradient (from the value range of fixed sample planes), the smoothing and the z
/// resampling (off where the field is linear across its isosurface), and it validates every
/// parameter before any work. It then runs the streaming engine (stream.hpp) over the view,
/// which reads the samples in place a chunk of planes at a time: memory stays bounded by
/// Options::memoryLimitBytes whatever the volume's size, and the features are byte for byte
/// those of `sharpct run` on the same samples, for any thread count.
#pragma once

#include "sharpct/error.hpp"
#include "sharpct/grid.hpp"
#include "sharpct/interrupt.hpp"
#include "sharpct/io/reader.hpp"
#include "sharpct/pipeline.hpp"
#include "sharpct/vertex.hpp"
#include "sharpct/volume.hpp"

#include <cstdint>
#include <functional>
#include <memory>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace sharpct {

/// A non-owning view of a scalar volume in memory, in any of the eight sample types. Sample
/// (i, j, k) is at data + i * strides.x + j * strides.y + k * strides.z bytes and at world
/// position origin + (i sx, j sy, k sz) mm. The samples must stay valid and unchanged for the
/// duration of findFeatures; they are only read.
struct VolumeView {
    const void* data = nullptr;
    ScalarType type = ScalarType::Float32;
    Index3 dims;                   ///< samples along x, y, z (at least 2 each)
    /// Bytes from a sample to the next along x, y, z; all 0 (the default): x fastest, no gaps
    /// (a C-contiguous numpy array of shape (nz, ny, nx)).
    Index3 stridesBytes{0, 0, 0};
    Vec3d spacingMm{1.0, 1.0, 1.0};
    Vec3d originMm{0.0, 0.0, 0.0};
    std::string name = "volume";  ///< names the volume in messages
};

/// A view of nx * ny * nz contiguous samples, x fastest.
template <class T>
VolumeView viewOf(const T* data, const Index3& dims, const Vec3d& spacingMm = {1.0, 1.0, 1.0},
                  const Vec3d& originMm = {0.0, 0.0, 0.0}) {
    VolumeView v;
    v.data = data;
    v.type = scalarTypeOf<T>();
    v.dims = dims;
    v.spacingMm = spacingMm;
    v.originMm = originMm;
    return v;
}

/// What to find and how. Defaults: the method for CT (Parameters()) with every choice of
/// `sharpct run` made from the volume.
struct Options {
    std::optional<double> isovalue;     ///< empty: ISO-50 (stats.hpp)
    std::optional<double> minGradient;  ///< empty: defaultMinGradient of the sample planes
    /// Gaussian pre-smoothing, voxels per axis; empty: chooseSmoothing (0.6, 0.8 on a
    /// z-resampled grid, 0 where the field is linear across its isosurface).
    std::optional<Vec3d> smoothSigmaVoxels;
    /// The method: Parameters() (CT) or Parameters::paper(). Its isovalue and minGradient are
    /// ignored (see above); resampleZ = true lets chooseResampleZ decide; threads 0: all.
    Parameters method;
    bool vertices = false;              ///< also return every isosurface vertex (Features::vertices)
    std::uint64_t memoryLimitBytes = 0; ///< the engine's limit; 0: half the physical memory
};

/// What findFeatures found, and the choices it made.
struct Features {
    /// The sparse sharp features, in cube order:
    /// position in mm and grid units, type (Edge, Corner), unit edge direction, cube, gradients.
    std::vector<IsoVertex> features;
    /// With Options::vertices: one isosurface vertex per active cube, cube order.
    std::vector<IsoVertex> vertices;
    FeatureCounts counts;                 ///< active cubes, vertices per type, fallbacks
    NearIsosurfaceCounts nearIsosurface;  ///< bipolar-edge endpoints and their marks
    double isovalue = 0.0;
    std::string isovalueSource;           ///< "option", "header" or "iso50"
    std::pair<double, double> valueRange; ///< smallest and largest sample
    double minGradient = 0.0;
    Vec3d smoothSigmaVoxels{0.0, 0.0, 0.0};
    /// The grid worked on (cube indices and positionGrid refer to it): the view's, or its
    /// planes resampled along z by resampleZFactor.
    GridGeometry grid;
    double resampleZFactor = 1.0;
    int threads = 0;
    std::map<std::string, double> stageSeconds;  ///< busy seconds per stage, plus "stats", "total"
};

/// The sharp features of `volume` (see the file comment). Throws ValueError for a bad view or
/// parameter (messages in the command line's option names: "--alpha1 must be in (0, 90)"),
/// FormatError for NaN or infinite samples, Cancelled when `interrupter` (asked after every
/// chunk of planes and between passes, with the share done) asks to stop. Cost: with the
/// isovalue given, one read of the samples; without, two (the statistics pass finds ISO-50).
Features findFeatures(const VolumeView& volume, const Options& options = {},
                      Interrupter* interrupter = nullptr);

/// The sharp features of a volume file, streamed: any input of `sharpct run` (`.nrrd`/`.nhdr`,
/// `.mha`/`.mhd`, `.h5[:/dataset]`, `.vgi`, a TIFF folder or glob), read a chunk of planes at a
/// time, so memory stays bounded by Options::memoryLimitBytes for a volume of any size. The
/// isovalue: the option, else the header's hint, else ISO-50. The file's spacing, origin and
/// directions place the features in world millimetres; the same bits as `sharpct run PATH`.
/// Throws IoError / FormatError naming the file, and as above.
Features findFeatures(const std::string& path, const Options& options = {},
                      Interrupter* interrupter = nullptr);

/// The same over any reader: `open` returns a fresh reader of the volume for each pass over
/// it (the statistics pass, the sample planes, the main pass; forward-only readers start at
/// the top each time), e.g. a io::VolumeReader of one's own format.
Features findFeatures(const std::function<std::unique_ptr<io::VolumeReader>()>& open,
                      const Options& options = {}, Interrupter* interrupter = nullptr);

}  // namespace sharpct
