/// @file stream.hpp
/// @brief The streaming engine: the same stage kernels as the in-memory path, run over z-chunks
///        of bricks through a oneTBB flow graph with bounded memory, producing byte-identical
///        results.
///
/// Model. The volume is cut along z into chunks of `brick.z` planes and across x,y into tiles
/// of brick.x x brick.y (the bricks). Every stage keeps its results in a z-ring (brick.hpp)
/// spanning the whole x,y extent, so a brick reads its halo straight from the neighbouring
/// bricks' results of the previous stage (the wavefront), with no copies and no recomputation.
/// Stages: read (O = 0), classify (below/near flags and the band's in-plane spans, O = 1),
/// gradient (the band's z pass and the normals, O = 1 + cap), reliability (+3), each EXTEND
/// iteration (+3), feature (+regionRadius+1), then collect. Chunk k of stage s covers planes
/// [k*bz - O_s, (k+1)*bz - O_s): shifted back by what the stages before it read ahead, so
/// chunk k of a stage depends on exactly chunk k of its predecessor and the graph is a plain
/// chain. A limiter_node admits at most `kChunksInFlight` chunks past the reader; an array
/// made by stage p (offset O_p) and read by stage c down to h planes below c's chunk lives in
/// a ring of kChunksInFlight * bz + O_c + h - O_p planes (StageLayout in stream.cpp):
/// resident memory is a fixed number of x,y planes per array whatever nz is, and grows with
/// the x,y cross-section, not with the length of the scan. Gradients are not kept: the
/// feature stage and the gradients sink recompute them from the scalars (physicalGradient).
///
/// Band-limited work (band.hpp): normals, FINDRELIABLE and EXTEND run only on each row's span
/// of the band for their radius; rows with an empty span are skipped whole. Off
/// when Parameters::bandLimited is false (gradients.h5 wants every vertex's marks).
///
/// Results: vertices are delivered chunk by chunk in global cube order (z, y, x), gradient
/// chunks in z order; the sharp candidates are kept and sparsified globally at the end with the
/// same greedy pass as the in-memory path, so the feature set is exactly the same.
#pragma once

#include "sharpct/interrupt.hpp"
#include "sharpct/io/gradients_h5.hpp"
#include "sharpct/io/reader.hpp"
#include "sharpct/pipeline.hpp"

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace sharpct {

constexpr Index kChunksInFlight = 2;

/// Part of --memory-limit kept for everything but the rings: the program and its libraries
/// (14 MiB measured before any work), PLY and reader buffers, per-thread scratch, the sharp
/// candidates of the global sparsification, heap slack.
constexpr std::uint64_t kReservedBytes = 24ull << 20;

struct StreamOptions {
    Index3 brick{0, 0, 0};  ///< tile x,y (0: whole rows, 16 deep) and chunk thickness z (0: from memory)
    std::uint64_t memoryLimitBytes = 0;  ///< 0: half the physical memory
    /// Told the phases (main pass, sparsification) and asked after every chunk with the share
    /// of planes done; true stops the run with Cancelled. May be null.
    Interrupter* interrupter = nullptr;
    /// gradients.h5 is written, stored so: count what its writer holds. Empty: not written.
    std::optional<io::GradientCompression> gradients;
    /// Also find the samples' range (StreamResult::valueRange): for runs that skip the
    /// statistics pass.
    bool findValueRange = false;
    /// A shard's share of the grid (io/plane_window.hpp): vertex planes [first, second) of
    /// the reader's grid are this run's, the planes around them its halo (streamHaloPlanes).
    /// Vertices (of cubes first .. second - 1), counts and gradients cover these planes only.
    /// Empty: every plane.
    std::optional<std::pair<Index, Index>> ownedPlanes;
    /// A column of the grid (runStreamingColumns): vertices x in [lo.x, hi.x), y in [lo.y,
    /// hi.y) of the reader's grid are this run's (z of the box unused), as ownedPlanes.
    std::optional<Box> ownedColumns;
    /// StreamResult::features holds the sharp candidates in cube order, not sparsified (a
    /// shard's: the merge sparsifies every shard's together).
    bool candidatesOnly = false;
    /// A stop asked by the interrupter throws StreamStopped (what was done before it) instead
    /// of a plain Cancelled, so that the caller can keep it as a checkpoint (shard.hpp).
    bool resumable = false;
};

/// Where results go as chunks complete (called from one thread at a time, in order).
struct StreamSinks {
    /// A run of isosurface vertices (first, count), following the earlier runs in global cube
    /// order; a chunk's vertices come in one or more runs (none where it has none).
    std::function<void(const IsoVertex*, std::size_t)> vertices;
    /// Central-difference gradients (box.count()*3 floats) and RELIGRAD marks of a z-slab box
    /// (in the reported grid's indices: the reader's plus GridGeometry::indexBase).
    std::function<void(const Box&, const float*, const std::uint8_t*)> gradients;
};

struct StreamResult {
    std::vector<IsoVertex> features;
    FeatureCounts counts;
    NearIsosurfaceCounts nearIsosurface;
    std::map<std::string, double> stageSeconds;  ///< summed busy time per node
    Index3 brick;                                ///< the brick used (z = chunk thickness)
    Index chunks = 0, bricks = 0;
    Index ringPlanes = 0;                        ///< planes of the largest ring
    std::uint64_t estimatedBytes = 0;            ///< resident estimate the limit was checked on
    /// Smallest and largest sample, with StreamOptions::findValueRange.
    std::optional<std::pair<double, double>> valueRange;
    Index columns = 0;            ///< runStreamingColumns: the columns the grid was cut into
    std::uint64_t bytesRead = 0;  ///< runStreamingColumns: bytes its readers read
};

/// A resumable run stopped by its interrupter after a chunk: everything before cube plane
/// `donePlane` (of the reader's grid) is done. `partial` holds what a shard of vertex and cube
/// planes [ownedPlanes.first, donePlane) would have made (its vertices went to the sinks):
/// the sharp candidates unsparsified, the counts of those planes, the value range so far.
class StreamStopped : public Cancelled {
public:
    StreamStopped(const std::string& what, Index done, StreamResult result)
        : Cancelled(what), donePlane(done), partial(std::move(result)) {}
    Index donePlane;
    StreamResult partial;
};

/// Bytes the engine keeps resident for a chunk thickness (see the file comment).
std::uint64_t streamingFootprint(const GridGeometry& geom, ScalarType type, Index chunkPlanes,
                                 const Parameters& params,
                                 const std::optional<io::GradientCompression>& gradients = std::nullopt);

/// Planes on either side of a shard's own planes (StreamOptions::ownedPlanes) whose samples
/// its results depend on: every stage's reach added up (the feature stage's offset) and two
/// more. A window of the grid with this halo gives its own planes the whole grid's bits.
Index streamHaloPlanes(const Parameters& params);

/// Half of physical memory: the default --memory-limit.
std::uint64_t defaultMemoryLimit();

/// The brick the engine will use: options.brick, with z (if 0) the thickest chunk whose
/// footprint plus kReservedBytes fits the memory limit. Throws ValueError, naming the need,
/// if even the thinnest does not fit. Cheap: callers check it before creating any output.
Index3 chooseBrick(const io::VolumeInfo& info, const Parameters& params, const StreamOptions& options);

/// Vertices on either side of a column (runStreamingColumns) along x and y whose samples its
/// results depend on: streamHaloPlanes with the smoothing's x, y reach instead of its z reach.
Index streamHaloColumns(const Parameters& params);

/// Column size (x, y vertices; z 0) for a grid whose whole cross-section does not fit the
/// memory limit even in the thinnest chunks: the largest square columns whose windows (the
/// column and streamHaloColumns on each side) do, aligned to 16. {0, 0, 0} when the whole
/// cross-section fits. Throws ValueError when not even 16 x 16 columns fit.
Index3 chooseColumns(const io::VolumeInfo& info, const Parameters& params, const StreamOptions& options);

/// The engine over columns: the grid is cut across x and y into columns of `column` vertices,
/// each streamed on its own through a box window (io/plane_window.hpp) with the halo its
/// results depend on, so memory follows the column's cross-section, not the grid's. Their
/// results are one run's, bit for bit: gradients go to the sink as each column makes them,
/// vertices (kept in unnamed scratch files in `scratchDir` meanwhile, an IsoVertex record each)
/// to the sink in global cube order once all are done, and the candidates of all columns are
/// sparsified together. `open` gives a fresh reader of the whole grid for each column.
/// StreamResult::bytesRead sums the columns' reads (halos are read by both neighbours).
StreamResult runStreamingColumns(const std::function<std::unique_ptr<io::VolumeReader>()>& open,
                                 const Parameters& params, const StreamOptions& options,
                                 const StreamSinks& sinks, const Index3& column,
                                 const std::string& scratchDir);

/// Run the method on the volume behind `reader` (read once, in z order).
StreamResult runStreaming(io::VolumeReader& reader, const Parameters& params,
                          const StreamOptions& options, const StreamSinks& sinks);

}  // namespace sharpct
