#include "sharpct/job.hpp"

#include "sharpct/detail/engine_hooks.hpp"
#include "sharpct/detail/run_plan.hpp"
#include "sharpct/io/gradients_h5.hpp"
#include "sharpct/io/memory_reader.hpp"
#include "sharpct/io/output_set.hpp"
#include "sharpct/io/plane_window.hpp"
#include "sharpct/io/ply.hpp"
#include "sharpct/io/vtp_writer.hpp"
#include "sharpct/shard.hpp"
#include "sharpct/stats.hpp"
#include "sharpct/synth.hpp"
#include "sharpct/version.hpp"

#include <oneapi/tbb/task_arena.h>

#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <fstream>
#include <sstream>

namespace sharpct {

namespace {

nlohmann::json toJson(const Vec3d& v) { return {v[0], v[1], v[2]}; }
nlohmann::json toJson(const Index3& v) { return {v.x, v.y, v.z}; }

nlohmann::json parametersJson(const Parameters& p, double minGradient) {
    return {{"isovalue", p.isovalue},
            {"min_gradient", minGradient},
            {"alpha1_deg", p.reliable.alpha1Deg},
            {"alpha2_deg", p.reliable.alpha2Deg},
            {"tangent_angle_deg", p.reliable.tangentAngleDeg},
            {"extend_iterations", p.reliable.extendIterations},
            {"region_radius", p.features.select.regionRadius},
            {"cube_scale", p.features.select.cubeScale},
            {"eigen_threshold", p.features.eigenThreshold},
            {"far_limit_cubes", p.features.farLimitCubes},
            {"sparsify_order", p.sparsify.cornersFirst ? "corners-first" : "distance"},
            {"smooth_sigma_voxels", toJson(p.smoothSigmaVoxels)},
            {"resample_z", p.resampleZ ? "auto" : "off"},
            {"sharpen_z", {p.sharpenZSigma, p.sharpenZAmount}},
            {"reliability", p.reliable.model == ReliabilityModel::Curvature ? "curvature" : "paper"},
            {"curvature_radius_voxels", p.reliable.curvatureRadiusVoxels},
            {"alpha0_deg", p.reliable.alpha0Deg},
            {"curvature_steps", p.reliable.curvatureSteps},
            {"component_near_surface", p.features.select.componentNearSurface},
            {"crossing_anchors", p.features.crossingAnchors},
            {"plane_weight_radius_voxels", p.features.planeWeightRadiusVoxels},
            {"edge_gap_deg", p.features.edgeGapDeg},
            {"edge_gap_spread", p.features.edgeGapSpreadFactor},
            {"edge_turn_ratio", p.features.edgeTurnRatio},
            {"corner_threshold", p.features.cornerThreshold},
            {"sparsify_distance_voxels", p.sparsify.minDistanceVoxels}};
}

}  // namespace

Volume loadVolume(const std::string& spec, const io::RawOptions& raw) {
    const std::unique_ptr<io::VolumeReader> reader = io::openVolume(spec, raw);
    return io::readWholeVolume(*reader);
}

nlohmann::json directionsJson(const GridGeometry& geometry) {
    nlohmann::json j = nlohmann::json::array();
    for (const Vec3d& u : geometry.directions) j.push_back(toJson(u));
    return j;
}

Diagnosis diagnose(const NearIsosurfaceCounts& counts, const Parameters& params,
                   const std::optional<SampledPlanes>& sample) {
    Diagnosis d;
    if (counts.vertices == 0) return d;  // no isosurface: the summary's counts say so
    d.reliableShare = static_cast<double>(counts.reliable) / static_cast<double>(counts.vertices);
    if (sample) {
        d.noiseSigma = sample->noiseSigma;
        if (sample->isosurfaceStep > 0.0) d.noiseVoxels = sample->noiseSigma / sample->isosurfaceStep;
    }
    d.fewReliable = d.reliableShare < kFewReliableShare;
    if (!d.fewReliable) return d;
    const Vec3d& sigma = params.smoothSigmaVoxels;
    const double smoothing = std::max({sigma[0], sigma[1], sigma[2]});
    std::ostringstream suggest;
    if (params.reliable.model == ReliabilityModel::Paper) {
        suggest << "the defaults (configs/default.ini): the paper's FINDRELIABLE needs gradients "
                   "nearly free of noise and blur";
    } else if (smoothing == 0.0) {
        suggest << "--smooth 0.8";
    } else {
        suggest.precision(2);
        suggest << "--smooth " << smoothing + 0.5 << " --alpha0 " << params.reliable.alpha0Deg + 2.0;
    }
    d.suggestion = suggest.str();
    std::ostringstream m;
    m.precision(3);
    m << "only " << 100.0 * d.reliableShare << " % of the isosurface's vertices have reliable gradients";
    if (sample) m << " (noise " << d.noiseSigma << ", moving the isosurface by " << d.noiseVoxels << " voxel)";
    m << ": sharp features will be sparse or missing; try " << d.suggestion;
    d.message = m.str();
    return d;
}

std::string utcTimestamp() {
    const std::time_t now = std::time(nullptr);
    std::tm utc{};
    gmtime_r(&now, &utc);
    char stamp[32];
    std::strftime(stamp, sizeof stamp, "%Y-%m-%dT%H:%M:%SZ", &utc);
    return stamp;
}

std::uint64_t peakRssBytes() {
    struct rusage u {};
    getrusage(RUSAGE_SELF, &u);
    return static_cast<std::uint64_t>(u.ru_maxrss) * 1024u;
}

namespace {

/// Where the samples come from: a file (opened once per pass, so forward-only formats can be
/// read again from the start) or the built-in demo volume in memory.
class Source {
public:
    explicit Source(const JobOptions& o) : mOptions(o) {
        if (o.input.empty()) {
            mDemo = synthesize(defaultSynthSpec(kDemoVolume)).scalar;
            mDemo.sourcePath = std::string("builtin:") + kDemoVolume;
        }
    }
    std::unique_ptr<io::VolumeReader> open() const {
        std::unique_ptr<io::VolumeReader> r;
        if (mOptions.input.empty()) r = std::make_unique<io::MemoryReader>(mDemo);
        else
            r = io::openVolume(mOptions.input, mOptions.raw, mOptions.spacingMm,
                               mOptions.originMm);
        if (mOptions.spacingMm) r->overrideSpacing(*mOptions.spacingMm);  // the demo's too
        if (mOptions.originMm) r->overrideOrigin(*mOptions.originMm);
        return r;
    }
    std::string name() const {
        return mOptions.input.empty() ? mDemo.sourcePath : mOptions.input;
    }

private:
    const JobOptions& mOptions;
    Volume mDemo;
};

/// Where a summary comes from: the version, the command line (if the caller gave one) and
/// when it was made (UTC, ISO 8601).
void recordProvenance(nlohmann::json& j, const JobOptions& options) {
    j["sharpct_version"] = version();
    if (!options.commandLine.empty()) j["command_line"] = options.commandLine;
    j["created"] = utcTimestamp();
}

/// Tells the job's interrupter that `phase` begins.
void startPhase(const JobOptions& options, const char* phase) {
    if (options.stream.interrupter) options.stream.interrupter->start(phase);
}

/// Throws Cancelled when the job's interrupter asks to stop, between passes.
void stopIfInterrupted(const JobOptions& options, const char* after) {
    Interrupter* i = options.stream.interrupter;
    if (i && i->wasInterrupted(1.0)) throw Cancelled(std::string("run cancelled after ") + after);
}

/// Every file a run may leave in its folder; summary.json, written last, is the record that
/// the files beside it are complete and of that run (io/output_set.hpp).
void claimOutputs(io::OutputSet& outputs, bool part = false) {
    if (part)
        outputs.setRecord("part.json", {"candidates.bin", "vertices.ply", "gradients.h5", "part.json"});
    else
        outputs.setRecord("summary.json", {"features.ply", "vertices.ply", "mesh.ply", "mesh.stl",
                                           "mesh.vtp", "features.vtp", "vertices.vtp", "gradients.h5",
                                           "summary.json"});
    outputs.claimExistingFolder();
}

/// summary.json, under a temporary name like every output.
void writeSummary(io::OutputSet& outputs, const nlohmann::json& summary,
                  const char* name = "summary.json") {
    const std::filesystem::path tmp = outputs.add(name);
    std::ofstream out(tmp);
    out << summary.dump(2) << "\n";
    out.close();
    if (!out) throw IoError(io::publicPath(tmp).string() + ": cannot write summary");
}

/// The outputs besides features.ply that a run's options ask for, as part.json lists them.
nlohmann::json partOutputs(const JobOptions& options) {
    nlohmann::json list = nlohmann::json::array();
    if (options.writeVertices) list.push_back("vertices.ply");
    if (options.writeGradients) list.push_back("gradients.h5");
    return list;
}

/// How a run's gradients.h5 is stored, as summary.json and part.json record it; null without one.
nlohmann::json gradientsRecord(const JobOptions& options, const io::GradientCompression& compression) {
    if (!options.writeGradients) return nullptr;
    return {{"compression", io::toString(compression)}};
}

/// A resumed run is the run of its checkpoint: same input file, version, grid, parameters and
/// outputs. Throws ValueError naming the checkpoint and what differs, before any work.
void checkSameRunAs(const nlohmann::json& checkpoint, const std::string& input, const nlohmann::json& identity,
                    const GridGeometry& grid, const nlohmann::json& parameters, const JobOptions& options,
                    const io::GradientCompression& compression) {
    const auto same = [&](const nlohmann::json& theirs, const nlohmann::json& ours, const char* what) {
        if (theirs != ours)
            throw ValueError(checkpointDir(options.outputDir).string() + ": a checkpoint of another " + what + " (" +
                             theirs.dump() + ", this run " + ours.dump() +
                             "): run without --resume to start afresh (it replaces the checkpoint)");
    };
    same(checkpoint["sharpct_version"], version(), "sharpct version");
    same(checkpoint["input"], input, "input");
    same(checkpoint["part"]["input_identity"], identity, "input file (size or time)");
    same(checkpoint["grid"]["dims"], toJson(grid.dims), "grid");
    same(checkpoint["parameters"], parameters, "parameter set");
    same(checkpoint["outputs"], partOutputs(options), "set of outputs");
    same(checkpoint.value("gradients", nlohmann::json()), gradientsRecord(options, compression), "gradients.h5 storage");
}

/// A stopped whole run's files so far (closed, under temporary names in `outputs`) become the
/// first part of a new checkpoint of `outputDir`, with `record` as its part.json.
void keepAsCheckpoint(io::OutputSet& outputs, const std::filesystem::path& outputDir, const nlohmann::json& record) {
    const std::filesystem::path dir = checkpointDir(outputDir);
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);  // an earlier checkpoint of this folder
    io::OutputSet part(dir / "part-1");
    claimOutputs(part, true);
    for (const char* name : {"candidates.bin", "vertices.ply", "gradients.h5"}) {
        const std::filesystem::path from = outputs.tempPath(name);
        if (from.empty()) continue;
        const std::filesystem::path to = part.add(name);
        std::filesystem::rename(from, to, ec);
        if (ec) throw IoError(io::publicPath(to).string() + ": cannot keep it for the checkpoint: " + ec.message());
    }
    writeSummary(part, record, "part.json");
    part.commit();
}

}  // namespace

namespace {

/// A run that makes a part of a checkpoint's chain (runResume): planes from `from` to the end
/// of the grid, into options.outputDir as a part folder, checked against `checkpoint` (the
/// chain's first part.json) before any work.
struct PartRun {
    Index from = 0;
    nlohmann::json checkpoint;
};

JobReport runJobInArena(const JobOptions& options, int threads, const detail::EngineHooks& hooks,
                        const PartRun* partRun = nullptr);
JobReport runSinglePassInArena(const JobOptions& options, int threads);
JobReport runResume(const JobOptions& options, int threads, const detail::EngineHooks& hooks);
}  // namespace

std::filesystem::path checkpointDir(const std::filesystem::path& outputDir) {
    return outputDir / ".sharpct-checkpoint";
}

JobReport runJob(const JobOptions& options) { return detail::runJob(options, {}); }

JobReport detail::runJob(const JobOptions& options, const EngineHooks& hooks) {
    validateParameters(options.params);
    const int threads = workerThreads(options.params.threads);
    if (options.params.threads > threads && options.log)
        options.log("sharpct: --threads " + std::to_string(options.params.threads) +
                    ": this machine runs " + std::to_string(threads) + " at most; using " +
                    std::to_string(threads));
    oneapi::tbb::task_arena arena(threads);
    JobReport report;
    arena.execute([&] {
        report = hooks.singlePass ? runSinglePassInArena(options, threads)
                 : options.resume ? runResume(options, threads, hooks)
                                  : runJobInArena(options, threads, hooks);
    });
    return report;
}

namespace {

/// One run (runJob's work in its arena), in the order it happens: the choices (statistics,
/// isovalue, sample planes, parameters: detail::prepareRun), the engine's plan (columns, a
/// shard's window), the pass and
/// its files (in-core or streaming), features.ply, the summary, then the commit (or the
/// part folder, or the checkpoint of a stop). Everything that can fail on bad input happens
/// before the first output file exists: the header is validated on open, the samples
/// (NaN/Inf, truncation) by the statistics pass; without that pass they fail in the main
/// pass, whose outputs stay temporary.
class Job {
public:
    using Clock = std::chrono::steady_clock;

    Job(const JobOptions& options, int threads, const detail::EngineHooks& hooks, const PartRun* partRun)
        : mOptions(options), mThreads(threads), mHooks(hooks), mPartRun(partRun), mSource(options),
          mInputName(mSource.name()), mOutputs(options.outputDir) {}

    JobReport run() {
        checkOptions();
        prepare();
        plan();
        claimOutputs(mOutputs, isPart());
        if (mOptions.writeMesh)
            mMesh = std::make_unique<io::MeshWriter>(mOutputs.add(io::meshFileName(mOptions.meshFormat)),
                                                     mOptions.meshFormat, geom(), "sharpct surface mesh");
        if (mOptions.inCore) passInCore();
        else passStreaming();
        writeFeatures();
        return finish(summary());
    }

private:
    const GridGeometry& geom() const { return mPlan.info.geometry; }
    const Parameters& params() const { return mPlan.params; }
    bool isPart() const { return mOptions.shard || mPartRun; }  // writes a part folder, not outputs
    static double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }
    void log(const std::string& s) const {
        if (mOptions.log) mOptions.log(s);
    }

    void checkOptions() const {
        const char* partOf = mOptions.shard ? "--shard" : mPartRun ? "--resume" : nullptr;
        if (partOf && mOptions.inCore) throw ValueError(std::string(partOf) + " streams: drop --in-core");
        if (partOf && (mOptions.writeMesh || mOptions.writeVtp))
            throw ValueError(std::string(partOf) +
                             ": mesh and VTP files are made by a single run only (not by a merge yet)");
    }

    /// The run's plan (detail/run_plan.hpp) for this run's outputs, and the line that says
    /// what the run does.
    void prepare() {
        detail::RunRequest rq;
        rq.name = mInputName;
        rq.isovalue = mOptions.isovalue;
        rq.minGradient = mOptions.minGradient;
        rq.smoothSigmaVoxels = mOptions.smoothSigmaVoxels;
        rq.params = mOptions.params;
        rq.params.bandLimited = !mOptions.writeGradients;  // gradients.h5 holds every vertex's marks
        // Vertices and mesh need every active cube's vertex; else only sharp ones are written.
        rq.params.features.smoothVertices = mOptions.writeVertices || mOptions.writeMesh;
        rq.params.features.solveSmoothVertices = mOptions.writeVertices;  // the mesh needs no smooth solve
        rq.params.features.meshComponents = mOptions.writeMesh;
        rq.threads = mThreads;
        rq.inCore = mOptions.inCore;
        rq.interrupter = mOptions.stream.interrupter;
        mPlan = detail::prepareRun([this] { return mSource.open(); }, rq);
        mCompression = mOptions.gradientsCompression ? *mOptions.gradientsCompression
                                                     : chooseGradientCompression(mPlan.sample);
        mValueRange = {mPlan.stats.minValue, mPlan.stats.maxValue};
        mBytesRead = mPlan.bytesRead;
        std::ostringstream s;
        s.precision(10);
        const Index3& in = mPlan.input.geometry.dims;
        s << "sharpct: " << mInputName << ": " << in.x << "x" << in.y << "x" << in.z << " "
          << scalarTypeName(mPlan.input.type);
        if (geom().dims.z != in.z) s << ", resampled along z to " << geom().dims.z << " planes";
        s << ", isovalue " << mPlan.isovalue.value << " (" << mPlan.isovalue.source << "), "
          << (mOptions.inCore ? "in-core" : "streaming") << ", " << mThreads << (mThreads == 1 ? " thread" : " threads");
        log(s.str());
    }

    /// The engine's options: columns where the whole cross-section does not fit the memory
    /// limit (or as asked), a part's planes read with the halo their results depend on.
    void plan() {
        mStream = mOptions.stream;
        if (mOptions.writeGradients) mStream.gradients = mCompression;
        mStream.findValueRange = !mPlan.statsPass;
        mColumns = mOptions.columns;
        if (!mOptions.inCore && mColumns.x <= 0) mColumns = chooseColumns(mPlan.info, params(), mStream);
        if (!mOptions.inCore && mColumns.x <= 0) chooseBrick(mPlan.info, params(), mStream);  // fails before any output
        mOwn = mWindow = {0, geom().dims.z};
        if (isPart()) {
            mOwn = mOptions.shard ? shardPlanes(geom().dims.z, *mOptions.shard)
                                  : std::pair(mPartRun->from, geom().dims.z);
            const Index halo = streamHaloPlanes(params());
            mWindow = {std::max<Index>(0, mOwn.first - halo), std::min<Index>(geom().dims.z, mOwn.second + halo)};
            mStream.ownedPlanes = std::pair(mOwn.first - mWindow.first, mOwn.second - mWindow.first);
            mStream.candidatesOnly = true;
        }
        mStream.resumable = mOptions.resumable && !mOptions.shard && !mOptions.inCore && !mOptions.writeMesh &&
                            !mOptions.writeVtp && mColumns.x <= 0;
        if (mPartRun)
            checkSameRunAs(mPartRun->checkpoint, mInputName, detail::inputIdentity(mOptions.input), geom(),
                           parametersJson(params(), params().minGradient), mOptions, mCompression);
    }

    void passInCore() {
        startPhase(mOptions, "in-core pipeline");
        mResult = runInCore(mPlan.volume, params());
        stopIfInterrupted(mOptions, "the in-core pipeline");
        mStageSeconds = mResult.stageSeconds;
        const auto t0 = Clock::now();
        const std::vector<IsoVertex>& v = mResult.vertices;
        if (mOptions.writeVertices) {
            io::PlyPointWriter ply(mOutputs.add("vertices.ply"), "sharpct isosurface vertices");
            ply.write(v.data(), v.size());
            ply.close();
        }
        if (mOptions.writeVertices && mOptions.writeVtp) {
            io::VtpWriter vtp(mOutputs.add("vertices.vtp"), io::VtpWriter::Kind::Points);
            vtp.writePoints(v.data(), v.size());
            vtp.close();
        }
        if (mMesh) mMesh->write(v.data(), v.size());
        if (mOptions.writeGradients) {
            io::GradientH5Writer h5(mOutputs.add("gradients.h5"), geom(), mCompression);
            h5.writeBox(geom().vertexBox(), mResult.gradients.gradient.data()->data(), mResult.reliable.data());
            h5.close();
        }
        mWriteSeconds = since(t0);
    }

    /// A reader of the grid worked on for the main pass: fresh (forward-only formats restart
    /// from the top), unchecked after the statistics pass checked every sample, a part's window.
    std::unique_ptr<io::VolumeReader> mainReader() const {
        std::unique_ptr<io::VolumeReader> in = mPlan.openMainPass();
        return isPart() ? io::planeWindow(std::move(in), mWindow.first, mWindow.second) : std::move(in);
    }

    void passStreaming() {
        std::unique_ptr<io::PlyPointWriter> vertices;
        std::unique_ptr<io::VtpWriter> verticesVtp;
        std::unique_ptr<io::GradientH5Writer> gradients;
        if (mOptions.writeVertices)
            vertices = std::make_unique<io::PlyPointWriter>(mOutputs.add("vertices.ply"), "sharpct isosurface vertices");
        if (mOptions.writeVertices && mOptions.writeVtp)
            verticesVtp = std::make_unique<io::VtpWriter>(mOutputs.add("vertices.vtp"), io::VtpWriter::Kind::Points);
        // A part's gradients.h5 holds its planes, in the grid frame (the merge turns them into
        // the world's as one run does).
        GridGeometry partGeom = geom();
        partGeom.dims.z = mOwn.second - mOwn.first;
        partGeom.directions = GridGeometry().directions;
        if (mOptions.writeGradients)
            gradients = std::make_unique<io::GradientH5Writer>(mOutputs.add("gradients.h5"), isPart() ? partGeom : geom(),
                                                               mCompression);
        StreamSinks sinks;
        if (vertices || mMesh)
            sinks.vertices = [&](const IsoVertex* v, std::size_t n) {
                const auto w0 = Clock::now();
                if (vertices) vertices->write(v, n);
                if (verticesVtp) verticesVtp->writePoints(v, n);
                if (mMesh) mMesh->write(v, n);
                mWriteSeconds += since(w0);
            };
        if (gradients)
            sinks.gradients = [&](const Box& b, const float* g, const std::uint8_t* m) {
                const auto w0 = Clock::now();
                const Index3 shift{0, 0, mOwn.first};  // 0 for a whole run
                gradients->writeBox({b.lo - shift, b.hi - shift}, g, m);
                mGradientWriteSeconds += since(w0);
            };
        std::unique_ptr<io::VolumeReader> reader;
        try {
            if (mColumns.x > 0) {
                mStreamed = detail::runStreamingColumns([this] { return mainReader(); }, params(), mStream, sinks,
                                                        mColumns, mOutputs.dir().string(), mHooks);
            } else {
                reader = mainReader();
                mStreamed = detail::runStreaming(*reader, params(), mStream, sinks, mHooks);
            }
        } catch (StreamStopped& stop) {  // a checkpoint: what is done is kept (finish)
            mStoppedAt = stop.donePlane;
            mStopMessage = stop.what();
            mStreamed = std::move(stop.partial);
        }
        mBytesRead += reader ? reader->bytesRead() : mStreamed.bytesRead;
        const auto t0 = Clock::now();
        if (vertices) vertices->close();
        if (verticesVtp) verticesVtp->close();
        if (gradients) gradients->close();
        mWriteSeconds += since(t0);
        mStageSeconds = mStreamed.stageSeconds;
        mResult.features = std::move(mStreamed.features);
        mResult.counts = mStreamed.counts;
        mResult.nearIsosurface = mStreamed.nearIsosurface;
        if (!mPlan.statsPass && !isPart() && !mStoppedAt) {  // the check the statistics pass would have made
            mValueRange = mStreamed.valueRange.value();
            mPlan.checkIsovalueInRange(mValueRange);
        }
    }

    /// features.ply (features.vtp), or a part's sharp candidates for its merge to sparsify.
    void writeFeatures() {
        startPhase(mOptions, "writing outputs");
        const auto t0 = Clock::now();
        if (mMesh) mMesh->close();
        const std::vector<IsoVertex>& f = mResult.features;
        if (isPart() || mStoppedAt) {
            detail::writeCandidates(mOutputs.add("candidates.bin"), f);
        } else {
            io::PlyPointWriter ply(mOutputs.add("features.ply"), "sharpct sparse sharp features");
            ply.write(f.data(), f.size());
            ply.close();
        }
        if (mOptions.writeVtp) {
            io::VtpWriter vtp(mOutputs.add("features.vtp"), io::VtpWriter::Kind::Points);
            vtp.writePoints(f.data(), f.size());
            vtp.close();
        }
        mWriteSeconds += since(t0);
    }

    /// The input and the grid worked on, the choices made and the parameters.
    void describeInput(nlohmann::json& j) const {
        j["input"] = mInputName;
        j["input_format"] = mPlan.info.format;
        const GridGeometry& in = mPlan.input.geometry;
        j["dims"] = toJson(in.dims);
        j["spacing"] = toJson(in.spacingMm);
        j["origin"] = toJson(in.originMm);
        // World positions (features.ply, vertices.ply, gradients.h5) are origin + D (index * spacing).
        j["units"] = "mm";
        j["directions"] = directionsJson(in);
        j["dtype"] = scalarTypeName(mPlan.input.type);
        // The grid the run worked on, which cube indices (and gradients.h5) refer to.
        j["grid"] = {{"dims", toJson(geom().dims)},
                     {"spacing", toJson(geom().spacingMm)},
                     {"resample_z_factor", mPlan.resampleZFactor},
                     {"dtype", scalarTypeName(mPlan.info.type)}};
        j["value_range"] = {mValueRange.first, mValueRange.second};
        j["isovalue"] = mPlan.isovalue.value;
        j["isovalue_source"] = mPlan.isovalue.source;
        j["parameters"] = parametersJson(params(), params().minGradient);
        j["smoothing"] = {{"sigma_voxels", toJson(params().smoothSigmaVoxels)},
                          {"source", mOptions.smoothSigmaVoxels ? "option" : "auto"}};
        const std::optional<SampledPlanes>& sample = mPlan.sample;
        if (sample && sample->profilePoints > 0) {
            j["smoothing"]["profile_curvature"] = sample->profileCurvature;
            j["smoothing"]["profile_points"] = sample->profilePoints;
        }
        if (sample && sample->blurPoints > 0)  // what the z sharpening's amount came from
            j["slice_blur"] = {{"sigma_xy_mm", sample->blurSigmaXY},
                               {"sigma_z_mm", sample->blurSigmaZ},
                               {"points", sample->blurPoints}};
        if (sample && !mOptions.minGradient)  // where the default minimum gradient came from
            j["min_gradient_sample"] = {{"planes", rangeSamplePlanes(geom().dims.z).size()},
                                        {"range", {sample->minValue, sample->maxValue}}};
    }

    /// The diagnosis (said on stderr too when few gradients are reliable) and the counts.
    void describeResults(nlohmann::json& j) const {
        const Diagnosis d = diagnose(mResult.nearIsosurface, params(), mPlan.sample);
        j["diagnosis"] = {{"reliable_share", d.reliableShare}, {"few_reliable", d.fewReliable}};
        if (mPlan.sample && mPlan.sample->profilePoints > 0) {
            j["diagnosis"]["noise_sigma"] = d.noiseSigma;
            j["diagnosis"]["noise_voxels"] = d.noiseVoxels;
        }
        if (d.fewReliable) {
            j["diagnosis"]["suggestion"] = d.suggestion;
            j["diagnosis"]["message"] = d.message;
            log("sharpct: warning: " + mInputName + ": " + d.message);
        }
        Index edges = 0, corners = 0;
        for (const IsoVertex& v : mResult.features) (v.type == VertexType::Corner ? corners : edges) += 1;
        const NearIsosurfaceCounts& near = mResult.nearIsosurface;
        const FeatureCounts& c = mResult.counts;
        j["counts"] = {{"voxels", geom().vertexCount()},
                       {"near_isosurface_vertices", near.vertices},
                       {"near_isosurface_gradients_defined", near.gradientsDefined},
                       {"near_isosurface_findreliable", near.findReliable},
                       {"near_isosurface_reliable", near.reliable},
                       {"active_cubes", c.activeCubes},
                       {"vertices_smooth", c.smooth},
                       {"vertices_edge", c.edge},
                       {"vertices_corner", c.corner},
                       {"fallback_no_gradient", c.fallbackNoGradient},
                       {"fallback_far", c.fallbackFar},
                       {"features", static_cast<Index>(mResult.features.size())},
                       {"features_edge", edges},
                       {"features_corner", corners}};
    }

    /// The engine, the time and bytes it took, the outputs.
    void describeRun(nlohmann::json& j) const {
        nlohmann::json engine = {{"mode", mOptions.inCore ? "in-core" : "streaming"}, {"threads", mThreads}};
        if (!mOptions.inCore) {
            engine["brick"] = toJson(mStreamed.brick);
            engine["bricks"] = mStreamed.bricks;
            engine["chunks"] = mStreamed.chunks;
            engine["halo_voxels"] = 4;
            engine["ring_planes"] = mStreamed.ringPlanes;
            engine["memory_limit_bytes"] =
                mOptions.stream.memoryLimitBytes ? mOptions.stream.memoryLimitBytes : defaultMemoryLimit();
            engine["estimated_resident_bytes"] = mStreamed.estimatedBytes;
            if (mColumns.x > 0)
                engine["columns"] = {{"size", {mColumns.x, mColumns.y}}, {"count", mStreamed.columns},
                                     {"halo_voxels", streamHaloColumns(params())}};
        }
        engine["band_limited"] = params().bandLimited;
        j["engine"] = engine;
        nlohmann::json seconds = {
            {"read", mPlan.readSeconds}, {"stats", mPlan.statsSeconds}, {"write", mWriteSeconds + mGradientWriteSeconds}};
        for (const auto& [stage, sec] : mStageSeconds) seconds[stage] = sec;
        seconds["total"] = since(mStart);
        j["seconds"] = seconds;
        j["bytes_read"] = mBytesRead;
        j["outputs"] = nlohmann::json::array({"features.ply"});
        if (mOptions.writeVertices) j["outputs"].push_back("vertices.ply");
        if (mOptions.writeVtp) j["outputs"].push_back("features.vtp");
        if (mOptions.writeVtp && mOptions.writeVertices) j["outputs"].push_back("vertices.vtp");
        if (mMesh) {
            j["outputs"].push_back(io::meshFileName(mOptions.meshFormat));
            j["mesh"] = {{"vertices", mMesh->vertexCount()}, {"triangles", mMesh->triangleCount()}};
        }
        if (mOptions.writeGradients) {
            j["outputs"].push_back("gradients.h5");
            j["gradients"] = gradientsRecord(mOptions, mCompression);
        }
        j["peak_rss_bytes"] = peakRssBytes();
    }

    nlohmann::json summary() const {
        nlohmann::json j;
        recordProvenance(j, mOptions);
        describeInput(j);
        describeResults(j);
        describeRun(j);
        return j;
    }

    /// What a merge checks, sums and needs of a part (shard.hpp).
    void describePart(nlohmann::json& j) const {
        const ShardSpec shard = mOptions.shard ? *mOptions.shard : ShardSpec{0, 0};  // 0/0: a checkpoint's
        const std::optional<SampledPlanes>& sample = mPlan.sample;
        const auto optional = [](const std::optional<double>& v) { return v ? nlohmann::json(*v) : nlohmann::json(); };
        j["part"] = {{"format", detail::kPartFormat},
                     {"shard", {shard.index, shard.count}},
                     {"planes", {mOwn.first, mStoppedAt ? *mStoppedAt : mOwn.second}},
                     // gradients.h5 of a part: in the grid frame from its first plane, or (a
                     // whole run's, stopped) as the run writes it
                     {"gradients_frame", isPart() ? "grid" : "world"},
                     {"window", {mWindow.first, mWindow.second}},
                     {"input_identity", detail::inputIdentity(mOptions.input)},
                     {"value_range_found", mStreamed.valueRange.has_value()},
                     {"isovalue_hint", optional(mPlan.info.isovalueHint)},
                     {"isovalue_option", optional(mOptions.isovalue)},
                     {"candidates", mResult.features.size()},
                     {"diagnosis_inputs",
                      {{"paper_reliability", params().reliable.model == ReliabilityModel::Paper},
                       {"smooth_sigma_voxels", toJson(params().smoothSigmaVoxels)},
                       {"alpha0_deg", params().reliable.alpha0Deg},
                       {"sampled", sample.has_value()},
                       {"noise_sigma", sample ? sample->noiseSigma : 0.0},
                       {"isosurface_step", sample ? sample->isosurfaceStep : 0.0}}}};
        if (mStreamed.valueRange) j["value_range"] = {mStreamed.valueRange->first, mStreamed.valueRange->second};
        j["outputs"].erase(0);  // features.ply is the merge's
    }

    /// summary.json last and the set committed; or a part folder's part.json; or, after a
    /// stop, the checkpoint (and Cancelled).
    JobReport finish(nlohmann::json j) {
        JobReport report;
        if (!isPart() && !mStoppedAt) {
            writeSummary(mOutputs, j);
            stopIfInterrupted(mOptions, "writing its outputs, before putting them in place");
            mOutputs.commit();
            std::error_code ec;  // a checkpoint of an earlier run of this folder is stale now
            std::filesystem::remove_all(checkpointDir(mOptions.outputDir), ec);
            report.summary = std::move(j);
            return report;
        }
        describePart(j);
        if (mStoppedAt && !isPart()) {  // the files so far become the checkpoint's first part
            keepAsCheckpoint(mOutputs, mOptions.outputDir, j);
        } else {
            writeSummary(mOutputs, j, "part.json");
            if (!mStoppedAt) stopIfInterrupted(mOptions, "writing its outputs, before putting them in place");
            mOutputs.commit();
        }
        if (mStoppedAt)
            throw Cancelled(mStopMessage + " (" + std::to_string(*mStoppedAt) + " of " +
                            std::to_string(geom().dims.z) + " planes done): a checkpoint is in " +
                            (mPartRun ? mOptions.outputDir.parent_path() : checkpointDir(mOptions.outputDir)).string() +
                            "; run again with --resume to finish");
        report.summary = std::move(j);
        return report;
    }

    const JobOptions& mOptions;
    const int mThreads;
    const detail::EngineHooks& mHooks;
    const PartRun* mPartRun;
    const Clock::time_point mStart = Clock::now();
    Source mSource;
    const std::string mInputName;
    detail::RunPlan mPlan;
    io::GradientCompression mCompression;  // gradients.h5's storage: the option's or the plan's choice
    std::pair<double, double> mValueRange;  // the statistics pass's, else the main pass's
    StreamOptions mStream;
    Index3 mColumns{0, 0, 0};
    std::pair<Index, Index> mOwn{0, 0}, mWindow{0, 0};  // a part's planes, and those it reads
    io::OutputSet mOutputs;
    std::unique_ptr<io::MeshWriter> mMesh;
    RunResult mResult;      // in-core results; streaming: features and counts
    StreamResult mStreamed;  // streaming results
    std::optional<Index> mStoppedAt;  // a resumable run's stop: cube planes below it are done
    std::string mStopMessage;
    std::uint64_t mBytesRead = 0;
    double mWriteSeconds = 0.0;
    // The gradient sink runs in a stage node, the vertex sink in the collect node, at the same
    // time: each keeps its own time.
    double mGradientWriteSeconds = 0.0;
    std::map<std::string, double> mStageSeconds;
};

JobReport runJobInArena(const JobOptions& options, int threads, const detail::EngineHooks& hooks,
                        const PartRun* partRun) {
    return Job(options, threads, hooks, partRun).run();
}

/// --resume: the planes the checkpoint lacks as one more part of its chain, then the merge of
/// the chain into the outputs, and the checkpoint removed. A stop keeps the new part too.
JobReport runResume(const JobOptions& options, int threads, const detail::EngineHooks& hooks) {
    namespace fs = std::filesystem;
    const fs::path dir = checkpointDir(options.outputDir);
    std::vector<std::pair<int, fs::path>> found;
    std::error_code ec;
    if (fs::is_directory(dir, ec))
        for (const fs::directory_entry& e : fs::directory_iterator(dir, ec)) {
            const std::string name = e.path().filename().string();
            if (name.rfind("part-", 0) != 0) continue;
            if (!fs::exists(e.path() / "part.json")) {  // a part stopped before it kept anything
                fs::remove_all(e.path(), ec);
                continue;
            }
            found.emplace_back(std::atoi(name.c_str() + 5), e.path());
        }
    std::sort(found.begin(), found.end());
    JobOptions rest = options;
    rest.resume = false;
    if (found.empty()) {
        if (options.log) options.log("sharpct: no checkpoint in " + options.outputDir.string() + ": running from the start");
        return runJobInArena(rest, threads, hooks);
    }
    std::vector<fs::path> parts;
    for (const auto& f : found) parts.push_back(f.second);
    const nlohmann::json first = detail::readPartRecord(parts.front());
    const Index from = detail::readPartRecord(parts.back())["part"]["planes"][1].get<Index>();
    if (options.log)
        options.log("sharpct: resuming from the checkpoint in " + dir.string() + ": planes " + std::to_string(from) +
                    " on of " + first["grid"]["dims"][2].dump());
    rest.outputDir = dir / ("part-" + std::to_string(found.back().first + 1));
    rest.resumable = true;
    const PartRun partRun{from, first};
    runJobInArena(rest, threads, hooks, &partRun);
    parts.push_back(rest.outputDir);
    MergeOptions merge;
    merge.outputDir = options.outputDir;
    merge.log = options.log;
    merge.commandLine = options.commandLine;
    merge.engine = "streaming, resumed";
    JobReport report = detail::mergeChain(parts, merge);
    fs::remove_all(dir, ec);
    return report;
}

/// The throughput baseline (`--single-pass`): read the volume and compute central
/// differences through the streaming graph, with the same chunks and threads, and nothing
/// else. Writes summary.json only.
JobReport runSinglePassInArena(const JobOptions& options, int threads) {
    using Clock = std::chrono::steady_clock;
    const auto jobStart = Clock::now();
    if (options.inCore) throw ValueError("--single-pass is a streaming baseline: drop --in-core");
    const Source source(options);
    std::unique_ptr<io::VolumeReader> reader = source.open();
    const io::VolumeInfo info = reader->info();
    const GridGeometry& geom = info.geometry;
    StreamOptions streamOptions = options.stream;
    Parameters params = options.params;
    params.threads = threads;
    const detail::EngineHooks baseline{-1, true};
    detail::chooseBrick(info, params, streamOptions, baseline);  // fails before any output
    io::OutputSet outputs(options.outputDir);
    claimOutputs(outputs);
    const StreamResult streamed = detail::runStreaming(*reader, params, streamOptions, {}, baseline);

    JobReport report;
    nlohmann::json& j = report.summary;
    recordProvenance(j, options);
    j["input"] = source.name();
    j["input_format"] = info.format;
    j["dims"] = toJson(geom.dims);
    j["dtype"] = scalarTypeName(info.type);
    j["counts"] = {{"voxels", geom.vertexCount()}};
    j["engine"] = {{"mode", "single-pass"},
                   {"threads", threads},
                   {"brick", toJson(streamed.brick)},
                   {"chunks", streamed.chunks},
                   {"ring_planes", streamed.ringPlanes},
                   {"estimated_resident_bytes", streamed.estimatedBytes}};
    nlohmann::json seconds;
    for (const auto& [stage, sec] : streamed.stageSeconds) seconds[stage] = sec;
    seconds["total"] = std::chrono::duration<double>(Clock::now() - jobStart).count();
    j["seconds"] = seconds;
    j["bytes_read"] = reader->bytesRead();
    j["outputs"] = nlohmann::json::array();
    j["peak_rss_bytes"] = peakRssBytes();
    writeSummary(outputs, j);
    outputs.commit();
    return report;
}

}  // namespace

}  // namespace sharpct
