#include "sharpct/policy.hpp"

#include "sharpct/detail/run_plan.hpp"
#include "sharpct/error.hpp"
#include "sharpct/gradient.hpp"
#include "sharpct/io/memory_reader.hpp"
#include "sharpct/smooth.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>

namespace sharpct {

namespace {

/// Throws ValueError unless `c` lies in the data range (minValue, maxValue].
void requireInDataRange(const std::string& source, const IsovalueChoice& c, double minValue, double maxValue) {
    if (!std::isfinite(c.value) || c.value <= minValue || c.value > maxValue) {
        std::ostringstream msg;
        msg.precision(17);
        msg << source << ": isovalue " << c.value << " (from " << c.source
            << ") is outside the data range (" << minValue << ", " << maxValue
            << "]: no grid edge can cross it";
        throw ValueError(msg.str());
    }
}

/// Whether the sample planes show a field linear across its isovalue (a distance field).
bool linearProfile(const SampledPlanes& sample) {
    return sample.profilePoints > 0 && sample.profileCurvature < kSmoothingProfileCurvature;
}

}  // namespace

IsovalueChoice chooseIsovalue(const std::string& source, std::optional<double> hint,
                              std::optional<double> option, double minValue, double maxValue,
                              double iso50) {
    IsovalueChoice c;
    if (option) {
        c = {*option, "option"};
    } else if (hint) {
        c = {*hint, "header"};
    } else {
        c = {iso50, "iso50"};
    }
    requireInDataRange(source, c, minValue, maxValue);
    return c;
}

double chooseResampleZ(const GridGeometry& geometry, const SampledPlanes& sample) {
    return linearProfile(sample) ? 1.0 : io::isotropicZFactor(geometry);
}

Vec3d chooseSmoothing(const SampledPlanes& sample, double resampleZFactor) {
    if (linearProfile(sample)) return {0.0, 0.0, 0.0};
    constexpr double r = kSmoothingResampledVoxels;
    if (resampleZFactor > 1.0) return {r, r, r};
    return Parameters().smoothSigmaVoxels;
}

double chooseSharpenZAmount(const SampledPlanes& sample, const GridGeometry& geometry, double sigmaSlices) {
    if (sample.blurPoints == 0 || !(sigmaSlices > 0.0)) return kSharpenZUnmeasured;
    const double extra = sample.blurSigmaZ * sample.blurSigmaZ - sample.blurSigmaXY * sample.blurSigmaXY;
    if (!(extra > 0.0)) return 0.0;
    const double slices = std::sqrt(extra) / (geometry.spacingMm[2] * sigmaSlices);
    return std::min(kSharpenZMaxAmount, slices * slices);
}

io::GradientCompression chooseGradientCompression(const std::optional<SampledPlanes>& sample) {
    if (!sample || sample->profilePoints == 0 || linearProfile(*sample)) return {};
    return {io::GradientCompression::kDefaultDeflateLevel};
}

void validateParameters(const Parameters& p) {
    auto angle = [](const char* name, double v) {
        if (!(v > 0.0 && v < 90.0))
            throw ValueError(std::string("--") + name + " must be in (0, 90) degrees, got " +
                             std::to_string(v));
    };
    angle("alpha1", p.reliable.alpha1Deg);
    angle("alpha2", p.reliable.alpha2Deg);
    angle("tangent-angle", p.reliable.tangentAngleDeg);
    if (p.reliable.extendIterations < 0 || p.reliable.extendIterations > 100)
        throw ValueError("--extend-iterations must be in [0, 100]");
    if (!(p.features.eigenThreshold > 0.0 && p.features.eigenThreshold < 1.0))
        throw ValueError("--eigen-threshold must be in (0, 1)");
    if (p.features.select.regionRadius < 1 || p.features.select.regionRadius > 16)
        throw ValueError("--region-radius must be in [1, 16]");
    if (!(p.features.select.cubeScale >= 1.0 && p.features.select.cubeScale <= 10.0))
        throw ValueError("--cube-scale must be in [1, 10]");
    if (!(p.features.farLimitCubes >= 0.0)) throw ValueError("--far-limit must be >= 0");
    static_cast<void>(SmoothKernel(p.smoothSigmaVoxels));  // throws for a sigma out of range
    if (!(p.reliable.curvatureRadiusVoxels > 0.0) || !std::isfinite(p.reliable.curvatureRadiusVoxels))
        throw ValueError("--curvature-radius must be positive");
    if (!(p.reliable.alpha0Deg >= 0.0 && p.reliable.alpha0Deg < 90.0))
        throw ValueError("--alpha0 must be in [0, 90) degrees");
    if (p.reliable.curvatureSteps < 1 || p.reliable.curvatureSteps > 3)
        throw ValueError("--curvature-steps must be 1, 2 or 3");
    if (!(p.features.planeWeightRadiusVoxels >= 0.0) || !std::isfinite(p.features.planeWeightRadiusVoxels))
        throw ValueError("--plane-weight-radius must be >= 0");
    if (!(p.features.edgeGapDeg >= 0.0 && p.features.edgeGapDeg < 180.0))
        throw ValueError("--edge-gap must be in [0, 180) degrees");
    if (!(p.features.edgeGapSpreadFactor >= 0.0 && p.features.edgeGapSpreadFactor <= 100.0))
        throw ValueError("--edge-gap-spread must be in [0, 100]");
    if (!(p.features.edgeTurnRatio >= 0.0 && p.features.edgeTurnRatio <= 10.0))
        throw ValueError("--edge-turn-ratio must be in [0, 10]");
    if (!(p.features.cornerThreshold >= 0.0 && p.features.cornerThreshold < 1.0))
        throw ValueError("--corner-threshold must be in [0, 1)");
    const bool fromData = p.sharpenZAmount == kSharpenZFromData;
    if (!(p.sharpenZSigma >= 0.0 && p.sharpenZSigma <= 5.0) ||
        !(fromData || (p.sharpenZAmount >= 0.0 && p.sharpenZAmount <= 3.0)))
        throw ValueError("--sharpen-z: SIGMA must be in [0, 5] slices and AMOUNT in [0, 3]");
    if (!(p.sparsify.minDistanceVoxels >= 0.0) || !std::isfinite(p.sparsify.minDistanceVoxels))
        throw ValueError("--sparsify-distance must be >= 0");
    if (!(p.minGradient >= 0.0)) throw ValueError("--min-gradient must be >= 0");
    if (p.threads < 0 || p.threads > kMaxThreads)
        throw ValueError("--threads must be 0 (all cores) or 1 to " + std::to_string(kMaxThreads) +
                         " (found " + std::to_string(p.threads) + ")");
}


namespace detail {

namespace {

using Clock = std::chrono::steady_clock;

double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

/// Tells the interrupter that `phase` begins.
void startPhase(const RunRequest& rq, const char* phase) {
    if (rq.interrupter) rq.interrupter->start(phase);
}

/// Throws Cancelled when the interrupter asks to stop, between passes.
void stopIfInterrupted(const RunRequest& rq, const char* after) {
    if (rq.interrupter && rq.interrupter->wasInterrupted(1.0))
        throw Cancelled(std::string("run cancelled after ") + after);
}

/// Formats read by offset take the passes on every thread, each with its own reader;
/// forward-only ones (compressed, TIFF, HDF5 chunks) one reader, in order.
bool readByOffset(const io::VolumeInfo& info) {
    return info.format == "memory" || info.format == "nrrd" || info.format == "raw" || info.format == "vgi";
}

/// Step 2: the whole volume in-core, or the statistics pass where ISO-50 is wanted.
void readStatistics(RunPlan& p, io::VolumeReader& header, const VolumeOpener& openInput, const RunRequest& rq,
                    Clock::time_point& t0) {
    const bool isovalueKnown = rq.isovalue.has_value() || p.input.isovalueHint.has_value();
    p.statsPass = rq.inCore || !isovalueKnown;
    if (rq.inCore) {
        startPhase(rq, "reading");
        p.volume = io::readWholeVolume(header);
        p.readSeconds = since(t0);
        t0 = Clock::now();
        p.stats = computeStats(p.volume);
    } else if (p.statsPass) {
        startPhase(rq, "statistics pass");
        // Slabs of about 2 MiB: the reduction then reads what the read just wrote from
        // cache (16-plane slabs made this pass twice as slow).
        const GridGeometry& g = p.input.geometry;
        const std::uint64_t planeBytes = static_cast<std::uint64_t>(g.dims.x * g.dims.y) * scalarSize(p.input.type);
        const Index slabPlanes = static_cast<Index>(std::max<std::uint64_t>(1, (2u << 20) / planeBytes));
        if (readByOffset(p.input) && rq.threads > 1) {  // (this runs in the run's arena of `threads`)
            std::uint64_t bytes = 0;
            p.stats = computeStatsParallel(openInput, slabPlanes, 256, true, bytes);
            p.bytesRead += bytes;
        } else {
            p.stats = computeStats(header, slabPlanes);
        }
    }
    p.bytesRead += header.bytesRead();
    stopIfInterrupted(rq, "the statistics pass");
}

/// Steps 4 and 5: the sample planes where a default needs them (and again with the slices'
/// blur where z is resampled and sharpened by it), and the z resampling.
void sampleAndResample(RunPlan& p, const VolumeOpener& openInput, const RunRequest& rq, io::ZSharpen& sharpen) {
    const bool mayResample = rq.params.resampleZ && io::isotropicZFactor(p.info.geometry) > 1.0;
    const bool parallel = !rq.inCore && readByOffset(p.input) && rq.threads > 1;
    // The sample planes, each read with the plane after it for the slices' blur (axisBlur).
    auto sample = [&](bool axisBlur) {
        if (rq.inCore) return samplePlanes(p.volume, p.isovalue.value, axisBlur);
        std::uint64_t bytes = 0;
        SampledPlanes s = samplePlanes(openInput, parallel, p.isovalue.value, bytes, axisBlur);
        p.bytesRead += bytes;
        return s;
    };
    if (!rq.minGradient || !rq.smoothSigmaVoxels || mayResample) p.sample = sample(false);
    stopIfInterrupted(rq, "the sample planes");
    const double factor = mayResample ? chooseResampleZ(p.info.geometry, *p.sample) : 1.0;
    if (sharpen.amount == kSharpenZFromData) {
        // Only a volume resampled along z is sharpened: only then are its slices' blur measured.
        if (factor > 1.0) {
            const SampledPlanes blur = sample(true);
            p.sample->blurSigmaXY = blur.blurSigmaXY;
            p.sample->blurSigmaZ = blur.blurSigmaZ;
            p.sample->blurPoints = blur.blurPoints;
        }
        sharpen.amount = factor > 1.0 ? chooseSharpenZAmount(*p.sample, p.info.geometry, sharpen.sigma) : 0.0;
    }
    if (factor <= 1.0) return;
    p.resampleZFactor = factor;  // later readers read the resampled planes
    if (rq.inCore)
        p.volume = io::readWholeVolume(*io::resampleZ(std::make_unique<io::MemoryReader>(p.volume), factor, sharpen));
    p.info = io::resampledZInfo(p.info, factor);
}

/// Step 6: the parameters on the grid worked on, checked.
void resolveParameters(RunPlan& p, const RunRequest& rq, const io::ZSharpen& sharpen) {
    Parameters& params = p.params;
    params = rq.params;
    params.isovalue = p.isovalue.value;
    params.minGradient = rq.minGradient ? *rq.minGradient
                                        : defaultMinGradient(p.sample->minValue, p.sample->maxValue, p.info.geometry);
    params.smoothSigmaVoxels = rq.smoothSigmaVoxels ? *rq.smoothSigmaVoxels : chooseSmoothing(*p.sample, p.resampleZFactor);
    params.sharpenZAmount = sharpen.amount;
    params.threads = rq.threads;
    validateParameters(params);
}

}  // namespace

RunPlan prepareRun(const VolumeOpener& openInput, const RunRequest& rq) {
    RunPlan p;
    p.mOpenInput = openInput;
    p.mSharpen = {rq.params.sharpenZSigma, rq.params.sharpenZAmount};
    const std::unique_ptr<io::VolumeReader> header = openInput();
    p.input = p.info = header->info();
    p.mName = rq.name.empty() ? p.input.sourcePath : rq.name;
    const std::string& name = p.mName;
    const Index3& dims = p.input.geometry.dims;
    if (dims.x < 2 || dims.y < 2 || dims.z < 2) throw FormatError(name + ": needs at least 2 samples per axis");
    Clock::time_point t0 = Clock::now();
    readStatistics(p, *header, openInput, rq, t0);
    // Step 3. Without the statistics pass the range is unknown yet (checkIsovalueInRange).
    constexpr double kInf = std::numeric_limits<double>::infinity();
    p.isovalue = p.statsPass ? chooseIsovalue(name, p.input.isovalueHint, rq.isovalue, p.stats.minValue,
                                              p.stats.maxValue, p.stats.iso50)
                             : chooseIsovalue(name, p.input.isovalueHint, rq.isovalue, -kInf, kInf, 0.0);
    sampleAndResample(p, openInput, rq, p.mSharpen);
    resolveParameters(p, rq, p.mSharpen);
    p.statsSeconds = since(t0);
    return p;
}

std::unique_ptr<io::VolumeReader> RunPlan::open() const {
    std::unique_ptr<io::VolumeReader> r = mOpenInput();
    return resampleZFactor > 1.0 ? io::resampleZ(std::move(r), resampleZFactor, mSharpen) : std::move(r);
}

std::unique_ptr<io::VolumeReader> RunPlan::openMainPass() const {
    std::unique_ptr<io::VolumeReader> r = open();
    if (statsPass) r->skipSampleCheck();  // every sample was checked by that pass
    return r;
}

void RunPlan::checkIsovalueInRange(const std::pair<double, double>& range) const {
    requireInDataRange(mName, isovalue, range.first, range.second);
}

}  // namespace detail

}  // namespace sharpct
