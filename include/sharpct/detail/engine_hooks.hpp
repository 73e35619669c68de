/// @file detail/engine_hooks.hpp
/// @brief The streaming engine's switches for tests and bench/, out of the public options
///        (StreamOptions, JobOptions): a failure injected at a chunk, and the single-pass
///        throughput baseline. Internal (not installed); the tool's hidden options
///        (--inject-failure, --single-pass) set them.
#pragma once

#include "sharpct/stream.hpp"

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

namespace sharpct {
struct JobOptions;  // job.hpp
struct JobReport;
}  // namespace sharpct

namespace sharpct::detail {

struct EngineHooks {
    /// Testing aid: the feature stage of this chunk throws IoError (-1: none).
    Index injectFailureAtChunk = -1;
    /// The throughput baseline of bench/: read and central differences only (no other stage,
    /// no results), through the same graph, chunks and threads; a job writes summary.json only.
    bool singlePass = false;
};

/// runStreaming, runStreamingColumns, chooseBrick and streamingFootprint of stream.hpp with
/// the hooks; the public ones run without any.
StreamResult runStreaming(io::VolumeReader& reader, const Parameters& params, const StreamOptions& options,
                          const StreamSinks& sinks, const EngineHooks& hooks);
StreamResult runStreamingColumns(const std::function<std::unique_ptr<io::VolumeReader>()>& open,
                                 const Parameters& params, const StreamOptions& options,
                                 const StreamSinks& sinks, const Index3& column, const std::string& scratchDir,
                                 const EngineHooks& hooks);
Index3 chooseBrick(const io::VolumeInfo& info, const Parameters& params, const StreamOptions& options,
                   const EngineHooks& hooks);
std::uint64_t streamingFootprint(const GridGeometry& geom, ScalarType type, Index chunkPlanes,
                                 const Parameters& params,
                                 const std::optional<io::GradientCompression>& gradients, bool singlePass);

/// runJob (job.hpp) with the hooks: with singlePass the baseline's run (summary.json only).
JobReport runJob(const JobOptions& options, const EngineHooks& hooks);

}  // namespace sharpct::detail
