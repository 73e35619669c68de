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
    if (!(p.sparsify.minDistanceVoxels >= 0.0) || !std::isfinite(p.sparsify.minDistanceVoxels))
        throw ValueError("--sparsify-distance must be >= 0");
    if (!(p.minGradient >= 0.0)) throw ValueError("--min-gradient must be >= 0");
    if (p.threads < 0 || p.threads > kMaxThreads)
        throw ValueError("--threads must be 0 (all cores) or 1 to " + std::to_string(kMaxThreads) +
                         " (found " + std::to_string(p.threads) + ")");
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
        return mResampleZ > 1.0 ? io::resampleZ(std::move(r), mResampleZ) : std::move(r);
    }
    std::string name() const {
        return mOptions.input.empty() ? mDemo.sourcePath : mOptions.input;
    }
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
    const std::time_t now = std::time(nullptr);
    std::tm utc{};
    gmtime_r(&now, &utc);
    char stamp[32];
    std::strftime(stamp, sizeof stamp, "%Y-%m-%dT%H:%M:%SZ", &utc);
    j["created"] = stamp;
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

JobReport runJobInArena(const JobOptions& options, int threads, const PartRun* partRun) {
    using Clock = std::chrono::steady_clock;
    const auto jobStart = Clock::now();
    auto log = [&](const std::string& s) {
        if (options.log) options.log(s);
    };
    auto since = [](Clock::time_point t) {
        return std::chrono::duration<double>(Clock::now() - t).count();
    };

    // Everything that can fail on bad input happens before the first output file exists:
    // the header is validated on open, the samples (NaN/Inf, truncation) by the statistics pass.
    // Without that pass (see below) they fail in the main pass, whose outputs stay temporary.
    const char* partOf = options.shard ? "--shard" : partRun ? "--resume" : nullptr;
    if (partOf && options.inCore) throw ValueError(std::string(partOf) + " streams: drop --in-core");
    if (partOf && (options.writeMesh || options.writeVtp))
        throw ValueError(std::string(partOf) +
                         ": mesh and VTP files are made by a single run only (not by a merge yet)");
    Source source(options);
    const std::string inputName = source.name();
    std::unique_ptr<io::VolumeReader> reader = source.open();
    const io::VolumeInfo input = reader->info();  // the file's own grid
    io::VolumeInfo info = input;                  // the grid the run works on (resampled below)
    const GridGeometry& geom = info.geometry;
    if (geom.dims.x < 2 || geom.dims.y < 2 || geom.dims.z < 2)
        throw FormatError(inputName + ": needs at least 2 samples per axis");

    auto t0 = Clock::now();
    Volume volume;
    VolumeStats stats;
    // The statistics pass finds ISO-50 for the default isovalue. With the isovalue known
    // (option or header) it is skipped, saving a whole read of the volume; the isovalue is
    // then checked against the range the main pass finds as it goes. The default minimum
    // gradient takes the value range of a fixed sample of planes (rangeSamplePlanes), read
    // on its own: a fixed share of the volume, not a pass.
    const bool isovalueKnown = options.isovalue.has_value() || info.isovalueHint.has_value();
    const bool statsPass = options.inCore || !isovalueKnown;
    std::uint64_t sideBytes = 0;  // read by the statistics pass and the range sample
    double readSeconds = 0.0;
    // Formats read by offset take the passes on every thread, each with its own reader.
    const bool byOffset = info.format == "nrrd" || info.format == "raw" || info.format == "vgi";
    if (options.inCore || statsPass) startPhase(options, options.inCore ? "reading" : "statistics pass");
    if (options.inCore) {
        volume = io::readWholeVolume(*reader);
        readSeconds = since(t0);
        t0 = Clock::now();
        stats = computeStats(volume);
    } else if (statsPass) {
        // Slabs of about 2 MiB: the reduction then reads what the read just wrote from cache
        // (16-plane slabs made this pass twice as slow).
        const std::uint64_t planeBytes = static_cast<std::uint64_t>(geom.dims.x * geom.dims.y) *
                                         scalarSize(info.type);
        const Index slabPlanes = static_cast<Index>(std::max<std::uint64_t>(1, (2u << 20) / planeBytes));
        if (byOffset && threads > 1) {  // (this runs in the job's arena of `threads`)
            std::uint64_t bytes = 0;
            stats = computeStatsParallel([&] { return source.open(); }, slabPlanes, 256, true, bytes);
            sideBytes += bytes;
        } else {
            stats = computeStats(*reader, slabPlanes);
        }
    }
    sideBytes += reader->bytesRead();
    stopIfInterrupted(options, "the statistics pass");
    constexpr double kInf = std::numeric_limits<double>::infinity();
    const IsovalueChoice iso = statsPass
        ? chooseIsovalue(inputName, info.isovalueHint, options.isovalue, stats.minValue,
                         stats.maxValue, stats.iso50)
        : chooseIsovalue(inputName, info.isovalueHint, options.isovalue, -kInf, kInf, 0.0);
    // The sample planes give the default minimum gradient (their value range) and the default
    // smoothing (the field's profile across the isovalue).
    std::optional<SampledPlanes> sample;
    const bool mayResample = options.params.resampleZ && io::isotropicZFactor(geom) > 1.0;
    if (!options.minGradient || !options.smoothSigmaVoxels || mayResample) {
        if (options.inCore) {
            sample = samplePlanes(volume, iso.value);
        } else {
            std::uint64_t bytes = 0;
            sample = samplePlanes([&] { return source.open(); }, byOffset && threads > 1, iso.value, bytes);
            sideBytes += bytes;
        }
    }
    stopIfInterrupted(options, "the sample planes");
    if (const double factor = mayResample ? chooseResampleZ(geom, *sample) : 1.0; factor > 1.0) {
        source.resampleAlongZ(factor);  // the main pass reads the resampled planes
        if (options.inCore) {
            Volume resampled = io::readWholeVolume(*io::resampleZ(std::make_unique<io::MemoryReader>(volume), factor));
            volume = std::move(resampled);
        }
        info = io::resampledZInfo(info, factor);
    }
    Parameters params = options.params;
    params.bandLimited = !options.writeGradients;  // gradients.h5 holds every vertex's marks
    // Vertices and mesh need every active cube's vertex; else only sharp ones are written.
    params.features.smoothVertices = options.writeVertices || options.writeMesh;
    params.features.solveSmoothVertices = options.writeVertices;  // the mesh needs no smooth solve
    params.isovalue = iso.value;
    params.minGradient = options.minGradient
                             ? *options.minGradient
                             : defaultMinGradient(sample->minValue, sample->maxValue, geom);
    params.smoothSigmaVoxels = options.smoothSigmaVoxels ? *options.smoothSigmaVoxels : chooseSmoothing(*sample);
    params.threads = threads;
    validateParameters(params);
    const double statsSeconds = since(t0);
    {
        std::ostringstream s;
        s.precision(10);
        s << "sharpct: " << inputName << ": " << input.geometry.dims.x << "x" << input.geometry.dims.y << "x"
          << input.geometry.dims.z << " " << scalarTypeName(input.type);
        if (geom.dims.z != input.geometry.dims.z) s << ", resampled along z to " << geom.dims.z << " planes";
        s << ", isovalue " << iso.value << " ("
          << iso.source << "), " << (options.inCore ? "in-core" : "streaming") << ", " << threads
          << (threads == 1 ? " thread" : " threads");
        log(s.str());
    }

    StreamOptions streamOptions = options.stream;
    streamOptions.writesGradients = options.writeGradients;
    streamOptions.findValueRange = !statsPass;
    // Columns where the whole cross-section does not fit the memory limit (or as asked).
    Index3 columns = options.columns;
    if (!options.inCore && columns.x <= 0) columns = chooseColumns(info, params, streamOptions);
    if (!options.inCore && columns.x <= 0) chooseBrick(info, params, streamOptions);  // fails before any output
    // A shard: its planes of the worked grid, read with the halo their results depend on.
    std::pair<Index, Index> own{0, geom.dims.z}, window = own;
    const bool isPart = options.shard || partRun;  // writes a part folder, not outputs
    if (isPart) {
        own = options.shard ? shardPlanes(geom.dims.z, *options.shard) : std::pair(partRun->from, geom.dims.z);
        const Index halo = streamHaloPlanes(params);
        window = {std::max<Index>(0, own.first - halo), std::min<Index>(geom.dims.z, own.second + halo)};
        streamOptions.ownedPlanes = std::pair(own.first - window.first, own.second - window.first);
        streamOptions.candidatesOnly = true;
    }
    streamOptions.resumable = options.resumable && !options.shard && !options.inCore && !options.writeMesh &&
                              !options.writeVtp && columns.x <= 0;
    if (partRun) checkSameRunAs(partRun->checkpoint, inputName, detail::inputIdentity(options.input), geom,
                                parametersJson(params, params.minGradient), options);

    io::OutputSet outputs(options.outputDir);
    claimOutputs(outputs, isPart);
    RunResult r;                // in-core results
    StreamResult streamed;      // streaming results
    std::optional<Index> stoppedAt;  // a resumable run's stop: cube planes below it are done
    std::string stopMessage;
    std::uint64_t bytesRead = sideBytes;
    double writeSeconds = 0.0;
    std::map<std::string, double> stageSeconds;
    std::unique_ptr<io::MeshWriter> mesh;
    if (options.writeMesh)
        mesh = std::make_unique<io::MeshWriter>(outputs.add(io::meshFileName(options.meshFormat)),
                                                options.meshFormat, geom, "sharpct surface mesh");
    if (options.inCore) {
        startPhase(options, "in-core pipeline");
        r = runInCore(volume, params);
        stopIfInterrupted(options, "the in-core pipeline");
        stageSeconds = r.stageSeconds;
        t0 = Clock::now();
        if (options.writeVertices) {
            io::PlyPointWriter ply(outputs.add("vertices.ply"), "sharpct isosurface vertices");
            ply.write(r.vertices.data(), r.vertices.size());
            ply.close();
        }
        if (options.writeVertices && options.writeVtp) {
            io::VtpWriter vtp(outputs.add("vertices.vtp"), io::VtpWriter::Kind::Points);
            vtp.writePoints(r.vertices.data(), r.vertices.size());
            vtp.close();
        }
        if (mesh) mesh->write(r.vertices.data(), r.vertices.size());
        if (options.writeGradients) {
            io::GradientH5Writer h5(outputs.add("gradients.h5"), geom);
            h5.writeBox(geom.vertexBox(), r.gradients.gradient.data()->data(), r.reliable.data());
            h5.close();
        }
        writeSeconds = since(t0);
    } else {
        // A fresh reader for the main pass (forward-only formats restart from the top). After
        // the statistics pass every sample has been checked for NaN/Inf already.
        reader = source.open();
        if (statsPass) reader->skipSampleCheck();
        if (isPart) reader = io::planeWindow(std::move(reader), window.first, window.second);
        std::unique_ptr<io::PlyPointWriter> vertices;
        std::unique_ptr<io::VtpWriter> verticesVtp;
        std::unique_ptr<io::GradientH5Writer> gradients;
        if (options.writeVertices)
            vertices = std::make_unique<io::PlyPointWriter>(outputs.add("vertices.ply"),
                                                            "sharpct isosurface vertices");
        if (options.writeVertices && options.writeVtp)
            verticesVtp = std::make_unique<io::VtpWriter>(outputs.add("vertices.vtp"), io::VtpWriter::Kind::Points);
        // A shard's gradients.h5 holds its planes, in the grid frame (merge turns them into
        // the world's as one run does).
        GridGeometry partGeom = geom;
        partGeom.dims.z = own.second - own.first;
        partGeom.directions = GridGeometry().directions;
        if (options.writeGradients)
            gradients = std::make_unique<io::GradientH5Writer>(outputs.add("gradients.h5"),
                                                               isPart ? partGeom : geom);
        StreamSinks sinks;
        if (vertices || mesh)
            sinks.vertices = [&](const std::vector<IsoVertex>& v) {
                const auto w0 = Clock::now();
                if (vertices) vertices->write(v.data(), v.size());
                if (verticesVtp) verticesVtp->writePoints(v.data(), v.size());
                if (mesh) mesh->write(v.data(), v.size());
                writeSeconds += since(w0);
            };
        if (gradients)
            sinks.gradients = [&](const Box& b, const float* g, const std::uint8_t* m) {
                const auto w0 = Clock::now();
                const Index3 shift{0, 0, own.first};  // 0 for a whole run
                gradients->writeBox({b.lo - shift, b.hi - shift}, g, m);
                writeSeconds += since(w0);
            };
        try {
            if (columns.x > 0) {
                const auto open = [&] {
                    std::unique_ptr<io::VolumeReader> in = source.open();
                    if (statsPass) in->skipSampleCheck();
                    return isPart ? io::planeWindow(std::move(in), window.first, window.second) : std::move(in);
                };
                streamed = runStreamingColumns(open, params, streamOptions, sinks, columns, outputs.dir().string());
                bytesRead += streamed.bytesRead;
            } else {
                streamed = runStreaming(*reader, params, streamOptions, sinks);
            }
        } catch (StreamStopped& stop) {  // a checkpoint: what is done is kept (below)
            stoppedAt = stop.donePlane;
            stopMessage = stop.what();
            streamed = std::move(stop.partial);
        }
        t0 = Clock::now();
        if (vertices) vertices->close();
        if (verticesVtp) verticesVtp->close();
        if (gradients) gradients->close();
        writeSeconds += since(t0);
        bytesRead += reader->bytesRead();
        stageSeconds = streamed.stageSeconds;
        r.features = std::move(streamed.features);
        r.counts = streamed.counts;
        r.nearIsosurface = streamed.nearIsosurface;
        if (!statsPass && !isPart && !stoppedAt) {  // the check the statistics pass would have made, before any commit
            std::tie(stats.minValue, stats.maxValue) = streamed.valueRange.value();
            chooseIsovalue(inputName, info.isovalueHint, options.isovalue, stats.minValue,
                           stats.maxValue, stats.iso50);
        }
    }
    startPhase(options, "writing outputs");
    t0 = Clock::now();
    if (mesh) mesh->close();
    if (isPart || stoppedAt) {  // its sharp candidates, sparsified by the merge
        detail::writeCandidates(outputs.add("candidates.bin"), r.features);
    } else {
        io::PlyPointWriter ply(outputs.add("features.ply"), "sharpct sparse sharp features");
        ply.write(r.features.data(), r.features.size());
        ply.close();
    }
    if (options.writeVtp) {
        io::VtpWriter vtp(outputs.add("features.vtp"), io::VtpWriter::Kind::Points);
        vtp.writePoints(r.features.data(), r.features.size());
        vtp.close();
    }
    writeSeconds += since(t0);

    Index featureEdges = 0, featureCorners = 0;
    for (const IsoVertex& v : r.features)
        (v.type == VertexType::Corner ? featureCorners : featureEdges) += 1;

    JobReport report;
    nlohmann::json& j = report.summary;
    recordProvenance(j, options);
    j["input"] = inputName;
    j["input_format"] = info.format;
    const GridGeometry& inputGeom = input.geometry;
    j["dims"] = toJson(inputGeom.dims);
    j["spacing"] = toJson(inputGeom.spacingMm);
    j["origin"] = toJson(inputGeom.originMm);
    // World positions (features.ply, vertices.ply, gradients.h5) are origin + D (index * spacing).
    j["units"] = "mm";
    j["directions"] = directionsJson(inputGeom);
    j["dtype"] = scalarTypeName(input.type);
    // The grid the run worked on, which cube indices (and gradients.h5) refer to.
    j["grid"] = {{"dims", toJson(geom.dims)},
                 {"spacing", toJson(geom.spacingMm)},
                 {"resample_z_factor", source.resampleFactor()},
                 {"dtype", scalarTypeName(info.type)}};
    j["value_range"] = {stats.minValue, stats.maxValue};
    j["isovalue"] = iso.value;
    j["isovalue_source"] = iso.source;
    j["parameters"] = parametersJson(params, params.minGradient);
    j["smoothing"] = {{"sigma_voxels", toJson(params.smoothSigmaVoxels)},
                      {"source", options.smoothSigmaVoxels ? "option" : "auto"}};
    if (sample && sample->profilePoints > 0) {
        j["smoothing"]["profile_curvature"] = sample->profileCurvature;
        j["smoothing"]["profile_points"] = sample->profilePoints;
    }
    if (sample && !options.minGradient)  // where the default minimum gradient came from
        j["min_gradient_sample"] = {
            {"planes", rangeSamplePlanes(geom.dims.z).size()},
            {"range", {sample->minValue, sample->maxValue}}};
    const Diagnosis diagnosis = diagnose(r.nearIsosurface, params, sample);
    j["diagnosis"] = {{"reliable_share", diagnosis.reliableShare}, {"few_reliable", diagnosis.fewReliable}};
    if (sample && sample->profilePoints > 0) {
        j["diagnosis"]["noise_sigma"] = diagnosis.noiseSigma;
        j["diagnosis"]["noise_voxels"] = diagnosis.noiseVoxels;
    }
    if (diagnosis.fewReliable) {
        j["diagnosis"]["suggestion"] = diagnosis.suggestion;
        j["diagnosis"]["message"] = diagnosis.message;
        log("sharpct: warning: " + inputName + ": " + diagnosis.message);
    }
    j["counts"] = {{"voxels", geom.vertexCount()},
                   {"near_isosurface_vertices", r.nearIsosurface.vertices},
                   {"near_isosurface_gradients_defined", r.nearIsosurface.gradientsDefined},
                   {"near_isosurface_findreliable", r.nearIsosurface.findReliable},
                   {"near_isosurface_reliable", r.nearIsosurface.reliable},
                   {"active_cubes", r.counts.activeCubes},
                   {"vertices_smooth", r.counts.smooth},
                   {"vertices_edge", r.counts.edge},
                   {"vertices_corner", r.counts.corner},
                   {"fallback_no_gradient", r.counts.fallbackNoGradient},
                   {"fallback_far", r.counts.fallbackFar},
                   {"features", static_cast<Index>(r.features.size())},
                   {"features_edge", featureEdges},
                   {"features_corner", featureCorners}};
    nlohmann::json engine = {{"mode", options.inCore ? "in-core" : "streaming"},
                             {"threads", threads}};
    if (!options.inCore) {
        engine["brick"] = toJson(streamed.brick);
        engine["bricks"] = streamed.bricks;
        engine["chunks"] = streamed.chunks;
        engine["halo_voxels"] = 4;
        engine["ring_planes"] = streamed.ringPlanes;
        engine["memory_limit_bytes"] = options.stream.memoryLimitBytes
                                           ? options.stream.memoryLimitBytes
                                           : defaultMemoryLimit();
        engine["estimated_resident_bytes"] = streamed.estimatedBytes;
        if (columns.x > 0) engine["columns"] = {{"size", {columns.x, columns.y}}, {"count", streamed.columns},
                                                {"halo_voxels", streamHaloColumns(params)}};
    }
    engine["band_limited"] = params.bandLimited;
    j["engine"] = engine;
    nlohmann::json seconds = {{"read", readSeconds}, {"stats", statsSeconds}, {"write", writeSeconds}};
    for (const auto& [stage, sec] : stageSeconds) seconds[stage] = sec;
    seconds["total"] = since(jobStart);
    j["seconds"] = seconds;
    j["bytes_read"] = bytesRead;
    j["outputs"] = nlohmann::json::array({"features.ply"});
    if (options.writeVertices) j["outputs"].push_back("vertices.ply");
    if (options.writeVtp) j["outputs"].push_back("features.vtp");
    if (options.writeVtp && options.writeVertices) j["outputs"].push_back("vertices.vtp");
    if (mesh) {
        j["outputs"].push_back(io::meshFileName(options.meshFormat));
        j["mesh"] = {{"vertices", mesh->vertexCount()}, {"triangles", mesh->triangleCount()}};
    }
    if (options.writeGradients) j["outputs"].push_back("gradients.h5");
    j["peak_rss_bytes"] = peakRssBytes();
    if (isPart || stoppedAt) {  // what the merge checks, sums and needs (shard.hpp)
        const ShardSpec shard = options.shard ? *options.shard : ShardSpec{0, 0};  // 0/0: a checkpoint's
        j["part"] = {{"format", detail::kPartFormat},
                     {"shard", {shard.index, shard.count}},
                     {"planes", {own.first, stoppedAt ? *stoppedAt : own.second}},
                     // gradients.h5 of a part: in the grid frame from its first plane, or (a
                     // whole run's, stopped) as the run writes it
                     {"gradients_frame", isPart ? "grid" : "world"},
                     {"window", {window.first, window.second}},
                     {"input_identity", detail::inputIdentity(options.input)},
                     {"value_range_found", streamed.valueRange.has_value()},
                     {"isovalue_hint", info.isovalueHint ? nlohmann::json(*info.isovalueHint) : nlohmann::json()},
                     {"isovalue_option", options.isovalue ? nlohmann::json(*options.isovalue) : nlohmann::json()},
                     {"candidates", r.features.size()},
                     {"diagnosis_inputs",
                      {{"paper_reliability", params.reliable.model == ReliabilityModel::Paper},
                       {"smooth_sigma_voxels", toJson(params.smoothSigmaVoxels)},
                       {"alpha0_deg", params.reliable.alpha0Deg},
                       {"sampled", sample.has_value()},
                       {"noise_sigma", sample ? sample->noiseSigma : 0.0},
                       {"isosurface_step", sample ? sample->isosurfaceStep : 0.0}}}};
        if (streamed.valueRange) j["value_range"] = {streamed.valueRange->first, streamed.valueRange->second};
        j["outputs"].erase(0);  // features.ply is the merge's
        if (stoppedAt && !isPart) {  // the files so far become the checkpoint's first part
            keepAsCheckpoint(outputs, options.outputDir, j);
        } else {
            writeSummary(outputs, j, "part.json");
            if (!stoppedAt) stopIfInterrupted(options, "writing its outputs, before putting them in place");
            outputs.commit();
        }
        if (stoppedAt)
            throw Cancelled(stopMessage + " (" + std::to_string(*stoppedAt) + " of " + std::to_string(geom.dims.z) +
                            " planes done): a checkpoint is in " +
                            (partRun ? options.outputDir.parent_path() : checkpointDir(options.outputDir)).string() +
                            "; run again with --resume to finish");
        return report;
    }
    writeSummary(outputs, j);
    stopIfInterrupted(options, "writing its outputs, before putting them in place");
    outputs.commit();
    std::error_code ec;  // a checkpoint of an earlier run of this folder is stale now
    std::filesystem::remove_all(checkpointDir(options.outputDir), ec);
    return report;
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
