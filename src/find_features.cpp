#include "sharpct/sharpct.hpp"

#include "sharpct/gradient.hpp"
#include "sharpct/io/reader.hpp"
#include "sharpct/io/resample_z.hpp"
#include "sharpct/job.hpp"
#include "sharpct/stats.hpp"
#include "sharpct/stream.hpp"

#include <oneapi/tbb/task_arena.h>

#include <chrono>
#include <cstring>
#include <limits>

namespace sharpct {

namespace {

/// A VolumeReader over a VolumeView: boxes are copied out of the caller's samples (a row at a
/// time where x is contiguous), so the engine reads a view as it reads a file, in place.
class ViewReader final : public io::VolumeReader {
public:
    explicit ViewReader(const VolumeView& view) : mView(view) {
        mInfo.geometry.dims = view.dims;
        mInfo.geometry.spacingMm = view.spacingMm;
        mInfo.geometry.originMm = view.originMm;
        mInfo.type = view.type;
        mInfo.sourcePath = view.name;
        mInfo.format = "memory";
        const auto size = static_cast<Index>(scalarSize(view.type));
        mStrides = view.stridesBytes;
        if (mStrides == Index3{0, 0, 0}) mStrides = {size, size * view.dims.x, size * view.dims.x * view.dims.y};
    }

    void readBox(const Box& box, void* out) override {
        if (box.empty() || !mInfo.geometry.vertexBox().contains(box))
            throw ValueError(mInfo.sourcePath + ": box outside the volume");
        const std::size_t size = scalarSize(mInfo.type);
        const auto* base = static_cast<const std::byte*>(mView.data);
        auto* dst = static_cast<std::byte*>(out);
        const Index nx = box.hi.x - box.lo.x;
        for (Index z = box.lo.z; z < box.hi.z; ++z)
            for (Index y = box.lo.y; y < box.hi.y; ++y) {
                const std::byte* src = base + box.lo.x * mStrides.x + y * mStrides.y + z * mStrides.z;
                if (mStrides.x == static_cast<Index>(size)) {
                    std::memcpy(dst, src, static_cast<std::size_t>(nx) * size);
                    dst += static_cast<std::size_t>(nx) * size;
                } else {
                    for (Index x = 0; x < nx; ++x, dst += size) std::memcpy(dst, src + x * mStrides.x, size);
                }
            }
        mBytesRead += static_cast<std::uint64_t>(box.count()) * size;
        checkSamples(box, out, mInfo.sourcePath);  // finite samples only, as every reader
    }

private:
    const VolumeView& mView;
    Index3 mStrides;
};

void checkView(const VolumeView& v) {
    if (!v.data) throw ValueError(v.name + ": the view has no samples (data is null)");
    if (v.dims.x < 2 || v.dims.y < 2 || v.dims.z < 2)
        throw ValueError(v.name + ": needs at least 2 samples per axis, got " + std::to_string(v.dims.x) +
                         "x" + std::to_string(v.dims.y) + "x" + std::to_string(v.dims.z));
    const Index3& s = v.stridesBytes;
    if (s != Index3{0, 0, 0} && (s.x == 0 || s.y == 0 || s.z == 0))
        throw ValueError(v.name + ": strides must be all 0 (contiguous) or all non-zero");
    io::VolumeInfo info;
    info.geometry = {v.dims, v.spacingMm, v.originMm};
    info.sourcePath = v.name;
    io::checkGeometry(info);
}

/// Throws Cancelled when the interrupter asks to stop, between passes.
void stopIfInterrupted(Interrupter* interrupter, const char* after) {
    if (interrupter && interrupter->wasInterrupted(1.0))
        throw Cancelled(std::string("run cancelled after ") + after);
}

/// The run policy of runJob (job.hpp) for a view read through `open`: the isovalue, the
/// sample planes' minimum gradient, smoothing and z resampling, then the parameters checked.
struct Policy {
    IsovalueChoice isovalue;
    VolumeStats stats;
    bool statsPass = false;
    double resampleZFactor = 1.0;
    Parameters params;
};

using Opener = std::function<std::unique_ptr<io::VolumeReader>()>;

Policy choosePolicy(const io::VolumeInfo& input, const Options& options, int threads, const Opener& open,
                    Interrupter* interrupter) {
    constexpr double kInf = std::numeric_limits<double>::infinity();
    Policy p;
    const GridGeometry& geom = input.geometry;
    const std::string& name = input.sourcePath;
    // ISO-50 needs the histogram; an isovalue given (or in the file's header) does not.
    p.statsPass = !options.isovalue && !input.isovalueHint;
    // Formats read by offset take the passes on every thread, each with its own reader (as
    // runJob does); forward-only ones (compressed) one reader, in order.
    const bool byOffset = input.format == "memory" || input.format == "nrrd" || input.format == "raw" ||
                          input.format == "vgi";
    if (p.statsPass) {
        const std::uint64_t planeBytes = static_cast<std::uint64_t>(geom.dims.x * geom.dims.y) * scalarSize(input.type);
        const Index slabPlanes = static_cast<Index>(std::max<std::uint64_t>(1, (2u << 20) / planeBytes));
        std::uint64_t bytes = 0;
        p.stats = byOffset ? computeStatsParallel(open, slabPlanes, 256, true, bytes)
                           : computeStats(*open(), slabPlanes);
        stopIfInterrupted(interrupter, "the statistics pass");
    }
    p.isovalue = p.statsPass ? chooseIsovalue(name, input.isovalueHint, options.isovalue, p.stats.minValue,
                                              p.stats.maxValue, p.stats.iso50)
                             : chooseIsovalue(name, input.isovalueHint, options.isovalue, -kInf, kInf, 0.0);
    const bool mayResample = options.method.resampleZ && io::isotropicZFactor(geom) > 1.0;
    std::optional<SampledPlanes> sample;
    if (!options.minGradient || !options.smoothSigmaVoxels || mayResample) {
        std::uint64_t bytes = 0;
        sample = samplePlanes(open, byOffset && threads > 1, p.isovalue.value, bytes);
        stopIfInterrupted(interrupter, "the sample planes");
    }
    if (mayResample) p.resampleZFactor = chooseResampleZ(geom, *sample);
    // The grid worked on: the minimum gradient is in value/mm of its central differences.
    io::VolumeInfo info = input;
    if (p.resampleZFactor > 1.0) info = io::resampledZInfo(info, p.resampleZFactor);
    p.params = options.method;
    p.params.features.smoothVertices = options.vertices;
    p.params.isovalue = p.isovalue.value;
    p.params.minGradient = options.minGradient ? *options.minGradient
                                               : defaultMinGradient(sample->minValue, sample->maxValue, info.geometry);
    p.params.smoothSigmaVoxels = options.smoothSigmaVoxels ? *options.smoothSigmaVoxels : chooseSmoothing(*sample, p.resampleZFactor);
    p.params.threads = threads;
    validateParameters(p.params);
    return p;
}

/// The run on the volume that `openInput` opens (afresh for each pass).
Features run(const Opener& openInput, const Options& options, int threads, Interrupter* interrupter) {
    using Clock = std::chrono::steady_clock;
    const auto start = Clock::now();
    double resampleFactor = 1.0;
    auto open = [&]() -> std::unique_ptr<io::VolumeReader> {
        std::unique_ptr<io::VolumeReader> r = openInput();
        const io::ZSharpen sharpen{options.method.sharpenZSigma, options.method.sharpenZAmount};
        return resampleFactor > 1.0 ? io::resampleZ(std::move(r), resampleFactor, sharpen) : std::move(r);
    };
    const io::VolumeInfo input = openInput()->info();
    if (input.geometry.dims.x < 2 || input.geometry.dims.y < 2 || input.geometry.dims.z < 2)
        throw FormatError(input.sourcePath + ": needs at least 2 samples per axis");
    const Policy policy = choosePolicy(input, options, threads, open, interrupter);
    resampleFactor = policy.resampleZFactor;
    const double statsSeconds = std::chrono::duration<double>(Clock::now() - start).count();

    std::unique_ptr<io::VolumeReader> reader = open();
    if (policy.statsPass) reader->skipSampleCheck();  // every sample was checked by that pass
    StreamOptions stream;
    stream.memoryLimitBytes = options.memoryLimitBytes;
    stream.interrupter = interrupter;
    stream.findValueRange = !policy.statsPass;
    chooseBrick(reader->info(), policy.params, stream);  // fails before the pass if memory is short

    Features f;
    StreamSinks sinks;
    if (options.vertices)
        sinks.vertices = [&](const std::vector<IsoVertex>& v) { f.vertices.insert(f.vertices.end(), v.begin(), v.end()); };
    StreamResult r = runStreaming(*reader, policy.params, stream, sinks);
    f.valueRange = policy.statsPass ? std::pair{policy.stats.minValue, policy.stats.maxValue} : r.valueRange.value();
    if (!policy.statsPass)  // the check the statistics pass would have made
        chooseIsovalue(input.sourcePath, input.isovalueHint, options.isovalue, f.valueRange.first,
                       f.valueRange.second, 0.0);
    f.features = std::move(r.features);
    f.counts = r.counts;
    f.nearIsosurface = r.nearIsosurface;
    f.isovalue = policy.isovalue.value;
    f.isovalueSource = policy.isovalue.source;
    f.minGradient = policy.params.minGradient;
    f.smoothSigmaVoxels = policy.params.smoothSigmaVoxels;
    f.grid = reader->info().geometry;
    f.resampleZFactor = policy.resampleZFactor;
    f.threads = threads;
    f.stageSeconds = std::move(r.stageSeconds);
    f.stageSeconds["stats"] = statsSeconds;
    f.stageSeconds["total"] = std::chrono::duration<double>(Clock::now() - start).count();
    return f;
}

}  // namespace

Features findFeatures(const Opener& open, const Options& options, Interrupter* interrupter) {
    validateParameters(options.method);
    const int threads = workerThreads(options.method.threads);
    oneapi::tbb::task_arena arena(threads);
    Features f;
    arena.execute([&] { f = run(open, options, threads, interrupter); });
    return f;
}

Features findFeatures(const VolumeView& volume, const Options& options, Interrupter* interrupter) {
    checkView(volume);
    return findFeatures([&volume] { return std::make_unique<ViewReader>(volume); }, options, interrupter);
}

Features findFeatures(const std::string& path, const Options& options, Interrupter* interrupter) {
    return findFeatures([&path] { return io::openVolume(path); }, options, interrupter);
}

}  // namespace sharpct
