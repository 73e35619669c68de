// sharpct command-line tool: parses options, calls the library, and turns every error into one
// message on stderr and exit code 2 (1 for an internal error: a bug).
#include "batch.hpp"
#include "mpi.hpp"
#include "options.hpp"

#include "sharpct/error.hpp"
#include "sharpct/eval.hpp"
#include "sharpct/interrupt.hpp"
#include "sharpct/io/gradients_h5.hpp"
#include "sharpct/io/nrrd.hpp"
#include "sharpct/io/writer.hpp"
#include "sharpct/io/ply.hpp"
#include "sharpct/job.hpp"
#include "sharpct/phantom.hpp"
#include "sharpct/score.hpp"
#include "sharpct/shard.hpp"
#include "sharpct/stats.hpp"
#include "sharpct/synth.hpp"
#include "sharpct/version.hpp"

#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <new>
#include <sstream>

namespace sharpct::cli {
namespace {

constexpr const char* kUsage =
    "usage: sharpct <command> [options]\n"
    "commands:\n"
    "  run [INPUT]   sharp edges and corners of an isosurface (built-in demo volume if no INPUT)\n"
    "  synth NAME    write one of the paper's synthetic fields with its exact gradients\n"
    "  phantom PART  write a simulated CT scan of a machined part and its ground truth\n"
    "  score         score features.ply against a phantom's ground truth\n"
    "  eval          the paper's Table 2/3 metrics against exact gradients\n"
    "  info INPUT    dims, spacing, type, value range, histogram peaks, suggested isovalue\n"
    "  convert IN OUT  convert a volume between formats, slab by slab\n"
    "  merge PART...   join the part folders of a run made with --shard I/N into its outputs\n"
    "Run 'sharpct <command> --help' for its options; 'sharpct --version' for the version.\n";

volatile std::sig_atomic_t gSignal = 0;

/// MPI ranks, when a launcher started the tool (cli/mpi.hpp).
const MpiSession* gMpi = nullptr;

extern "C" void onStopSignal(int signal) { gSignal = signal; }

/// For the span of a run, SIGINT and SIGTERM (Ctrl-C, `kill`, Slurm's pre-emption and time
/// limit) ask the run to stop at its next chunk instead of killing it, so that its
/// temporaries are removed; the previous handlers come back afterwards. System calls restart
/// (SA_RESTART): a read in progress completes, and the run stops after it. With `progress`
/// and stderr a terminal, it also draws the run's progress line from what the run tells it:
/// the phase, its share done, the time in it and the time left at that rate.
class StopSignals final : public Interrupter {
public:
    explicit StopSignals(bool progress = false) : mProgress(progress && ::isatty(STDERR_FILENO)) {
        gSignal = 0;
        struct sigaction a {};
        a.sa_handler = onStopSignal;
        sigemptyset(&a.sa_mask);
        a.sa_flags = SA_RESTART;
        sigaction(SIGINT, &a, &mOldInt);
        sigaction(SIGTERM, &a, &mOldTerm);
        // A signal ignored when the tool started (nohup, a shell's background job) stays so.
        if (mOldInt.sa_handler == SIG_IGN) sigaction(SIGINT, &mOldInt, nullptr);
        if (mOldTerm.sa_handler == SIG_IGN) sigaction(SIGTERM, &mOldTerm, nullptr);
    }
    ~StopSignals() override {
        endLine();
        sigaction(SIGINT, &mOldInt, nullptr);
        sigaction(SIGTERM, &mOldTerm, nullptr);
    }
    StopSignals(const StopSignals&) = delete;
    StopSignals& operator=(const StopSignals&) = delete;

    void start(const char* phase) override {
        endLine();
        mPhase = phase;
        mPhaseStart = Clock::now();
        draw(0.0, true);
    }
    bool wasInterrupted(double fraction) override {
        draw(fraction, false);
        if (mPhase == "main pass" && mStopAfterChunks > 0 && ++mMainPassAsks == mStopAfterChunks) {
            gSignal = SIGTERM;  // the testing aid: as if SIGTERM came now
        }
        return gSignal != 0;
    }
    /// Testing aid: behave as if SIGTERM arrived after chunk `n` of the main pass.
    void stopAfterChunk(Index n) { mStopAfterChunks = n; }
    static const char* name() { return gSignal == SIGINT ? "SIGINT" : "SIGTERM"; }
    /// Ends a progress line drawn on the terminal, so that the next message starts a line.
    void endLine() {
        if (!mDrawn) return;
        std::fputc('\n', stderr);
        mDrawn = false;
    }

private:
    using Clock = std::chrono::steady_clock;
    void draw(double fraction, bool force) {
        if (!mProgress || mPhase.empty()) return;
        const auto now = Clock::now();
        if (!force && fraction < 1.0 && now - mLastDraw < std::chrono::milliseconds(100)) return;
        mLastDraw = now;
        const double elapsed = std::chrono::duration<double>(now - mPhaseStart).count();
        char eta[32] = "";
        if (fraction >= 0.02 && fraction < 1.0)
            std::snprintf(eta, sizeof eta, ", ETA %.0f s", elapsed * (1.0 - fraction) / fraction);
        std::fprintf(stderr, "\rsharpct: %s %3.0f %%, %.1f s%s   ", mPhase.c_str(), 100.0 * fraction, elapsed, eta);
        std::fflush(stderr);
        mDrawn = true;
    }
    struct sigaction mOldInt {}, mOldTerm {};
    Index mStopAfterChunks = 0, mMainPassAsks = 0;
    bool mProgress = false, mDrawn = false;
    std::string mPhase;
    Clock::time_point mPhaseStart{}, mLastDraw{};
};

void printHelp(const std::string& usage, const po::options_description& d) {
    std::cout << usage << "\n" << d << "\n";
}

/// `sharpct run`'s options: those its --help shows, and all (with the hidden testing aids).
struct RunOptions {
    po::options_description visible, all;
    RunOptions() {
        po::options_description general("sharpct run options");
        general.add_options()
            ("help,h", "show this help")
            ("input", po::value<std::vector<std::string>>(),
             "input volume(s): .nrrd/.nhdr, .mha/.mhd, .h5[:/dataset], .vgi, a TIFF folder or glob, or "
             "raw with --raw-dims; none: built-in demo. Several: a batch, each into DIR/<name>")
            ("inputs-from", po::value<std::string>(), "a batch of the volumes listed in this file, one a line")
            ("keep-going", "in a batch, go on after a volume fails")
            ("output,o", po::value<std::string>()->default_value("sharpct-out"),
             "output folder (a batch's: one folder per volume in it, and batch.json)")
            ("isovalue", po::value<double>(), "isovalue; default: header hint, else ISO-50")
            ("config", po::value<std::string>(), "INI file of options (command line wins)")
            ("write", po::value<std::string>()->default_value("features"),
             "comma list of outputs: features (always), vertices, mesh, gradients")
            ("mesh-format", po::value<std::string>()->default_value("ply"),
             "the mesh's file (--write mesh): ply (mesh.ply), stl (mesh.stl) or vtp (mesh.vtp)")
            ("gradients-compression", po::value<std::string>()->default_value("auto"),
             "gradients.h5's storage: auto (deflate on a scan, none on a distance field: no slower "
             "either way), deflate[:L] (shuffle + deflate at zlib's level L, 1 fastest ... 9; "
             "default 1: on a noisy scan as fast as none, 1.45x smaller; on a distance field 5x "
             "smaller for 1.7x the time) or none")
            ("vtp", "also write the point sets as VTK PolyData for ParaView: features.vtp, and "
                    "vertices.vtp with --write vertices (vertex cells; arrays type, direction, cube, "
                    "gradient_count)")
            ("threads", po::value<int>()->default_value(0), "worker threads (0: all cores)")
            ("in-core", "hold the whole volume in memory (the reference path) instead of streaming")
            ("resume", "continue the run stopped (SIGINT, SIGTERM) in -o DIR from its checkpoint "
                       "(DIR/.sharpct-checkpoint); without one, run from the start")
            ("shard", po::value<std::string>(),
             "I/N: compute shard I of N (contiguous ranges of z planes, e.g. a Slurm array task) into "
             "-o as a part folder; 'sharpct merge' joins the N parts into the run's outputs")
            ("single-pass", "throughput baseline: only read the volume and compute central "
                            "differences (same chunks and threads); writes summary.json only")
            ("brick", po::value<std::string>(),
             "N or X,Y,Z: brick tiles X x Y and chunks of Z planes (default whole rows, 16 rows "
             "deep, and the thickest "
             "chunk whose largest ring stays within 16 planes and the memory limit)")
            ("columns", po::value<std::string>(),
             "X,Y: cut the grid across x, y into columns of X x Y vertices, streamed one after "
             "another, so memory follows the column, not the slice (default: only where a whole "
             "slice does not fit the memory limit)")
            ("memory-limit", po::value<std::string>(),
             "cap on resident memory, e.g. 256M, 2G (default: half the physical memory)")
            ("quiet,q", "print nothing but errors");
        po::options_description hidden;
        hidden.add_options()("inject-failure", po::value<Index>(), "testing aid: fail at this chunk")
            ("inject-failure-rank", po::value<int>(), "testing aid: under MPI, only this rank fails")
            ("stop-after-chunk", po::value<Index>(), "testing aid: stop as if by SIGTERM after this chunk");
        visible.add(general).add(geometryOptions()).add(rawInputOptions()).add(algorithmOptions());
        all.add(visible).add(hidden);
    }
};

/// The engine's options of a run: --brick, --columns, --memory-limit.
void readEngineOptions(const po::variables_map& vm, JobOptions& job) {
    if (vm.count("brick")) {
        const std::string b = vm["brick"].as<std::string>();
        if (b.find(',') == std::string::npos) {
            const Index3 n = parseIndexTriple(b + "," + b + "," + b, "--brick");
            job.stream.brick = n;
        } else {
            job.stream.brick = parseIndexTriple(b, "--brick");
        }
        // Tiles narrower than 4 would only add tasks; chunks may be as thin as one plane.
        if (job.stream.brick.x < 4 || job.stream.brick.y < 4 || job.stream.brick.z < 1)
            throw ValueError("--brick: X and Y must be at least 4 and Z at least 1");
    }
    if (vm.count("columns")) {
        const std::string c = vm["columns"].as<std::string>();
        const Index3 t = parseIndexTriple(c + ",1", "--columns");
        if (t.x < 16 || t.y < 16) throw ValueError("--columns: X and Y must be at least 16");
        if (vm.count("in-core")) throw ValueError("--columns streams: drop --in-core");
        job.columns = {t.x, t.y, 0};
    }
    if (vm.count("memory-limit"))
        job.stream.memoryLimitBytes = parseByteSize(vm["memory-limit"].as<std::string>(), "--memory-limit");
}

/// Which outputs a run writes: --write, --mesh-format, --vtp.
void readOutputOptions(const po::variables_map& vm, JobOptions& job) {
    std::istringstream list(vm["write"].as<std::string>());
    for (std::string item; std::getline(list, item, ',');) {
        if (item == "features") continue;
        if (item == "vertices") job.writeVertices = true;
        else if (item == "mesh") job.writeMesh = true;
        else if (item == "gradients") job.writeGradients = true;
        else throw ValueError("--write: unknown output '" + item + "' (features, vertices, mesh, gradients)");
    }
    if (const std::string f = vm["mesh-format"].as<std::string>(); f == "stl") job.meshFormat = io::MeshFormat::Stl;
    else if (f == "vtp") job.meshFormat = io::MeshFormat::Vtp;
    else if (f != "ply") throw ValueError("--mesh-format: unknown format '" + f + "' (ply, stl, vtp)");
    if (const std::string c = vm["gradients-compression"].as<std::string>(); c != "auto")
        job.gradientsCompression = io::parseGradientCompression(c);
    job.writeVtp = vm.count("vtp") > 0;
}

/// What a finished run says on stderr: the baseline's reading, a shard's planes, or the counts.
void reportRun(const JobReport& report, const JobOptions& job, const detail::EngineHooks& hooks) {
    if (hooks.singlePass) {  // the baseline finds nothing: say what it did
        std::cerr << "sharpct: single pass: " << report.summary["counts"]["voxels"]
                  << " voxels read and differentiated in " << report.summary["seconds"]["total"]
                  << " s -> " << job.outputDir.string() << "\n";
    } else if (job.shard) {
        const auto& part = report.summary["part"];
        std::cerr << "sharpct: shard " << job.shard->index << "/" << job.shard->count << ": planes ["
                  << part["planes"][0] << ", " << part["planes"][1] << "), " << part["candidates"]
                  << " sharp candidates -> " << job.outputDir.string() << " (join with sharpct merge)\n";
    } else {
        const auto& c = report.summary["counts"];
        std::cerr << "sharpct: " << c["active_cubes"] << " active cubes, " << c["vertices_edge"]
                  << " edge and " << c["vertices_corner"] << " corner vertices, "
                  << c["features"] << " features kept (" << c["features_edge"] << " edge, "
                  << c["features_corner"] << " corner) -> " << job.outputDir.string() << "\n";
    }
}

int runCommand(const std::vector<std::string>& args) {
    const RunOptions options;
    po::positional_options_description pos;
    pos.add("input", -1);
    const po::variables_map vm = parse(args, options.all, pos);
    if (vm.count("help")) {
        printHelp("usage: sharpct run [INPUT...] [-o DIR] [options]", options.visible);
        return 0;
    }
    JobOptions job;
    job.commandLine = {"sharpct", "run"};
    job.commandLine.insert(job.commandLine.end(), args.begin(), args.end());
    std::vector<std::string> inputs;
    if (vm.count("input")) inputs = vm["input"].as<std::vector<std::string>>();
    if (vm.count("inputs-from")) {
        const std::vector<std::string> listed = readInputList(vm["inputs-from"].as<std::string>());
        inputs.insert(inputs.end(), listed.begin(), listed.end());
    }
    const bool batch = inputs.size() > 1 || vm.count("inputs-from") > 0;
    if (!batch && !inputs.empty()) job.input = inputs.front();
    if (vm.count("keep-going") && !batch) throw ValueError("--keep-going: only for a batch (several inputs)");
    job.raw = readRawOptions(vm);
    readGeometryOptions(vm, job.spacingMm, job.originMm);
    if (job.raw.given() && inputs.empty()) throw ValueError("--raw-dims needs an INPUT file");
    job.inCore = vm.count("in-core") > 0;
    detail::EngineHooks hooks;  // the hidden testing aid and the bench baseline
    hooks.singlePass = vm.count("single-pass") > 0;
    readEngineOptions(vm, job);
    if (vm.count("inject-failure")) hooks.injectFailureAtChunk = vm["inject-failure"].as<Index>();
    job.outputDir = vm["output"].as<std::string>();
    job.resume = vm.count("resume") > 0;
    job.resumable = !batch;  // a stop keeps a checkpoint in DIR
    if (job.resume && batch) throw ValueError("--resume: one input at a time");
    if (vm.count("shard")) {
        if (batch) throw ValueError("--shard: one input at a time");
        if (job.resume) throw ValueError("--resume: not for a shard (rerun the shard)");
        job.shard = parseShard(vm["shard"].as<std::string>());
    }
    if (vm.count("isovalue")) job.isovalue = vm["isovalue"].as<double>();
    if (vm.count("min-gradient")) job.minGradient = vm["min-gradient"].as<double>();
    readAlgorithmOptions(vm, job.params);
    if (vm["smooth"].as<std::string>() != "auto") job.smoothSigmaVoxels = job.params.smoothSigmaVoxels;
    job.params.threads = vm["threads"].as<int>();
    readOutputOptions(vm, job);
    const bool ranks = gMpi && gMpi->ranks();
    if (ranks && (batch || job.shard))
        throw ValueError("under mpirun: one input, and no --shard (each rank takes its shard)");
    const bool quiet = vm.count("quiet") > 0 || (gMpi && gMpi->rank() != 0);
    StopSignals stopSignals(!quiet);  // the progress line: only when stderr is a terminal
    if (!quiet)
        job.log = [&stopSignals](const std::string& s) {
            stopSignals.endLine();
            std::cerr << s << "\n";
        };
    job.stream.interrupter = &stopSignals;
    if (vm.count("stop-after-chunk")) stopSignals.stopAfterChunk(vm["stop-after-chunk"].as<Index>());
    if (batch)
        return runBatch(planBatch(inputs, job.outputDir), job.outputDir, job,
                        {vm.count("keep-going") > 0, hooks});
    JobReport report;
    try {
        const int failRank = vm.count("inject-failure-rank") ? vm["inject-failure-rank"].as<int>() : -1;
        report = runRanks(*gMpi, job, hooks, stopSignals, failRank);
    } catch (const Cancelled& c) {
        const std::string what = c.what();
        const std::size_t kept = what.find("planes done): a checkpoint");
        throw Cancelled(std::string("run: stopped by ") + StopSignals::name() + "; " +
                        (kept != std::string::npos ? what.substr(what.rfind('(', kept)) + ";"
                                                   : std::string("nothing written to ") + job.outputDir.string() + ";") +
                        " the earlier outputs of " + job.outputDir.string() + ", if any, are as they were");
    }
    stopSignals.endLine();
    if (!quiet) reportRun(report, job, hooks);
    return 0;
}

int mergeCommand(const std::vector<std::string>& args) {
    po::options_description d("sharpct merge options");
    d.add_options()
        ("help,h", "show this help")
        ("part", po::value<std::vector<std::string>>(), "part folders (of sharpct run --shard I/N)")
        ("output,o", po::value<std::string>()->default_value("sharpct-out"), "output folder")
        ("quiet,q", "print nothing but errors");
    po::positional_options_description pos;
    pos.add("part", -1);
    const po::variables_map vm = parse(args, d, pos);
    if (vm.count("help")) {
        printHelp("usage: sharpct merge PART... -o DIR", d);
        return 0;
    }
    if (!vm.count("part")) throw ValueError("merge: give the part folders (PART...)");
    MergeOptions options;
    options.outputDir = vm["output"].as<std::string>();
    options.commandLine = {"sharpct", "merge"};
    options.commandLine.insert(options.commandLine.end(), args.begin(), args.end());
    const bool quiet = vm.count("quiet") > 0;
    if (!quiet) options.log = [](const std::string& s) { std::cerr << s << "\n"; };
    std::vector<std::filesystem::path> parts;
    for (const std::string& p : vm["part"].as<std::vector<std::string>>()) parts.emplace_back(p);
    const JobReport report = mergeParts(parts, options);
    if (!quiet) {
        const auto& c = report.summary["counts"];
        std::cerr << "sharpct: " << parts.size() << " parts: " << c["active_cubes"] << " active cubes, "
                  << c["features"] << " features kept (" << c["features_edge"] << " edge, "
                  << c["features_corner"] << " corner) -> " << options.outputDir.string() << "\n";
    }
    return 0;
}

int synthCommand(const std::vector<std::string>& args) {
    po::options_description d("sharpct synth options");
    d.add_options()
        ("help,h", "show this help")
        ("name", po::value<std::string>(), "field name")
        ("output,o", po::value<std::string>(), "output NRRD file (gradients go to <stem>.grad.nrrd)")
        ("dims", po::value<std::string>(), "X,Y,Z vertex counts (default: the paper's Table 1)")
        ("spacing", po::value<std::string>(), "sx,sy,sz in mm")
        ("axis", po::value<std::string>(), "ax,ay,az rotation axis")
        ("noise", realValue(0.0), "uniform noise +-U, stored units")
        ("seed", po::value<std::uint64_t>()->default_value(1), "noise seed")
        ("dtype", po::value<std::string>()->default_value("float"), "float or uint16")
        ("edge-angle", po::value<double>(), "planeedge only: dihedral angle in degrees")
        ("format", po::value<std::string>(),
         "nrrd, nrrd-gzip, raw, mha, hdf5, tiff (default: from the output's extension)")
        ("no-exact", "do not write the exact gradients (<stem>.grad.nrrd)");
    po::positional_options_description pos;
    pos.add("name", 1);
    const po::variables_map vm = parse(args, d, pos);
    if (vm.count("help") || !vm.count("name")) {
        std::ostringstream names;
        for (const auto& n : synthNames()) names << " " << n;
        printHelp("usage: sharpct synth NAME -o FILE [options]\nnames:" + names.str(), d);
        return vm.count("help") ? 0 : 2;
    }
    if (!vm.count("output")) throw ValueError("synth needs -o FILE");
    SynthSpec spec = defaultSynthSpec(vm["name"].as<std::string>());
    if (vm.count("dims")) spec.dims = parseIndexTriple(vm["dims"].as<std::string>(), "--dims");
    if (vm.count("spacing")) spec.spacingMm = parseTriple(vm["spacing"].as<std::string>(), "--spacing");
    if (vm.count("axis")) spec.axis = parseTriple(vm["axis"].as<std::string>(), "--axis");
    if (vm.count("edge-angle")) spec.edgeAngleDeg = vm["edge-angle"].as<double>();
    spec.noise = vm["noise"].as<double>();
    spec.seed = vm["seed"].as<std::uint64_t>();
    spec.type = scalarTypeFromName(vm["dtype"].as<std::string>());
    validateSynthSpec(spec);
    const std::string out = vm["output"].as<std::string>();
    const io::VolumeFormat format = vm.count("format")
                                        ? io::formatFromName(vm["format"].as<std::string>())
                                        : io::formatFromPath(out);
    const bool exact = vm.count("no-exact") == 0;
    const SynthFunction fn(spec);

    // Slab by slab: a volume of any size is written with a bounded buffer.
    io::VolumeInfo info;
    info.geometry = {spec.dims, spec.spacingMm, {0.0, 0.0, 0.0}};
    info.type = spec.type;
    info.isovalueHint = fn.isovalue();
    info.keyValues = {{"synth", spec.name}};
    const std::filesystem::path grad = std::filesystem::path(out).replace_extension().string() + ".grad.nrrd";
    if (exact && spec.dims.volume() > (Index(1) << 28))
        throw ValueError("the exact gradients of " + std::to_string(spec.dims.volume()) +
                         " voxels would take 12 bytes each; add --no-exact");
    StopSignals stopSignals;
    io::writeVolume(
        out, info, format, [&](Index z0, Index z1, void* buf) { synthesizeSlab(spec, z0, z1, buf, nullptr); },
        &stopSignals, [&](const std::filesystem::path& folder) {
            // The exact gradients go beside the volume, moved into place with it.
            if (exact) io::writeNrrd(folder / grad.filename(), synthesize(spec).gradient);
        });
    std::cout.precision(17);
    std::cout << "isovalue " << fn.isovalue() << "\n";
    std::cerr << "sharpct: wrote " << out << (exact ? " and " + grad.string() : std::string()) << "\n";
    return 0;
}

/// Writes `text` to `path` through a temporary name in the same folder.
void writeTextFile(const std::filesystem::path& path, const std::string& text) {
    const std::filesystem::path tmp = path.string() + ".tmp";
    {
        std::ofstream out(tmp, std::ios::binary);
        out << text;
        out.close();
        if (!out) {
            std::error_code ec;
            std::filesystem::remove(tmp, ec);
            throw IoError(path.string() + ": cannot write");
        }
    }
    std::filesystem::rename(tmp, path);
}

/// The truth file beside a phantom volume: FILE.nrrd -> FILE.truth.json.
std::filesystem::path defaultTruthPath(const std::string& volume) {
    std::filesystem::path p = volume;
    p.replace_extension();
    p += ".truth.json";
    return p;
}

int phantomCommand(const std::vector<std::string>& args) {
    po::options_description d("sharpct phantom options");
    d.add_options()
        ("help,h", "show this help")
        ("part", po::value<std::string>(), "part name")
        ("output,o", po::value<std::string>(), "output volume (any format `convert` writes)")
        ("truth", po::value<std::string>(), "ground truth JSON (default: <stem>.truth.json)")
        ("dims", po::value<std::string>()->default_value("160,160,160"), "X,Y,Z vertex counts")
        ("spacing", po::value<std::string>()->default_value("0.1,0.1,0.1"), "sx,sy,sz in mm")
        ("origin", po::value<std::string>()->default_value("0,0,0"), "world position of voxel 0, mm")
        ("axis", po::value<std::string>()->default_value("0,0,1"), "ax,ay,az: the part is rotated about it")
        ("angle", realValue(0.0), "rotation angle, degrees")
        ("offset", po::value<std::string>()->default_value("0,0,0"), "shift of the part's centre, voxels")
        ("fill", realValue(0.9), "size: share of the room the margin leaves")
        ("psf", po::value<std::string>()->default_value("0.8"), "Gaussian PSF sigma in voxels: S or sx,sy,sz")
        ("noise", realValue(0.015), "Gaussian noise sigma, fraction of contrast")
        ("noise-correlation", realValue(0.0), "noise blurred over this many voxels")
        ("cupping", realValue(0.0), "material value drop at the scan axis, fraction")
        ("rings", realValue(0.0), "ring artefact amplitude, fraction of contrast")
        ("seed", po::value<std::uint64_t>()->default_value(1), "noise and ring seed")
        ("dtype", po::value<std::string>()->default_value("uint16"), "uint16 or float")
        ("format", po::value<std::string>(), "nrrd, nrrd-gzip, raw, mha, hdf5, tiff (default: from the extension)");
    po::positional_options_description pos;
    pos.add("part", 1);
    const po::variables_map vm = parse(args, d, pos);
    if (vm.count("help") || !vm.count("part")) {
        std::ostringstream names;
        for (const auto& n : phantomPartNames()) names << " " << n;
        printHelp("usage: sharpct phantom PART -o FILE [options]\nparts:" + names.str(), d);
        return vm.count("help") ? 0 : 2;
    }
    if (!vm.count("output")) throw ValueError("phantom needs -o FILE");
    PhantomSpec spec;
    spec.part = vm["part"].as<std::string>();
    spec.dims = parseIndexTriple(vm["dims"].as<std::string>(), "--dims");
    spec.spacingMm = parseTriple(vm["spacing"].as<std::string>(), "--spacing");
    spec.originMm = parseTriple(vm["origin"].as<std::string>(), "--origin");
    spec.rotationAxis = parseTriple(vm["axis"].as<std::string>(), "--axis");
    spec.rotationDeg = vm["angle"].as<double>();
    spec.offsetVoxels = parseTriple(vm["offset"].as<std::string>(), "--offset");
    spec.fill = vm["fill"].as<double>();
    const std::string psf = vm["psf"].as<std::string>();
    spec.psfSigmaVoxels = psf.find(',') == std::string::npos ? parseTriple(psf + "," + psf + "," + psf, "--psf")
                                                            : parseTriple(psf, "--psf");
    spec.noise = vm["noise"].as<double>();
    spec.noiseCorrelationVoxels = vm["noise-correlation"].as<double>();
    spec.cupping = vm["cupping"].as<double>();
    spec.rings = vm["rings"].as<double>();
    spec.seed = vm["seed"].as<std::uint64_t>();
    spec.type = scalarTypeFromName(vm["dtype"].as<std::string>());
    validatePhantomSpec(spec);
    const std::string out = vm["output"].as<std::string>();
    const std::filesystem::path truthPath = vm.count("truth") ? std::filesystem::path(vm["truth"].as<std::string>())
                                                              : defaultTruthPath(out);
    const io::VolumeFormat format = vm.count("format") ? io::formatFromName(vm["format"].as<std::string>())
                                                       : io::formatFromPath(out);
    const PhantomTruth truth = phantomTruth(spec);
    const Volume volume = makePhantom(spec);
    io::VolumeInfo info;
    info.geometry = volume.geometry();
    info.type = volume.scalarType();
    info.keyValues = volume.keyValues;
    // The truth moves into place with the volume when it goes beside it (the default).
    const std::string truthText = truthToJson(truth).dump() + "\n";
    const bool truthBeside = std::filesystem::absolute(truthPath).parent_path() ==
                             std::filesystem::absolute(std::filesystem::path(out)).parent_path();
    const std::size_t planeBytes = static_cast<std::size_t>(spec.dims.x * spec.dims.y) * scalarSize(info.type);
    StopSignals stopSignals;
    io::writeVolume(
        out, info, format,
        [&](Index z0, Index z1, void* buf) {
            std::memcpy(buf, volume.bytes() + static_cast<std::size_t>(z0) * planeBytes,
                        static_cast<std::size_t>(z1 - z0) * planeBytes);
        },
        &stopSignals, [&](const std::filesystem::path& folder) {
            if (truthBeside) writeTextFile(folder / truthPath.filename(), truthText);
        });
    if (!truthBeside) writeTextFile(truthPath, truthText);
    std::cerr << "sharpct: wrote " << out << " and " << truthPath.string() << " (" << truth.edges.size()
              << " edges, " << truth.corners.size() << " corners)\n";
    return 0;
}

int scoreCommand(const std::vector<std::string>& args) {
    po::options_description d("sharpct score options");
    d.add_options()
        ("help,h", "show this help")
        ("features", po::value<std::string>(), "features.ply of a run")
        ("truth", po::value<std::string>(), "the phantom's ground truth JSON")
        ("output,o", po::value<std::string>(), "write the score JSON here (default: stdout)");
    po::positional_options_description pos;
    pos.add("features", 1);
    const po::variables_map vm = parse(args, d, pos);
    if (vm.count("help") || !vm.count("features") || !vm.count("truth")) {
        printHelp("usage: sharpct score --truth TRUTH.json FEATURES.ply [-o SCORE.json]", d);
        return vm.count("help") ? 0 : 2;
    }
    const std::string truthPath = vm["truth"].as<std::string>();
    std::ifstream in(truthPath);
    if (!in) throw IoError(truthPath + ": cannot open");
    nlohmann::json j;
    try {
        in >> j;
    } catch (const nlohmann::json::exception& e) {
        throw FormatError(truthPath + ": not JSON (" + e.what() + ")");
    }
    const PhantomTruth truth = truthFromJson(j, truthPath);
    const std::string featuresPath = vm["features"].as<std::string>();
    nlohmann::json score = scoreJson(scoreFeatures(truth, io::readPly(featuresPath)));
    score["features"] = featuresPath;
    score["truth"] = truthPath;
    if (vm.count("output")) writeTextFile(vm["output"].as<std::string>(), score.dump(2) + "\n");
    else std::cout << score.dump(2) << "\n";
    return 0;
}

int convertCommand(const std::vector<std::string>& args) {
    po::options_description general("sharpct convert options");
    general.add_options()
        ("help,h", "show this help")
        ("input", po::value<std::string>(), "input volume (any supported format)")
        ("output", po::value<std::string>(), "output volume")
        ("format", po::value<std::string>(),
         "nrrd, nrrd-gzip, raw, mha, hdf5, tiff (default: from the output's extension)");
    po::options_description all;
    all.add(general).add(geometryOptions()).add(rawInputOptions());
    po::positional_options_description pos;
    pos.add("input", 1).add("output", 1);
    const po::variables_map vm = parse(args, all, pos);
    if (vm.count("help") || !vm.count("input") || !vm.count("output")) {
        printHelp("usage: sharpct convert IN OUT [--format NAME] [raw input options]", all);
        return vm.count("help") ? 0 : 2;
    }
    const std::string out = vm["output"].as<std::string>();
    const io::VolumeFormat format = vm.count("format")
                                        ? io::formatFromName(vm["format"].as<std::string>())
                                        : io::formatFromPath(out);
    std::optional<Vec3d> spacing, origin;
    readGeometryOptions(vm, spacing, origin);
    StopSignals stopSignals;
    io::convertVolume(vm["input"].as<std::string>(), out, format, readRawOptions(vm), spacing,
                      origin, &stopSignals);
    std::cerr << "sharpct: wrote " << out << "\n";
    return 0;
}

nlohmann::json metricsJson(const MethodMetrics& m) {
    nlohmann::json j = {{"marked", m.marked},
                        {"marked_fraction", m.markedFraction},
                        {"compared", m.compared},
                        {"max_angle_deg", m.maxAngleDeg},
                        {"p50_angle_deg", m.p50AngleDeg},
                        {"p90_angle_deg", m.p90AngleDeg},
                        {"p99_angle_deg", m.p99AngleDeg}};
    if (m.maxL1Distance >= 0) j["max_l1_distance"] = m.maxL1Distance;
    return j;
}

int evalCommand(const std::vector<std::string>& args) {
    po::options_description general("sharpct eval options");
    general.add_options()
        ("help,h", "show this help")
        ("input", po::value<std::string>(), "scalar volume")
        ("exact", po::value<std::string>(), "exact gradients (4-D NRRD, 3 x nx x ny x nz)")
        ("gradients", po::value<std::string>(), "gradients.h5 of a run (its /reliable marks)")
        ("isovalue", po::value<double>(), "isovalue (default: header hint, else ISO-50)")
        ("config", po::value<std::string>(), "INI file of options");
    po::options_description all;
    all.add(general).add(algorithmOptions(Parameters::paper()));  // the paper's tables
    const po::variables_map vm = parse(args, all, {});
    if (vm.count("help")) {
        printHelp("usage: sharpct eval --input FILE --exact FILE.grad.nrrd [--gradients H5] [--isovalue V]", all);
        return 0;
    }
    if (!vm.count("input") || !vm.count("exact")) throw ValueError("eval needs --input and --exact");
    const Volume scalar = loadVolume(vm["input"].as<std::string>());
    const Volume exact = io::readNrrd(vm["exact"].as<std::string>());
    if (exact.components() != 3 || exact.dims() != scalar.dims())
        throw FormatError(exact.sourcePath + ": expected a 3 x nx x ny x nz gradient field matching " +
                          scalar.sourcePath);
    Parameters params = Parameters::paper();
    readAlgorithmOptions(vm, params);
    const VolumeStats stats = computeStats(scalar);
    std::optional<double> isoOption;
    if (vm.count("isovalue")) isoOption = vm["isovalue"].as<double>();
    const IsovalueChoice iso = chooseIsovalue(scalar.sourcePath, scalar.isovalueHint, isoOption,
                                              stats.minValue, stats.maxValue, stats.iso50);
    double minGradient = 0.0;
    if (vm.count("min-gradient")) {
        minGradient = vm["min-gradient"].as<double>();
    } else {  // as `run` does
        const auto [lo, hi] = sampledValueRange(scalar);
        minGradient = defaultMinGradient(lo, hi, scalar.geometry());
    }
    const EvalReport report = evaluateAll(scalar, exact, iso.value, minGradient, params.reliable);

    nlohmann::json j;
    j["input"] = scalar.sourcePath;
    j["exact"] = exact.sourcePath;
    j["isovalue"] = iso.value;
    j["isovalue_source"] = iso.source;
    j["evaluated_vertices"] = report.evaluatedVertices;
    for (const MethodMetrics& m : report.methods) j["methods"][m.name] = metricsJson(m);
    if (vm.count("gradients")) {
        const std::string path = vm["gradients"].as<std::string>();
        const io::GradientH5Contents h5 = io::readGradientH5(path);
        if (h5.geom.dims != scalar.dims())
            throw FormatError(path + ": dims do not match " + scalar.sourcePath);
        const GridGeometry& geom = scalar.geometry();
        GradientField g = computeGradients(scalar, geom.vertexBox(), iso.value, minGradient);
        BoxArray<std::uint8_t> marks(geom.vertexBox());
        std::copy(h5.reliable.begin(), h5.reliable.end(), marks.data());
        // Directions from the file's gradients (what the run wrote), marks from /reliable.
        for (std::size_t i = 0; i < marks.size(); ++i) {
            const float* v = &h5.gradient[3 * i];
            const double l = std::sqrt(double(v[0]) * v[0] + double(v[1]) * v[1] + double(v[2]) * v[2]);
            g.normal.set(i, l > 0 ? Vec3f{float(v[0] / l), float(v[1] / l), float(v[2] / l)} : Vec3f{});
        }
        const BoxArray<std::uint8_t> evaluated = activeCubeVertices(g, geom);
        j["methods"]["gradients_file"] = metricsJson(evaluateMarks("gradients_file", g, marks, exact, evaluated, true));
        j["gradients"] = path;
    }
    std::cout << j.dump(2) << "\n";
    return 0;
}

int infoCommand(const std::vector<std::string>& args) {
    po::options_description d("sharpct info options");
    d.add_options()("help,h", "show this help")("input", po::value<std::string>(), "volume");
    d.add(geometryOptions()).add(rawInputOptions());
    po::positional_options_description pos;
    pos.add("input", 1);
    const po::variables_map vm = parse(args, d, pos);
    if (vm.count("help") || !vm.count("input")) {
        printHelp("usage: sharpct info INPUT", d);
        return vm.count("help") ? 0 : 2;
    }
    // Read slab by slab: info works on volumes larger than memory.
    std::optional<Vec3d> spacing, origin;
    readGeometryOptions(vm, spacing, origin);
    const std::unique_ptr<io::VolumeReader> reader =
        io::openVolume(vm["input"].as<std::string>(), readRawOptions(vm), spacing, origin);
    const io::VolumeInfo& v = reader->info();
    const VolumeStats s = computeStats(*reader, 16);
    const GridGeometry& g = v.geometry;
    nlohmann::json j;
    j["input"] = v.sourcePath;
    j["format"] = v.format;
    j["dims"] = {g.dims.x, g.dims.y, g.dims.z};
    j["spacing"] = {g.spacingMm[0], g.spacingMm[1], g.spacingMm[2]};
    j["origin"] = {g.originMm[0], g.originMm[1], g.originMm[2]};
    j["directions"] = directionsJson(g);
    j["units"] = "mm";
    j["dtype"] = scalarTypeName(v.type);
    j["value_range"] = {s.minValue, s.maxValue};
    j["histogram_peaks"] = s.peaks;
    j["bimodal"] = s.bimodal;
    j["iso50"] = s.iso50;
    if (v.isovalueHint) j["isovalue_hint"] = *v.isovalueHint;
    j["suggested_isovalue"] = v.isovalueHint ? *v.isovalueHint : s.iso50;
    std::cout << j.dump(2) << "\n";
    return 0;
}

}  // namespace
}  // namespace sharpct::cli

int main(int argc, char** argv) {
    using namespace sharpct::cli;
    execMpiTool(argv);  // one of several ranks: the tool with MPI, if built
    const MpiSession mpi(argc, argv);
    gMpi = &mpi;
    if (argc < 2 || std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h") {
        std::cout << kUsage;
        return argc < 2 ? 2 : 0;
    }
    const std::string command = argv[1];
    if (command == "--version") {
        std::cout << "sharpct " << sharpct::version() << "\n";
        return 0;
    }
    const std::vector<std::string> args(argv + 2, argv + argc);
    try {
        if (command == "run") return runCommand(args);
        if (command == "synth") return synthCommand(args);
        if (command == "phantom") return phantomCommand(args);
        if (command == "score") return scoreCommand(args);
        if (command == "eval") return evalCommand(args);
        if (command == "info") return infoCommand(args);
        if (command == "convert") return convertCommand(args);
        if (command == "merge") return mergeCommand(args);
        std::cerr << "sharpct: error: unknown command '" << command << "'\n" << kUsage;
        return 2;
    } catch (const sharpct::Error& e) {
        if (mpi.rank() == 0) std::cerr << "sharpct: error: " << e.what() << "\n";  // ranks agree on it
        return 2;
    } catch (const po::error& e) {
        std::cerr << "sharpct: error: " << command << ": " << e.what() << "\n";
        return 2;
    } catch (const std::bad_alloc&) {
        // Sizes are checked against the file and the memory limit before allocating; what is
        // left is a machine with less memory free than the limit assumes.
        std::cerr << "sharpct: error: " << command << ": out of memory"
                  << (command == "run" ? " (give a --memory-limit below the memory free)" : "") << "\n";
        return 2;
    } catch (const std::exception& e) {
        std::cerr << "sharpct: internal error: " << e.what() << "\n";
        return 1;
    }
}
