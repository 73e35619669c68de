/// @file detail/run_plan.hpp
/// @brief The run policy in one place: from a volume's readers and what the caller asked for,
///        the plan of a run — the statistics, the isovalue, the sample planes, the z resampling,
///        the smoothing and the minimum gradient, the parameters checked — and the readers of
///        the grid the run works on. findFeatures (sharpct.hpp) and `sharpct run` (job.hpp)
///        both start with prepareRun; what they do with the plan (a result in memory, output
///        files) is theirs.
///
/// The order, and why:
///  1. The header (one reader): a grid of at least 2 samples per axis.
///  2. The statistics pass, where ISO-50 is wanted (no isovalue option, no header hint) or the
///     run is in-core (the volume is read whole first): range and histogram; it also checks
///     every sample, so the main pass need not. With the isovalue known it is skipped, saving a
///     whole read; the main pass then finds the range (StreamOptions::findValueRange) and
///     RunPlan::checkIsovalueInRange makes the check the pass would have made.
///  3. The isovalue (chooseIsovalue): the option, else the hint, else ISO-50.
///  4. The sample planes (stats.hpp: a fixed share of the planes, not a pass), where a default
///     needs them: the minimum gradient, the smoothing, the z resampling.
///  5. The z resampling (chooseResampleZ), with the sharpening along z: later readers read the
///     resampled planes, and the in-core volume is resampled in memory.
///  6. The parameters on the grid worked on (the minimum gradient is in value/mm of its
///     central differences), checked (validateParameters).
/// The interrupter is told each phase and asked after steps 2 and 4.
#pragma once

#include "sharpct/interrupt.hpp"
#include "sharpct/io/reader.hpp"
#include "sharpct/io/resample_z.hpp"
#include "sharpct/pipeline.hpp"
#include "sharpct/stats.hpp"
#include "sharpct/volume.hpp"

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>

namespace sharpct::detail {

/// A fresh reader of a run's input for each pass over it (a forward-only format starts at the
/// top each time).
using VolumeOpener = std::function<std::unique_ptr<io::VolumeReader>()>;

/// What a run asks for; what it leaves open, the plan chooses.
struct RunRequest {
    std::string name;                        ///< the input in messages; empty: its header's sourcePath
    std::optional<double> isovalue;          ///< empty: the header's hint, else ISO-50
    std::optional<double> minGradient;       ///< empty: defaultMinGradient of the sample planes
    std::optional<Vec3d> smoothSigmaVoxels;  ///< empty: chooseSmoothing of the sample planes
    /// The method, with the caller's output choices (bandLimited, features.smoothVertices,
    /// ...); the plan fills in isovalue, minGradient, smoothSigmaVoxels and threads.
    Parameters params;
    int threads = 1;                         ///< the run's arena
    bool inCore = false;                     ///< read the whole volume first (RunPlan::volume)
    Interrupter* interrupter = nullptr;      ///< told the phases, asked between the passes
};

/// A run's plan: the input, what the passes measured, the choices made and why, and the
/// readers of the grid worked on.
class RunPlan {
public:
    io::VolumeInfo input;  ///< the input's header: its own grid
    io::VolumeInfo info;   ///< the grid worked on (the input's, resampled along z where chosen)
    /// The statistics pass ran (step 2): `stats` holds its range and ISO-50, and every sample
    /// was checked (finite, complete).
    bool statsPass = false;
    VolumeStats stats;
    IsovalueChoice isovalue;
    std::optional<SampledPlanes> sample;  ///< where a default needed them (step 4)
    double resampleZFactor = 1.0;         ///< 1: the input's planes as they are
    Parameters params;                    ///< resolved and checked
    Volume volume;                        ///< in-core: the samples of the grid worked on
    std::uint64_t bytesRead = 0;          ///< by the header's reader and the passes
    double readSeconds = 0.0;             ///< in-core: reading the volume
    double statsSeconds = 0.0;            ///< the statistics pass, the sample planes, the choices

    /// A fresh reader of the grid worked on.
    std::unique_ptr<io::VolumeReader> open() const;
    /// The main pass's reader: open()'s, its sample check off where the statistics pass
    /// checked every sample.
    std::unique_ptr<io::VolumeReader> openMainPass() const;
    /// Without a statistics pass: the check it would have made of the isovalue against the
    /// samples' [min, max] that the main pass found. Throws ValueError as chooseIsovalue.
    void checkIsovalueInRange(const std::pair<double, double>& range) const;

private:
    friend RunPlan prepareRun(const VolumeOpener& openInput, const RunRequest& request);
    VolumeOpener mOpenInput;
    io::ZSharpen mSharpen;
    std::string mName;
};

/// The plan of a run over the volume that `openInput` opens (see the file comment). Throws
/// FormatError for a grid under 2 samples per axis or bad samples, ValueError for an isovalue
/// outside the data or a parameter out of range, Cancelled when the interrupter asks to stop.
RunPlan prepareRun(const VolumeOpener& openInput, const RunRequest& request);

}  // namespace sharpct::detail
