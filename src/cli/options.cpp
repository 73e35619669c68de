#include "options.hpp"

#include "sharpct/error.hpp"
#include "sharpct/volume.hpp"

#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>

namespace sharpct::cli {

/// --sharpen-z's text for the parameters' values.
std::string sharpenText(const Parameters& p) {
    if (p.sharpenZAmount == kSharpenZFromData) return "auto";
    if (!(p.sharpenZAmount > 0.0)) return "off";
    char text[64];
    char* end = std::to_chars(text, text + 30, p.sharpenZSigma).ptr;
    *end++ = ',';
    end = std::to_chars(end, text + sizeof text, p.sharpenZAmount).ptr;
    return std::string(text, end);
}

po::typed_value<double>* realValue(double v) {
    char text[32];
    const auto end = std::to_chars(text, text + sizeof text, v).ptr;
    return po::value<double>()->default_value(v, std::string(text, end));
}

po::options_description algorithmOptions(const Parameters& p) {
    po::options_description d("Algorithm parameters (also as INI keys in --config)");
    d.add_options()
        ("alpha1", realValue(p.reliable.alpha1Deg),
         "angle bound (deg) for two gradients to agree (DOESORTHMATCHA/B)")
        ("alpha2", realValue(p.reliable.alpha2Deg),
         "angle bound (deg) on predicted gradients (phi, phi2 tests, EXTENDRELIABLE)")
        ("tangent-angle", realValue(p.reliable.tangentAngleDeg),
         "angle (deg) splitting tangent and orthogonal neighbours")
        ("extend-iterations", po::value<int>()->default_value(p.reliable.extendIterations),
         "EXTENDRELIABLE iterations (numIter)")
        ("min-gradient", po::value<double>(),
         "gradients below this magnitude (value/mm) are undefined; default: "
         "1e-3 * (max - min) / max(spacing)")
        ("region-radius", po::value<int>()->default_value(p.features.select.regionRadius),
         "selection region: vertices within this L-inf distance of the cube (9x9x9 cubes)")
        ("cube-scale", realValue(p.features.select.cubeScale),
         "tangent planes must meet the cube scaled by this factor")
        ("eigen-threshold", realValue(p.features.eigenThreshold),
         "singular values <= this fraction of the largest are dropped")
        ("far-limit", realValue(p.features.farLimitCubes),
         "solutions farther than this many cube widths outside their cube fall back to q")
        ("sparsify-order", po::value<std::string>()->default_value("corners-first"),
         "corners-first, or distance (the paper's plain order)")
        ("resample-z", po::value<std::string>()->default_value(p.resampleZ ? "auto" : "off"),
         "auto: where z is coarser than x and y and the field is not linear across its isovalue "
         "(a scan), work on planes resampled to their spacing; off")
        ("sharpen-z", po::value<std::string>()->default_value(sharpenText(p)),
         "with --resample-z, sharpen the slices along z first by an unsharp mask; auto: of "
         "0.8 slice, as much as the slices' measured blur beyond the pixels' wants; "
         "SIGMA,AMOUNT: of SIGMA slices, AMOUNT times; off")
        ("edge-gap-spread", realValue(p.features.edgeGapSpreadFactor),
         "an edge's normal gap must also be this many times the spread on either side")
        ("edge-turn-ratio", realValue(p.features.edgeTurnRatio),
         "nor may its normals turn steadily with position, as a cylinder's do: one line's "
         "residual under this many times two faces' (0: off)")
        ("smooth", po::value<std::string>()->default_value("auto"),
         "Gaussian pre-smoothing sigma in voxels: S or sx,sy,sz (0: off); auto: 0.6 (0.8 where z is "
         "resampled) unless the field is linear across its isosurface (a distance field)")
        ("component-near-surface", po::value<bool>()->default_value(p.features.select.componentNearSurface),
         "G' grows only through unreliable vertices next to the isosurface")
        ("crossing-anchors", po::value<bool>()->default_value(p.features.crossingAnchors),
         "planes pass through their vertex's isosurface crossings")
        ("plane-weight-radius", realValue(p.features.planeWeightRadiusVoxels),
         "weight planes by exp(-d^2/2r^2), d the distance to the cube (voxels; 0: off)")
        ("corner-threshold", realValue(p.features.cornerThreshold),
         "the third singular value must exceed this fraction of the largest for a corner (0: eigen-threshold)")
        ("edge-gap", realValue(p.features.edgeGapDeg),
         "keep an edge only if its normals leave a gap of this many degrees (0: off)")
        ("sparsify-distance", realValue(p.sparsify.minDistanceVoxels),
         "keep sharp points at least this far apart (voxels) instead of the paper's 27-cube rule")
        ("reliability", po::value<std::string>()->default_value(
             p.reliable.model == ReliabilityModel::Curvature ? "curvature" : "paper"),
         "paper (Algorithm 5) or curvature (smooth-surface bound, for CT)")
        ("curvature-radius", realValue(p.reliable.curvatureRadiusVoxels),
         "curvature model: smallest surface radius counted smooth, voxels")
        ("alpha0", realValue(p.reliable.alpha0Deg),
         "curvature model: angle allowance for noise (deg)")
        ("curvature-steps", po::value<int>()->default_value(p.reliable.curvatureSteps),
         "curvature model: neighbours compared along the finest axis (1-3); a coarser axis compares those within as far");
    return d;
}

void readAlgorithmOptions(const po::variables_map& vm, Parameters& p) {
    p.reliable.alpha1Deg = vm["alpha1"].as<double>();
    p.reliable.alpha2Deg = vm["alpha2"].as<double>();
    p.reliable.tangentAngleDeg = vm["tangent-angle"].as<double>();
    p.reliable.extendIterations = vm["extend-iterations"].as<int>();
    p.features.select.regionRadius = vm["region-radius"].as<int>();
    p.features.select.cubeScale = vm["cube-scale"].as<double>();
    p.features.eigenThreshold = vm["eigen-threshold"].as<double>();
    p.features.farLimitCubes = vm["far-limit"].as<double>();
    const std::string resample = vm["resample-z"].as<std::string>();
    if (resample == "auto") p.resampleZ = true;
    else if (resample == "off") p.resampleZ = false;
    else throw ValueError("--resample-z must be auto or off, got '" + resample + "'");
    const std::string sharpen = vm["sharpen-z"].as<std::string>();
    if (sharpen == "off") {
        p.sharpenZSigma = p.sharpenZAmount = 0.0;
    } else if (sharpen == "auto") {
        p.sharpenZSigma = Parameters().sharpenZSigma;
        p.sharpenZAmount = kSharpenZFromData;
    } else {
        const std::size_t comma = sharpen.find(',');
        if (comma == std::string::npos) throw ValueError("--sharpen-z must be auto, off or SIGMA,AMOUNT, got '" + sharpen + "'");
        const Vec3d v = parseTriple(sharpen + ",0", "--sharpen-z");
        p.sharpenZSigma = v[0];
        p.sharpenZAmount = v[1];
    }
    const std::string smooth = vm["smooth"].as<std::string>();
    if (smooth != "auto")
        p.smoothSigmaVoxels = smooth.find(',') == std::string::npos
                                  ? parseTriple(smooth + "," + smooth + "," + smooth, "--smooth")
                                  : parseTriple(smooth, "--smooth");
    p.features.select.componentNearSurface = vm["component-near-surface"].as<bool>();
    p.features.crossingAnchors = vm["crossing-anchors"].as<bool>();
    p.features.edgeGapDeg = vm["edge-gap"].as<double>();
    p.features.edgeGapSpreadFactor = vm["edge-gap-spread"].as<double>();
    p.features.edgeTurnRatio = vm["edge-turn-ratio"].as<double>();
    p.features.cornerThreshold = vm["corner-threshold"].as<double>();
    p.sparsify.minDistanceVoxels = vm["sparsify-distance"].as<double>();
    p.features.planeWeightRadiusVoxels = vm["plane-weight-radius"].as<double>();
    const std::string model = vm["reliability"].as<std::string>();
    if (model == "paper") p.reliable.model = ReliabilityModel::Paper;
    else if (model == "curvature") p.reliable.model = ReliabilityModel::Curvature;
    else throw ValueError("--reliability must be paper or curvature, got '" + model + "'");
    p.reliable.curvatureRadiusVoxels = vm["curvature-radius"].as<double>();
    p.reliable.alpha0Deg = vm["alpha0"].as<double>();
    p.reliable.curvatureSteps = vm["curvature-steps"].as<int>();
    const std::string order = vm["sparsify-order"].as<std::string>();
    if (order == "corners-first") p.sparsify.cornersFirst = true;
    else if (order == "distance") p.sparsify.cornersFirst = false;
    else throw ValueError("--sparsify-order must be corners-first or distance, got '" + order + "'");
}

namespace {

/// A config file is a regular file of at most 1 MiB (an INI of options is a few KiB): a
/// folder, a device or a FIFO is refused before it is opened.
void checkConfigFile(const std::string& path) {
    std::error_code ec;
    const auto status = std::filesystem::status(path, ec);
    if (ec || !std::filesystem::exists(status)) throw IoError(path + ": cannot open config file (no such file)");
    if (std::filesystem::is_directory(status)) throw IoError(path + ": config file is a directory");
    if (!std::filesystem::is_regular_file(status)) throw IoError(path + ": config file is not a regular file");
    const auto size = std::filesystem::file_size(path, ec);
    if (!ec && size > (1u << 20))
        throw IoError(path + ": config file is " + std::to_string(size) + " bytes (at most 1 MiB)");
}

/// Boost.Program_options builds its messages by replacing %option%, %value% and the like in
/// a template; a token holding one of those names makes that replacement loop for ever (a
/// config key "%canonical_option%", or `--threads %value%`, hung the tool). Such text is
/// refused before Boost sees it.
void rejectBoostPlaceholders(const std::string& text, const std::string& where) {
    for (const char* token : {"%option%", "%value%", "%original_token%", "%prefix%", "%canonical_option%"})
        if (text.find(token) != std::string::npos)
            throw ValueError(where + ": '" + token + "' cannot be parsed as an option or a value");
}

}  // namespace

po::variables_map parse(const std::vector<std::string>& args, const po::options_description& visible,
                        const po::positional_options_description& positional) {
    for (const std::string& a : args) rejectBoostPlaceholders(a, "argument '" + a + "'");
    po::variables_map vm;
    po::store(po::command_line_parser(args).options(visible).positional(positional).run(), vm);
    if (vm.count("config")) {
        const std::string path = vm["config"].as<std::string>();
        checkConfigFile(path);
        std::ifstream in(path);
        if (!in) throw IoError(path + ": cannot open config file");
        const std::string text{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
        rejectBoostPlaceholders(text, path);
        in.clear();
        in.seekg(0);
        try {
            po::store(po::parse_config_file(in, visible, false), vm);
        } catch (const po::error& e) {
            throw ValueError(path + ": " + e.what());
        }
    }
    po::notify(vm);
    return vm;
}

po::options_description rawInputOptions() {
    po::options_description d("Headerless raw input");
    d.add_options()
        ("raw-dims", po::value<std::string>(), "X,Y,Z sample counts of a raw input file")
        ("raw-type", po::value<std::string>()->default_value("uint16"),
         "sample type: uint8, int8, uint16, int16, uint32, int32, float, double")
        ("raw-spacing", po::value<std::string>(), "sx,sy,sz in mm (default 1,1,1)")
        ("raw-origin", po::value<std::string>(), "ox,oy,oz in mm (default 0,0,0)")
        ("raw-offset", po::value<std::uint64_t>()->default_value(0), "bytes to skip at the start")
        ("endian", po::value<std::string>()->default_value("little"), "little or big");
    return d;
}

po::options_description geometryOptions() {
    po::options_description d("Geometry (replaces the file's)");
    d.add_options()
        ("spacing", po::value<std::string>(),
         "sx,sy,sz in mm: the voxel spacing (TIFF stacks without ImageJ metadata have none)")
        ("origin", po::value<std::string>(), "ox,oy,oz in mm: the world position of voxel 0");
    return d;
}

void readGeometryOptions(const po::variables_map& vm, std::optional<Vec3d>& spacingMm,
                         std::optional<Vec3d>& originMm) {
    if (vm.count("spacing")) {
        spacingMm = parseTriple(vm["spacing"].as<std::string>(), "--spacing");
        for (double v : *spacingMm)
            if (!(v >= io::kMinSpacingMm && v <= io::kMaxSpacingMm))
                throw ValueError("--spacing must be in 1e-9 .. 1e9 mm, got '" +
                                 vm["spacing"].as<std::string>() + "'");
    }
    if (vm.count("origin")) {
        originMm = parseTriple(vm["origin"].as<std::string>(), "--origin");
        for (double v : *originMm)
            if (!std::isfinite(v))
                throw ValueError("--origin must be finite, got '" +
                                 vm["origin"].as<std::string>() + "'");
    }
}

io::RawOptions readRawOptions(const po::variables_map& vm) {
    io::RawOptions raw;
    if (!vm.count("raw-dims")) return raw;
    raw.dims = parseIndexTriple(vm["raw-dims"].as<std::string>(), "--raw-dims");
    raw.type = scalarTypeFromName(vm["raw-type"].as<std::string>());
    if (vm.count("raw-spacing")) {
        raw.spacingMm = parseTriple(vm["raw-spacing"].as<std::string>(), "--raw-spacing");
        for (double s : raw.spacingMm)
            if (!(s > 0)) throw ValueError("--raw-spacing must be positive");
    }
    if (vm.count("raw-origin")) raw.originMm = parseTriple(vm["raw-origin"].as<std::string>(), "--raw-origin");
    raw.offsetBytes = vm["raw-offset"].as<std::uint64_t>();
    const std::string endian = vm["endian"].as<std::string>();
    if (endian != "little" && endian != "big")
        throw ValueError("--endian must be little or big, got '" + endian + "'");
    raw.bigEndian = endian == "big";
    return raw;
}

std::uint64_t parseByteSize(const std::string& text, const std::string& option) {
    std::size_t used = 0;
    double v = 0;
    try {
        v = std::stod(text, &used);
    } catch (const std::exception&) {
        used = 0;
    }
    std::string suffix = text.substr(used);
    for (char& c : suffix) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
    if (!suffix.empty() && suffix.back() == 'B') suffix.pop_back();
    if (!suffix.empty() && suffix.back() == 'I') suffix.pop_back();  // "MiB"
    double scale = 1;
    if (suffix == "K") scale = 1024.0;
    else if (suffix == "M") scale = 1024.0 * 1024;
    else if (suffix == "G") scale = 1024.0 * 1024 * 1024;
    else if (suffix == "T") scale = 1024.0 * 1024 * 1024 * 1024;
    else if (!suffix.empty()) used = 0;
    if (used == 0 || !(v > 0) || !std::isfinite(v * scale))
        throw ValueError(option + ": '" + text + "' is not a size (e.g. 256M, 2G)");
    // Bounds that any real limit lies between; beyond 2^62 the conversion would overflow.
    const double bytes = v * scale, lowest = 1024.0 * 1024, highest = std::ldexp(1.0, 62);
    if (bytes < lowest) throw ValueError(option + ": '" + text + "' is below 1M");
    if (bytes > highest) throw ValueError(option + ": '" + text + "' is beyond 4E (2^62 bytes)");
    return static_cast<std::uint64_t>(bytes);
}

Vec3d parseTriple(const std::string& text, const std::string& option) {
    Vec3d v{};
    std::istringstream in(text);
    for (int d = 0; d < 3; ++d) {
        std::string item;
        if (!std::getline(in, item, ',')) throw ValueError(option + " needs three numbers x,y,z, got '" + text + "'");
        std::size_t used = 0;
        try {
            v[d] = std::stod(item, &used);
        } catch (const std::out_of_range&) {
            throw ValueError(option + ": '" + item + "' is out of range (too large, or too near zero)");
        } catch (const std::exception&) {
            used = 0;
        }
        if (used != item.size() || item.empty() || !std::isfinite(v[d]))
            throw ValueError(option + ": '" + item + "' is not a number");
    }
    std::string rest;
    if (std::getline(in, rest)) throw ValueError(option + " needs exactly three numbers, got '" + text + "'");
    return v;
}

Index3 parseIndexTriple(const std::string& text, const std::string& option) {
    const Vec3d v = parseTriple(text, option);
    Index3 r;
    for (int d = 0; d < 3; ++d) {
        if (v[d] != std::floor(v[d]) || v[d] < 1 || v[d] > 1e6)
            throw ValueError(option + " needs positive whole numbers, got '" + text + "'");
        r[d] = static_cast<Index>(v[d]);
    }
    return r;
}

}  // namespace sharpct::cli
