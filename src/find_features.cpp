#include "sharpct/sharpct.hpp"

#include "sharpct/detail/run_plan.hpp"
#include "sharpct/io/reader.hpp"
#include "sharpct/policy.hpp"
#include "sharpct/stream.hpp"

#include <oneapi/tbb/task_arena.h>

#include <chrono>
#include <cstring>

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

using Opener = detail::VolumeOpener;

/// The run on the volume that `openInput` opens (afresh for each pass): the plan of
/// `sharpct run` (detail/run_plan.hpp), then the streaming engine into memory.
Features run(const Opener& openInput, const Options& options, int threads, Interrupter* interrupter) {
    using Clock = std::chrono::steady_clock;
    const auto start = Clock::now();
    detail::RunRequest rq;
    rq.isovalue = options.isovalue;
    rq.minGradient = options.minGradient;
    rq.smoothSigmaVoxels = options.smoothSigmaVoxels;
    rq.params = options.method;
    rq.params.features.smoothVertices = options.vertices;
    rq.threads = threads;
    rq.interrupter = interrupter;
    const detail::RunPlan plan = detail::prepareRun(openInput, rq);

    std::unique_ptr<io::VolumeReader> reader = plan.openMainPass();
    StreamOptions stream;
    stream.memoryLimitBytes = options.memoryLimitBytes;
    stream.interrupter = interrupter;
    stream.findValueRange = !plan.statsPass;
    chooseBrick(reader->info(), plan.params, stream);  // fails before the pass if memory is short

    Features f;
    StreamSinks sinks;
    if (options.vertices)
        sinks.vertices = [&](const IsoVertex* v, std::size_t n) { f.vertices.insert(f.vertices.end(), v, v + n); };
    StreamResult r = runStreaming(*reader, plan.params, stream, sinks);
    f.valueRange = plan.statsPass ? std::pair{plan.stats.minValue, plan.stats.maxValue} : r.valueRange.value();
    if (!plan.statsPass) plan.checkIsovalueInRange(f.valueRange);
    f.features = std::move(r.features);
    f.counts = r.counts;
    f.nearIsosurface = r.nearIsosurface;
    f.isovalue = plan.isovalue.value;
    f.isovalueSource = plan.isovalue.source;
    f.minGradient = plan.params.minGradient;
    f.smoothSigmaVoxels = plan.params.smoothSigmaVoxels;
    f.grid = reader->info().geometry;
    f.resampleZFactor = plan.resampleZFactor;
    f.threads = threads;
    f.stageSeconds = std::move(r.stageSeconds);
    f.stageSeconds["stats"] = plan.statsSeconds;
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
