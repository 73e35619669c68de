/// @file job.hpp
/// @brief One `sharpct run`: load (or build) a volume, resolve the isovalue, run the pipeline
///        and write the requested outputs all-or-nothing (temporary names, renamed at the end).
#pragma once

#include "sharpct/io/gradients_h5.hpp"
#include "sharpct/io/mesh_writer.hpp"
#include "sharpct/io/reader.hpp"
#include "sharpct/pipeline.hpp"
#include "sharpct/policy.hpp"
#include "sharpct/stats.hpp"
#include "sharpct/stream.hpp"
#include "sharpct/volume.hpp"

#include <nlohmann/json.hpp>

#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace sharpct {

/// The synthetic volume `sharpct run` uses when no input is given.
constexpr const char* kDemoVolume = "twocube";

/// Shard `index` (1-based) of `count`: the run computes that one of `count` contiguous
/// ranges of planes of the grid it works on (shard.hpp).
struct ShardSpec {
    int index = 1, count = 1;
};

struct JobOptions {
    std::string input;                  ///< a path or reader spec (file.h5:/ds); empty: demo
    io::RawOptions raw;                 ///< for headerless raw input
    std::optional<Vec3d> spacingMm;     ///< overrides the file's spacing (e.g. TIFF stacks)
    std::optional<Vec3d> originMm;      ///< overrides the file's origin (world mm)
    bool inCore = false;                ///< the in-memory reference path instead of streaming
    /// Brick, memory limit, progress (streaming only); its interrupter is asked after every
    /// chunk and between the job's passes (in-core: before and after the pipeline).
    StreamOptions stream;
    std::filesystem::path outputDir = "sharpct-out";
    std::optional<double> isovalue;     ///< empty: header hint, else ISO-50
    std::optional<double> minGradient;  ///< empty: defaultMinGradient
    /// Gaussian pre-smoothing (smooth.hpp); empty: chooseSmoothing's choice from the volume.
    std::optional<Vec3d> smoothSigmaVoxels;
    Parameters params;                  ///< isovalue and minGradient are filled in by runJob
    bool writeVertices = false, writeGradients = false;  ///< features.ply is always written
    /// How gradients.h5 stores its datasets (io/gradients_h5.hpp); recorded in summary.json
    /// (`gradients.compression`) and part.json, and the merge of a shard's parts writes it.
    /// Empty: chooseGradientCompression (policy.hpp) of the sample planes.
    std::optional<io::GradientCompression> gradientsCompression;
    /// The surface mesh (mesh.hpp) as meshFormat's file (mesh.ply, mesh.stl or mesh.vtp); like
    /// writeVertices it places every active cube's vertex.
    bool writeMesh = false;
    io::MeshFormat meshFormat = io::MeshFormat::Ply;
    /// Also features.vtp, and vertices.vtp where writeVertices (io/vtp_writer.hpp).
    bool writeVtp = false;
    std::function<void(const std::string&)> log;          ///< progress lines; may be empty
    std::vector<std::string> commandLine;  ///< recorded in summary.json when given (the tool's argv)
    /// Compute one shard into outputDir as a part folder (part.json, candidates.bin and, as
    /// asked for, vertices.ply and gradients.h5 of its planes) for mergeParts (shard.hpp),
    /// which makes the outputs of the whole run. Streaming only; no mesh or VTP files.
    std::optional<ShardSpec> shard;
    /// A stop (the interrupter) in the main pass of a streaming run keeps what is done as a
    /// checkpoint in outputDir/.sharpct-checkpoint (a part folder of the planes done, shard.hpp)
    /// instead of discarding it; the run still ends with Cancelled and no new outputs. Not for
    /// shards, meshes or VTP files.
    bool resumable = false;
    /// Cut the grid across x, y into columns of this many vertices (stream.hpp's
    /// runStreamingColumns): memory then follows the column's cross-section. {0, 0, 0}: the
    /// whole cross-section, unless it does not fit --memory-limit (chooseColumns).
    Index3 columns{0, 0, 0};
    /// Continue from outputDir's checkpoint: compute the planes it lacks, then merge into the
    /// outputs of one whole run, byte for byte. Refused for a checkpoint of another input,
    /// version or parameters; without a checkpoint, a plain run.
    bool resume = false;
};

/// The checkpoint folder of an output folder.
std::filesystem::path checkpointDir(const std::filesystem::path& outputDir);

struct JobReport {
    nlohmann::json summary;  ///< what summary.json holds
};

/// Load a whole scalar volume through openVolume (any supported format).
Volume loadVolume(const std::string& spec, const io::RawOptions& raw = {});

/// The grid's axis directions for summaries (summary.json, `info`): the unit world vectors of
/// grid x, y, z, one array each (the columns of D).
nlohmann::json directionsJson(const GridGeometry& geometry);

/// Below this share of the isosurface's vertices marked reliable a run explains itself
/// (diagnose): its features are sparse or missing, and the cause is nearly always noise.
constexpr double kFewReliableShare = 0.05;

/// A run's self-diagnosis when few gradients are reliable: what it measured and what to try.
struct Diagnosis {
    bool fewReliable = false;
    double reliableShare = 0.0;   ///< reliable / near-isosurface vertices
    double noiseSigma = 0.0;      ///< sample units (SampledPlanes)
    double noiseVoxels = 0.0;     ///< how far that noise moves the isosurface, voxels
    std::string suggestion;       ///< the option or config that would help
    std::string message;          ///< one line for stderr, empty when all is well
};
/// The diagnosis of a run's counts (NearIsosurfaceCounts) under its parameters; `sample` as
/// measured (noise unknown without it).
Diagnosis diagnose(const NearIsosurfaceCounts& counts, const Parameters& params,
                   const std::optional<SampledPlanes>& sample);

/// Run the whole job. On any error no output file is left behind.
JobReport runJob(const JobOptions& options);

/// Now in UTC, ISO 8601 to the second (summary.json's `created`).
std::string utcTimestamp();

/// Peak resident set size of this process in bytes (getrusage).
std::uint64_t peakRssBytes();

}  // namespace sharpct
