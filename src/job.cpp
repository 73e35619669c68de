#include "sharpct/job.hpp"

#include "sharpct/io/gradients_h5.hpp"
#include "sharpct/io/nrrd.hpp"
#include "sharpct/io/output_set.hpp"
#include "sharpct/io/ply.hpp"
#include "sharpct/stats.hpp"
#include "sharpct/synth.hpp"

#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <sstream>

namespace sharpct {

namespace {

std::string lowerExtension(const std::filesystem::path& p) {
    std::string e = p.extension().string();
    for (char& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return e;
}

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
            {"sparsify_order", p.sparsify.cornersFirst ? "corners-first" : "distance"}};
}

}  // namespace

Volume loadVolume(const std::filesystem::path& path) {
    const std::string ext = lowerExtension(path);
    if (ext == ".nrrd" || ext == ".nhdr") return io::readNrrd(path);
    if (!std::filesystem::exists(path)) throw IoError(path.string() + ": no such file");
    throw FormatError(path.string() + ": unsupported input format '" + ext +
                      "' (expected .nrrd or .nhdr)");
}

IsovalueChoice chooseIsovalue(const Volume& volume, std::optional<double> option, double minValue,
                              double maxValue, double iso50) {
    IsovalueChoice c;
    if (option) {
        c = {*option, "option"};
    } else if (volume.isovalueHint) {
        c = {*volume.isovalueHint, "header"};
    } else {
        c = {iso50, "iso50"};
    }
    if (!std::isfinite(c.value) || c.value <= minValue || c.value > maxValue) {
        std::ostringstream msg;
        msg.precision(17);
        msg << volume.sourcePath << ": isovalue " << c.value << " (from " << c.source
            << ") is outside the data range (" << minValue << ", " << maxValue
            << "]: no grid edge can cross it";
        throw ValueError(msg.str());
    }
    return c;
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
    if (!(p.minGradient >= 0.0)) throw ValueError("--min-gradient must be >= 0");
    if (p.threads < 0) throw ValueError("--threads must be >= 0");
}

std::uint64_t peakRssBytes() {
    struct rusage u {};
    getrusage(RUSAGE_SELF, &u);
    return static_cast<std::uint64_t>(u.ru_maxrss) * 1024u;
}

JobReport runJob(const JobOptions& options) {
    using Clock = std::chrono::steady_clock;
    auto log = [&](const std::string& s) {
        if (options.log) options.log(s);
    };
    validateParameters(options.params);

    // Everything that can fail on bad input happens before the first output file exists.
    auto t0 = Clock::now();
    Volume volume;
    std::string inputName;
    if (options.input.empty()) {
        volume = synthesize(defaultSynthSpec(kDemoVolume)).scalar;
        inputName = std::string("builtin:") + kDemoVolume;
        volume.sourcePath = inputName;
    } else {
        volume = loadVolume(options.input);
        inputName = options.input.string();
    }
    const double readSeconds = std::chrono::duration<double>(Clock::now() - t0).count();
    const GridGeometry& geom = volume.geometry();
    if (geom.dims.x < 2 || geom.dims.y < 2 || geom.dims.z < 2)
        throw FormatError(inputName + ": needs at least 2 samples per axis");

    t0 = Clock::now();
    const VolumeStats stats = computeStats(volume);
    const IsovalueChoice iso =
        chooseIsovalue(volume, options.isovalue, stats.minValue, stats.maxValue, stats.iso50);
    Parameters params = options.params;
    params.isovalue = iso.value;
    params.minGradient = options.minGradient
                             ? *options.minGradient
                             : defaultMinGradient(stats.minValue, stats.maxValue, geom);
    validateParameters(params);
    const double statsSeconds = std::chrono::duration<double>(Clock::now() - t0).count();
    {
        std::ostringstream s;
        s.precision(10);
        s << "sharpct: " << inputName << ": " << geom.dims.x << "x" << geom.dims.y << "x"
          << geom.dims.z << " " << scalarTypeName(volume.scalarType()) << ", isovalue "
          << iso.value << " (" << iso.source << ")";
        log(s.str());
    }

    RunResult r = runInCore(volume, params);

    t0 = Clock::now();
    io::OutputSet outputs(options.outputDir);
    {
        io::PlyPointWriter ply(outputs.add("features.ply"), "sharpct sparse sharp features");
        ply.write(r.features.data(), r.features.size());
        ply.close();
    }
    if (options.writeVertices) {
        io::PlyPointWriter ply(outputs.add("vertices.ply"), "sharpct isosurface vertices");
        ply.write(r.vertices.data(), r.vertices.size());
        ply.close();
    }
    if (options.writeGradients) {
        io::GradientH5Writer h5(outputs.add("gradients.h5"), geom);
        h5.writeBox(geom.vertexBox(), r.gradients.gradient.data()->data(), r.reliable.data());
        h5.close();
    }
    const double writeSeconds = std::chrono::duration<double>(Clock::now() - t0).count();

    Index featureEdges = 0, featureCorners = 0, defined = 0;
    for (const IsoVertex& v : r.features)
        (v.type == VertexType::Corner ? featureCorners : featureEdges) += 1;
    for (std::size_t i = 0; i < r.gradients.flags.size(); ++i)
        defined += (r.gradients.flags.data()[i] & kGradientDefined) ? 1 : 0;

    JobReport report;
    nlohmann::json& j = report.summary;
    j["input"] = inputName;
    j["dims"] = toJson(geom.dims);
    j["spacing"] = toJson(geom.spacingMm);
    j["origin"] = toJson(geom.originMm);
    j["dtype"] = scalarTypeName(volume.scalarType());
    j["value_range"] = {stats.minValue, stats.maxValue};
    j["isovalue"] = iso.value;
    j["isovalue_source"] = iso.source;
    j["parameters"] = parametersJson(params, params.minGradient);
    j["threads"] = params.threads;
    j["counts"] = {{"voxels", geom.vertexCount()},
                   {"gradients_defined", defined},
                   {"findreliable_vertices", r.findReliableCount},
                   {"reliable_vertices", r.reliableCount},
                   {"active_cubes", r.counts.activeCubes},
                   {"vertices_smooth", r.counts.smooth},
                   {"vertices_edge", r.counts.edge},
                   {"vertices_corner", r.counts.corner},
                   {"fallback_no_gradient", r.counts.fallbackNoGradient},
                   {"fallback_far", r.counts.fallbackFar},
                   {"features", static_cast<Index>(r.features.size())},
                   {"features_edge", featureEdges},
                   {"features_corner", featureCorners}};
    nlohmann::json seconds = {{"read", readSeconds}, {"stats", statsSeconds}, {"write", writeSeconds}};
    for (const auto& [stage, s] : r.stageSeconds) seconds[stage] = s;
    j["seconds"] = seconds;
    j["outputs"] = nlohmann::json::array({"features.ply"});
    if (options.writeVertices) j["outputs"].push_back("vertices.ply");
    if (options.writeGradients) j["outputs"].push_back("gradients.h5");
    j["peak_rss_bytes"] = peakRssBytes();
    {
        const std::filesystem::path tmp = outputs.add("summary.json");
        std::ofstream out(tmp);
        out << j.dump(2) << "\n";
        out.close();
        if (!out) throw IoError(tmp.string() + ": cannot write summary");
    }
    outputs.commit();
    return report;
}

}  // namespace sharpct
