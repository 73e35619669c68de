#include "sharpct/job.hpp"

#include "sharpct/smooth.hpp"

#include "sharpct/io/gradients_h5.hpp"
#include "sharpct/io/memory_reader.hpp"
#include "sharpct/io/output_set.hpp"
#include "sharpct/io/plane_window.hpp"
#include "sharpct/io/ply.hpp"
#include "sharpct/io/resample_z.hpp"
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
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>
#include <tuple>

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
    if (!std::isfinite(c.value) || c.value <= minValue || c.value > maxValue) {
        std::ostringstream msg;
        msg.precision(17);
        msg << source << ": isovalue " << c.value << " (from " << c.source
            << ") is outside the data range (" << minValue << ", " << maxValue
            << "]: no grid edge can cross it";
        throw ValueError(msg.str());
    }
    return c;
}

namespace {

/// Whether the sample planes show a field linear across its isovalue (a distance field).
bool linearProfile(const SampledPlanes& sample) {
    return sample.profilePoints > 0 && sample.profileCurvature < kSmoothingProfileCurvature;
}

}  // namespace

double chooseResampleZ(const GridGeometry& geometry, const SampledPlanes& sample) {
    return linearProfile(sample) ? 1.0 : io::isotropicZFactor(geometry);
}

Vec3d chooseSmoothing(const SampledPlanes& sample) {
    if (linearProfile(sample)) return {0.0, 0.0, 0.0};
    return Parameters().smoothSigmaVoxels;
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
    if (!(p.features.cornerThreshold >= 0.0 && p.features.cornerThreshold < 1.0))
        throw ValueError("--corner-threshold must be in [0, 1)");
    if (!(p.sharpenZSigma >= 0.0 && p.sharpenZSigma <= 5.0) || !(p.sharpenZAmount >= 0.0 && p.sharpenZAmount <= 3.0))
        throw ValueError("--sharpen-z: SIGMA must be in [0, 5] slices and AMOUNT in [0, 3]");
    if (!(p.sparsify.minDistanceVoxels >= 0.0) || !std::isfinite(p.sparsify.minDistanceVoxels))
        throw ValueError("--sparsify-distance must be >= 0");
    if (!(p.minGradient >= 0.0)) throw ValueError("--min-gradient must be >= 0");
    if (p.threads < 0 || p.threads > kMaxThreads)
        throw ValueError("--threads must be 0 (all cores) or 1 to " + std::to_string(kMaxThreads) +
                         " (found " + std::to_string(p.threads) + ")");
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
        return mResampleZ > 1.0 ? io::resampleZ(std::move(r), mResampleZ, sharpen()) : std::move(r);
    }
    std::string name() const {
        return mOptions.input.empty() ? mDemo.sourcePath : mOptions.input;
    }
    /// The sharpening along z of the resampled planes (Parameters::sharpenZ...).
    io::ZSharpen sharpen() const { return {mOptions.params.sharpenZSigma, mOptions.params.sharpenZAmount}; }
    /// Later open()s read the input resampled along z by `factor` (1: as it is).
    void resampleAlongZ(double factor) { mResampleZ = factor; }
    double resampleFactor() const { return mResampleZ; }

private:
    const JobOptions& mOptions;
    Volume mDemo;
    double mResampleZ = 1.0;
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
nlohmann::json gradientsRecord(const JobOptions& options) {
    if (!options.writeGradients) return nullptr;
    return {{"compression", io::toString(options.gradientsCompression)}};
}

/// A resumed run is the run of its checkpoint: same input file, version, grid, parameters and
/// outputs. Throws ValueError naming the checkpoint and what differs, before any work.
void checkSameRunAs(const nlohmann::json& checkpoint, const std::string& input, const nlohmann::json& identity,
                    const GridGeometry& grid, const nlohmann::json& parameters, const JobOptions& options) {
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
    same(checkpoint.value("gradients", nlohmann::json()), gradientsRecord(options), "gradients.h5 storage");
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

JobReport runJobInArena(const JobOptions& options, int threads, const PartRun* partRun = nullptr);
JobReport runSinglePassInArena(const JobOptions& options, int threads);
JobReport runResume(const JobOptions& options, int threads);
}

std::filesystem::path checkpointDir(const std::filesystem::path& outputDir) {
    return outputDir / ".sharpct-checkpoint";
}

JobReport runJob(const JobOptions& options) {
    validateParameters(options.params);
    const int threads = workerThreads(options.params.threads);
    if (options.params.threads > threads && options.log)
        options.log("sharpct: --threads " + std::to_string(options.params.threads) +
                    ": this machine runs " + std::to_string(threads) + " at most; using " +
                    std::to_string(threads));
    oneapi::tbb::task_arena arena(threads);
    JobReport report;
    arena.execute([&] {
        report = options.stream.singlePass ? runSinglePassInArena(options, threads)
                 : options.resume         ? runResume(options, threads)
                                          : runJobInArena(options, threads);
    });
    return report;
}

namespace {

/// One run (runJob's work in its arena), in the order it happens: the choices (statistics,
/// isovalue, sample planes, parameters), the plan (columns, a shard's window), the pass and
/// its files (in-core or streaming), features.ply, the summary, then the commit (or the
/// part folder, or the checkpoint of a stop). Everything that can fail on bad input happens
/// before the first output file exists: the header is validated on open, the samples
/// (NaN/Inf, truncation) by the statistics pass; without that pass they fail in the main
/// pass, whose outputs stay temporary.
class Job {
public:
    using Clock = std::chrono::steady_clock;

    Job(const JobOptions& options, int threads, const PartRun* partRun)
        : mOptions(options), mThreads(threads), mPartRun(partRun), mSource(options),
          mInputName(mSource.name()), mOutputs(options.outputDir) {}

    JobReport run() {
        checkOptions();
        readStatistics();
        chooseParameters();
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
    const GridGeometry& geom() const { return mInfo.geometry; }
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

    /// The input's header, and the statistics pass where ISO-50 is wanted: it finds ISO-50
    /// for the default isovalue. With the isovalue known (option or header) it is skipped,
    /// saving a whole read of the volume; the isovalue is then checked against the range the
    /// main pass finds as it goes.
    void readStatistics() {
        mReader = mSource.open();
        mInput = mReader->info();  // the file's own grid
        mInfo = mInput;            // the grid the run works on (resampled below)
        if (geom().dims.x < 2 || geom().dims.y < 2 || geom().dims.z < 2)
            throw FormatError(mInputName + ": needs at least 2 samples per axis");
        mT0 = Clock::now();
        const bool isovalueKnown = mOptions.isovalue.has_value() || mInfo.isovalueHint.has_value();
        mStatsPass = mOptions.inCore || !isovalueKnown;
        // Formats read by offset take the passes on every thread, each with its own reader.
        mByOffset = mInfo.format == "nrrd" || mInfo.format == "raw" || mInfo.format == "vgi";
        if (mOptions.inCore || mStatsPass) startPhase(mOptions, mOptions.inCore ? "reading" : "statistics pass");
        if (mOptions.inCore) {
            mVolume = io::readWholeVolume(*mReader);
            mReadSeconds = since(mT0);
            mT0 = Clock::now();
            mStats = computeStats(mVolume);
        } else if (mStatsPass) {
            // Slabs of about 2 MiB: the reduction then reads what the read just wrote from
            // cache (16-plane slabs made this pass twice as slow).
            const std::uint64_t planeBytes =
                static_cast<std::uint64_t>(geom().dims.x * geom().dims.y) * scalarSize(mInfo.type);
            const Index slabPlanes = static_cast<Index>(std::max<std::uint64_t>(1, (2u << 20) / planeBytes));
            if (mByOffset && mThreads > 1) {  // (this runs in the job's arena of `threads`)
                std::uint64_t bytes = 0;
                mStats = computeStatsParallel([&] { return mSource.open(); }, slabPlanes, 256, true, bytes);
                mBytesRead += bytes;
            } else {
                mStats = computeStats(*mReader, slabPlanes);
            }
        }
        mBytesRead += mReader->bytesRead();
        stopIfInterrupted(mOptions, "the statistics pass");
        constexpr double kInf = std::numeric_limits<double>::infinity();
        mIso = mStatsPass ? chooseIsovalue(mInputName, mInfo.isovalueHint, mOptions.isovalue, mStats.minValue,
                                           mStats.maxValue, mStats.iso50)
                          : chooseIsovalue(mInputName, mInfo.isovalueHint, mOptions.isovalue, -kInf, kInf, 0.0);
    }

    /// The sample planes give the default minimum gradient (the value range of a fixed sample
    /// of planes, rangeSamplePlanes: a fixed share of the volume, not a pass), the smoothing
    /// and the z resampling (the field's profile across the isovalue); then the parameters.
    void chooseParameters() {
        const bool mayResample = mOptions.params.resampleZ && io::isotropicZFactor(geom()) > 1.0;
        if (!mOptions.minGradient || !mOptions.smoothSigmaVoxels || mayResample) {
            if (mOptions.inCore) {
                mSample = samplePlanes(mVolume, mIso.value);
            } else {
                std::uint64_t bytes = 0;
                mSample = samplePlanes([&] { return mSource.open(); }, mByOffset && mThreads > 1, mIso.value, bytes);
                mBytesRead += bytes;
            }
        }
        stopIfInterrupted(mOptions, "the sample planes");
        if (const double factor = mayResample ? chooseResampleZ(geom(), *mSample) : 1.0; factor > 1.0) {
            mSource.resampleAlongZ(factor);  // the main pass reads the resampled planes
            if (mOptions.inCore)
                mVolume = io::readWholeVolume(
                    *io::resampleZ(std::make_unique<io::MemoryReader>(mVolume), factor, mSource.sharpen()));
            mInfo = io::resampledZInfo(mInfo, factor);
        }
        Parameters& p = mParams;
        p = mOptions.params;
        p.bandLimited = !mOptions.writeGradients;  // gradients.h5 holds every vertex's marks
        // Vertices and mesh need every active cube's vertex; else only sharp ones are written.
        p.features.smoothVertices = mOptions.writeVertices || mOptions.writeMesh;
        p.features.solveSmoothVertices = mOptions.writeVertices;  // the mesh needs no smooth solve
        p.isovalue = mIso.value;
        p.minGradient = mOptions.minGradient ? *mOptions.minGradient
                                             : defaultMinGradient(mSample->minValue, mSample->maxValue, geom());
        p.smoothSigmaVoxels = mOptions.smoothSigmaVoxels ? *mOptions.smoothSigmaVoxels : chooseSmoothing(*mSample);
        p.threads = mThreads;
        validateParameters(p);
        mStatsSeconds = since(mT0);
        std::ostringstream s;
        s.precision(10);
        const Index3& in = mInput.geometry.dims;
        s << "sharpct: " << mInputName << ": " << in.x << "x" << in.y << "x" << in.z << " "
          << scalarTypeName(mInput.type);
        if (geom().dims.z != in.z) s << ", resampled along z to " << geom().dims.z << " planes";
        s << ", isovalue " << mIso.value << " (" << mIso.source << "), "
          << (mOptions.inCore ? "in-core" : "streaming") << ", " << mThreads << (mThreads == 1 ? " thread" : " threads");
        log(s.str());
    }

    /// The engine's options: columns where the whole cross-section does not fit the memory
    /// limit (or as asked), a part's planes read with the halo their results depend on.
    void plan() {
        mStream = mOptions.stream;
        if (mOptions.writeGradients) mStream.gradients = mOptions.gradientsCompression;
        mStream.findValueRange = !mStatsPass;
        mColumns = mOptions.columns;
        if (!mOptions.inCore && mColumns.x <= 0) mColumns = chooseColumns(mInfo, mParams, mStream);
        if (!mOptions.inCore && mColumns.x <= 0) chooseBrick(mInfo, mParams, mStream);  // fails before any output
        mOwn = mWindow = {0, geom().dims.z};
        if (isPart()) {
            mOwn = mOptions.shard ? shardPlanes(geom().dims.z, *mOptions.shard)
                                  : std::pair(mPartRun->from, geom().dims.z);
            const Index halo = streamHaloPlanes(mParams);
            mWindow = {std::max<Index>(0, mOwn.first - halo), std::min<Index>(geom().dims.z, mOwn.second + halo)};
            mStream.ownedPlanes = std::pair(mOwn.first - mWindow.first, mOwn.second - mWindow.first);
            mStream.candidatesOnly = true;
        }
        mStream.resumable = mOptions.resumable && !mOptions.shard && !mOptions.inCore && !mOptions.writeMesh &&
                            !mOptions.writeVtp && mColumns.x <= 0;
        if (mPartRun)
            checkSameRunAs(mPartRun->checkpoint, mInputName, detail::inputIdentity(mOptions.input), geom(),
                           parametersJson(mParams, mParams.minGradient), mOptions);
    }

    void passInCore() {
        startPhase(mOptions, "in-core pipeline");
        mResult = runInCore(mVolume, mParams);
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
            io::GradientH5Writer h5(mOutputs.add("gradients.h5"), geom(), mOptions.gradientsCompression);
            h5.writeBox(geom().vertexBox(), mResult.gradients.gradient.data()->data(), mResult.reliable.data());
            h5.close();
        }
        mWriteSeconds = since(t0);
    }

    /// A reader of the grid worked on for the main pass: fresh (forward-only formats restart
    /// from the top), unchecked after the statistics pass checked every sample, a part's window.
    std::unique_ptr<io::VolumeReader> mainReader() const {
        std::unique_ptr<io::VolumeReader> in = mSource.open();
        if (mStatsPass) in->skipSampleCheck();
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
                                                               mOptions.gradientsCompression);
        StreamSinks sinks;
        if (vertices || mMesh)
            sinks.vertices = [&](const std::vector<IsoVertex>& v) {
                const auto w0 = Clock::now();
                if (vertices) vertices->write(v.data(), v.size());
                if (verticesVtp) verticesVtp->writePoints(v.data(), v.size());
                if (mMesh) mMesh->write(v.data(), v.size());
                mWriteSeconds += since(w0);
            };
        if (gradients)
            sinks.gradients = [&](const Box& b, const float* g, const std::uint8_t* m) {
                const auto w0 = Clock::now();
                const Index3 shift{0, 0, mOwn.first};  // 0 for a whole run
                gradients->writeBox({b.lo - shift, b.hi - shift}, g, m);
                mWriteSeconds += since(w0);
            };
        std::unique_ptr<io::VolumeReader> reader;
        try {
            if (mColumns.x > 0) {
                mStreamed = runStreamingColumns([this] { return mainReader(); }, mParams, mStream, sinks, mColumns,
                                                mOutputs.dir().string());
            } else {
                reader = mainReader();
                mStreamed = runStreaming(*reader, mParams, mStream, sinks);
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
        if (!mStatsPass && !isPart() && !mStoppedAt) {  // the check the statistics pass would have made
            std::tie(mStats.minValue, mStats.maxValue) = mStreamed.valueRange.value();
            chooseIsovalue(mInputName, mInfo.isovalueHint, mOptions.isovalue, mStats.minValue, mStats.maxValue,
                           mStats.iso50);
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
        j["input_format"] = mInfo.format;
        const GridGeometry& in = mInput.geometry;
        j["dims"] = toJson(in.dims);
        j["spacing"] = toJson(in.spacingMm);
        j["origin"] = toJson(in.originMm);
        // World positions (features.ply, vertices.ply, gradients.h5) are origin + D (index * spacing).
        j["units"] = "mm";
        j["directions"] = directionsJson(in);
        j["dtype"] = scalarTypeName(mInput.type);
        // The grid the run worked on, which cube indices (and gradients.h5) refer to.
        j["grid"] = {{"dims", toJson(geom().dims)},
                     {"spacing", toJson(geom().spacingMm)},
                     {"resample_z_factor", mSource.resampleFactor()},
                     {"dtype", scalarTypeName(mInfo.type)}};
        j["value_range"] = {mStats.minValue, mStats.maxValue};
        j["isovalue"] = mIso.value;
        j["isovalue_source"] = mIso.source;
        j["parameters"] = parametersJson(mParams, mParams.minGradient);
        j["smoothing"] = {{"sigma_voxels", toJson(mParams.smoothSigmaVoxels)},
                          {"source", mOptions.smoothSigmaVoxels ? "option" : "auto"}};
        if (mSample && mSample->profilePoints > 0) {
            j["smoothing"]["profile_curvature"] = mSample->profileCurvature;
            j["smoothing"]["profile_points"] = mSample->profilePoints;
        }
        if (mSample && !mOptions.minGradient)  // where the default minimum gradient came from
            j["min_gradient_sample"] = {{"planes", rangeSamplePlanes(geom().dims.z).size()},
                                        {"range", {mSample->minValue, mSample->maxValue}}};
    }

    /// The diagnosis (said on stderr too when few gradients are reliable) and the counts.
    void describeResults(nlohmann::json& j) const {
        const Diagnosis d = diagnose(mResult.nearIsosurface, mParams, mSample);
        j["diagnosis"] = {{"reliable_share", d.reliableShare}, {"few_reliable", d.fewReliable}};
        if (mSample && mSample->profilePoints > 0) {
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
                                     {"halo_voxels", streamHaloColumns(mParams)}};
        }
        engine["band_limited"] = mParams.bandLimited;
        j["engine"] = engine;
        nlohmann::json seconds = {{"read", mReadSeconds}, {"stats", mStatsSeconds}, {"write", mWriteSeconds}};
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
            j["gradients"] = gradientsRecord(mOptions);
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
        const std::optional<SampledPlanes>& sample = mSample;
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
                     {"isovalue_hint", optional(mInfo.isovalueHint)},
                     {"isovalue_option", optional(mOptions.isovalue)},
                     {"candidates", mResult.features.size()},
                     {"diagnosis_inputs",
                      {{"paper_reliability", mParams.reliable.model == ReliabilityModel::Paper},
                       {"smooth_sigma_voxels", toJson(mParams.smoothSigmaVoxels)},
                       {"alpha0_deg", mParams.reliable.alpha0Deg},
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
    const PartRun* mPartRun;
    const Clock::time_point mStart = Clock::now();
    Clock::time_point mT0;
    Source mSource;
    const std::string mInputName;
    std::unique_ptr<io::VolumeReader> mReader;  // the header's, and the statistics pass's
    io::VolumeInfo mInput, mInfo;               // the file's grid, the grid worked on
    Volume mVolume;                             // in-core
    VolumeStats mStats;
    bool mStatsPass = false, mByOffset = false;
    IsovalueChoice mIso;
    std::optional<SampledPlanes> mSample;
    Parameters mParams;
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
    double mReadSeconds = 0.0, mStatsSeconds = 0.0, mWriteSeconds = 0.0;
    std::map<std::string, double> mStageSeconds;
};

JobReport runJobInArena(const JobOptions& options, int threads, const PartRun* partRun) {
    return Job(options, threads, partRun).run();
}

/// --resume: the planes the checkpoint lacks as one more part of its chain, then the merge of
/// the chain into the outputs, and the checkpoint removed. A stop keeps the new part too.
JobReport runResume(const JobOptions& options, int threads) {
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
        return runJobInArena(rest, threads);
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
    runJobInArena(rest, threads, &partRun);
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
    chooseBrick(info, params, streamOptions);  // fails before any output
    io::OutputSet outputs(options.outputDir);
    claimOutputs(outputs);
    const StreamResult streamed = runStreaming(*reader, params, streamOptions, {});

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
