/// @file shard.hpp
/// @brief A run split along z for job arrays (Slurm, any scheduler): `sharpct run IN --shard
///        I/N -o PART` computes shard I of N into a part folder, mergeParts (`sharpct merge
///        PART... -o DIR`) makes from all N parts the outputs one process makes, byte for byte.
///
/// Model. The grid the run works on (after any z resampling) is cut into N contiguous ranges
/// of vertex planes (shardPlanes); shard I reads its range plus streamHaloPlanes() planes on
/// either side (io::planeWindow) and keeps what belongs to its range: the vertices of cubes
/// whose lowest plane is in it, the counts of its vertices and cubes, the gradients of its
/// planes, and its sharp candidates before sparsification. Every per-vertex result depends on
/// the samples within that halo only, so those are the whole run's bits. The run's choices
/// that need the whole volume (isovalue by ISO-50, minimum gradient and smoothing from the
/// sample planes) are made by every shard from the whole volume, as one run makes them. The
/// merge sparsifies all candidates together (the global pass is exact), concatenates the
/// vertex records in shard order (cube order), copies the gradient planes, and sums the
/// counts.
///
/// A part folder is written like any output set (io/output_set.hpp): part.json, written
/// last, records that the part is complete, with the version, input, parameters and shard.
/// mergeParts refuses parts that are missing, given twice, unfinished, or of another input,
/// version, parameter set, shard count, output set or gradients.h5 storage, naming the parts;
/// its gradients.h5 is stored as the parts' (`--gradients-compression`).
#pragma once

#include "sharpct/job.hpp"
#include "sharpct/vertex.hpp"

#include <nlohmann/json.hpp>

#include <filesystem>
#include <functional>
#include <string>
#include <utility>
#include <vector>

namespace sharpct {

/// "I/N" with 1 <= I <= N. Throws ValueError naming `text` otherwise.
ShardSpec parseShard(const std::string& text);

/// Vertex planes [lo, hi) of shard s of a grid of nz planes: floor(nz (I-1) / N) ..
/// floor(nz I / N). Throws ValueError when N exceeds nz (a shard would own no plane).
std::pair<Index, Index> shardPlanes(Index nz, const ShardSpec& s);

struct MergeOptions {
    std::filesystem::path outputDir = "sharpct-out";
    std::function<void(const std::string&)> log;  ///< progress lines; may be empty
    std::vector<std::string> commandLine;         ///< recorded in summary.json when given
    std::string engine = "shards";                ///< summary.json engine.mode ("mpi" for ranks)
};

/// Merge the part folders of one sharded run (every shard once, any order) into the run's
/// outputs in options.outputDir: features.ply, vertices.ply / gradients.h5 where the parts
/// have them, summary.json (with the shards' engines, times and bytes). All-or-nothing as a
/// run's outputs. Throws ValueError / FormatError / IoError naming the part and the problem.
JobReport mergeParts(const std::vector<std::filesystem::path>& parts, const MergeOptions& options);

namespace detail {

/// The format version of part folders: a merge reads only its own.
constexpr int kPartFormat = 1;

/// The sharp candidates of a shard, as stored in candidates.bin (its IsoVertex records).
void writeCandidates(const std::filesystem::path& path, const std::vector<IsoVertex>& candidates);
std::vector<IsoVertex> readCandidates(const std::filesystem::path& path);

/// The record (part.json) of a finished part folder; throws ValueError naming the folder if
/// it is not one.
nlohmann::json readPartRecord(const std::filesystem::path& dir);

/// mergeParts for the parts of a checkpoint's chain (job.hpp, JobOptions::resume): given in
/// plane order, each following the one before, from plane 0 to the grid's end.
JobReport mergeChain(const std::vector<std::filesystem::path>& parts, const MergeOptions& options);

/// What identifies an input file beyond its name: size and modification time of the file
/// (for `f.h5:/ds`, of f.h5; for a folder of slices, of the folder), null for the demo.
nlohmann::json inputIdentity(const std::string& spec);

}  // namespace detail

}  // namespace sharpct
