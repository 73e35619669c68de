#include "sharpct/shard.hpp"

#include "sharpct/error.hpp"
#include "sharpct/io/gradients_h5.hpp"
#include "sharpct/io/output_set.hpp"
#include "sharpct/io/ply.hpp"
#include "sharpct/sparsify.hpp"
#include "sharpct/version.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <type_traits>

namespace sharpct {

namespace fs = std::filesystem;

ShardSpec parseShard(const std::string& text) {
    const auto fail = [&] {
        throw ValueError("--shard '" + text + "': expected I/N with 1 <= I <= N (e.g. 2/8)");
    };
    const std::size_t slash = text.find('/');
    if (slash == std::string::npos || slash == 0 || slash + 1 == text.size()) fail();
    const std::string a = text.substr(0, slash), b = text.substr(slash + 1);
    if (a.find_first_not_of("0123456789") != std::string::npos ||
        b.find_first_not_of("0123456789") != std::string::npos || a.size() > 6 || b.size() > 6)
        fail();
    ShardSpec s{std::stoi(a), std::stoi(b)};
    if (s.index < 1 || s.count < 1 || s.index > s.count) fail();
    return s;
}

std::pair<Index, Index> shardPlanes(Index nz, const ShardSpec& s) {
    if (s.index < 1 || s.index > s.count) throw ValueError("shard " + std::to_string(s.index) + "/" +
                                                           std::to_string(s.count) + " does not exist");
    if (s.count > nz)
        throw ValueError("--shard " + std::to_string(s.index) + "/" + std::to_string(s.count) + ": " +
                         std::to_string(s.count) + " shards for a grid of " + std::to_string(nz) +
                         " planes (at most one shard a plane)");
    return {nz * (s.index - 1) / s.count, nz * s.index / s.count};
}

namespace detail {

namespace {

constexpr char kCandidatesMagic[16] = "sharpct-cand-v1";
static_assert(std::is_trivially_copyable_v<IsoVertex>, "candidates.bin holds IsoVertex records");

}  // namespace

void writeCandidates(const fs::path& path, const std::vector<IsoVertex>& candidates) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    const std::uint64_t n = candidates.size(), size = sizeof(IsoVertex);
    out.write(kCandidatesMagic, sizeof kCandidatesMagic);
    out.write(reinterpret_cast<const char*>(&size), sizeof size);
    out.write(reinterpret_cast<const char*>(&n), sizeof n);
    out.write(reinterpret_cast<const char*>(candidates.data()),
              static_cast<std::streamsize>(n * sizeof(IsoVertex)));
    out.close();
    if (!out) throw IoError(io::publicPath(path).string() + ": cannot write the sharp candidates");
}

std::vector<IsoVertex> readCandidates(const fs::path& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw IoError(path.string() + ": cannot open");
    char magic[sizeof kCandidatesMagic] = {};
    std::uint64_t size = 0, n = 0;
    in.read(magic, sizeof magic);
    in.read(reinterpret_cast<char*>(&size), sizeof size);
    in.read(reinterpret_cast<char*>(&n), sizeof n);
    std::error_code ec;
    const std::uint64_t bytes = fs::file_size(path, ec);
    if (!in || std::memcmp(magic, kCandidatesMagic, sizeof magic) != 0 || size != sizeof(IsoVertex) ||
        ec || bytes != sizeof magic + 16 + n * sizeof(IsoVertex))
        throw FormatError(path.string() + ": not a candidates file of this sharpct build");
    std::vector<IsoVertex> v(static_cast<std::size_t>(n));
    in.read(reinterpret_cast<char*>(v.data()), static_cast<std::streamsize>(n * sizeof(IsoVertex)));
    if (!in) throw IoError(path.string() + ": cannot read");
    return v;
}

nlohmann::json inputIdentity(const std::string& spec) {
    if (spec.empty()) return nullptr;
    std::string file = spec;
    struct stat st {};
    if (::stat(file.c_str(), &st) != 0) {  // file.h5:/dataset
        const std::size_t colon = spec.rfind(':');
        if (colon == std::string::npos) return nullptr;
        file = spec.substr(0, colon);
        if (::stat(file.c_str(), &st) != 0) return nullptr;
    }
    return {{"size", static_cast<std::uint64_t>(st.st_size)},
            {"mtime_ns", static_cast<std::int64_t>(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec}};
}

}  // namespace detail

namespace {

struct Part {
    fs::path dir;
    nlohmann::json j;
    int index = 0;
};

Part readPart(const fs::path& dir) {
    const fs::path file = dir / "part.json";
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) throw IoError(dir.string() + ": not a folder (a part folder of `sharpct run --shard`)");
    if (!fs::exists(file, ec))
        throw ValueError(dir.string() + ": no part.json: not a finished part of `sharpct run --shard`");
    std::ifstream in(file);
    Part p{dir, nlohmann::json::parse(in, nullptr, false), 0};
    if (p.j.is_discarded() || !p.j.contains("part") || !p.j["part"].contains("shard"))
        throw FormatError(file.string() + ": not a part record of sharpct");
    if (p.j["part"].value("format", 0) != detail::kPartFormat)
        throw FormatError(file.string() + ": part format " + p.j["part"].value("format", nlohmann::json(0)).dump() +
                          ", this sharpct merges format " + std::to_string(detail::kPartFormat));
    p.index = p.j["part"]["shard"][0].get<int>();
    return p;
}

/// The keys every part of one run shares, and what a mismatch means.
void checkSameRun(const Part& a, const Part& b) {
    const auto same = [&](const nlohmann::json& x, const nlohmann::json& y, const std::string& what) {
        if (x != y)
            throw ValueError("parts " + a.dir.string() + " and " + b.dir.string() + " are not of one run: " +
                             what + " differ (" + x.dump() + " / " + y.dump() + ")");
    };
    same(a.j["sharpct_version"], b.j["sharpct_version"], "sharpct versions");
    same(a.j["input"], b.j["input"], "inputs");
    same(a.j["part"]["input_identity"], b.j["part"]["input_identity"], "input files (size or time)");
    same(a.j["grid"], b.j["grid"], "grids");
    same(a.j["parameters"], b.j["parameters"], "parameters");
    same(a.j["part"]["shard"][1], b.j["part"]["shard"][1], "shard counts");
    same(a.j["outputs"], b.j["outputs"], "outputs");
    same(a.j.value("gradients", nlohmann::json()), b.j.value("gradients", nlohmann::json()),
         "gradients.h5 storage (--gradients-compression)");
}

/// Parts in plane order cover the grid: each follows the one before, from plane 0 to the end.
void checkCoverage(const std::vector<Part>& parts) {
    Index next = 0;
    for (const Part& p : parts) {
        if (p.j["part"]["planes"][0].get<Index>() != next)
            throw FormatError(p.dir.string() + ": its planes do not follow the part before it");
        next = p.j["part"]["planes"][1].get<Index>();
    }
    if (next != parts.front().j["grid"]["dims"][2].get<Index>())
        throw FormatError(parts.back().dir.string() + ": the parts end at plane " + std::to_string(next) +
                          ", not at the grid's end");
}

/// The parts in shard order, each once, all of one run.
std::vector<Part> readParts(const std::vector<fs::path>& dirs) {
    if (dirs.empty()) throw ValueError("merge: no part folders given");
    std::vector<Part> parts;
    for (const fs::path& d : dirs) parts.push_back(readPart(d));
    for (const Part& p : parts) checkSameRun(parts.front(), p);
    const int n = parts.front().j["part"]["shard"][1].get<int>();
    std::map<int, const Part*> byIndex;
    for (const Part& p : parts) {
        if (const auto [it, fresh] = byIndex.emplace(p.index, &p); !fresh)
            throw ValueError("shard " + std::to_string(p.index) + "/" + std::to_string(n) + " given twice: " +
                             it->second->dir.string() + " and " + p.dir.string());
    }
    std::string missing;
    for (int i = 1; i <= n; ++i)
        if (!byIndex.count(i)) missing += (missing.empty() ? "" : ", ") + std::to_string(i);
    if (!missing.empty())
        throw ValueError("merge: shard" + std::string(missing.find(',') != std::string::npos ? "s " : " ") +
                         missing + " of " + std::to_string(n) + " missing");
    std::sort(parts.begin(), parts.end(), [](const Part& a, const Part& b) { return a.index < b.index; });
    checkCoverage(parts);
    return parts;
}

Vec3d vec3(const nlohmann::json& j) { return {j[0].get<double>(), j[1].get<double>(), j[2].get<double>()}; }

/// Counts of the run: the parts' sums (voxels is the grid's, in every part).
nlohmann::json sumCounts(const std::vector<Part>& parts) {
    nlohmann::json c = parts.front().j["counts"];
    for (auto& [key, value] : c.items()) {
        if (key == "voxels") continue;
        Index sum = 0;
        for (const Part& p : parts) sum += p.j["counts"][key].get<Index>();
        value = sum;
    }
    return c;
}

/// features.ply: every part's candidates, in shard (= cube) order, sparsified together.
std::vector<IsoVertex> mergedFeatures(const std::vector<Part>& parts) {
    std::vector<IsoVertex> candidates;
    for (const Part& p : parts) {
        std::vector<IsoVertex> c = detail::readCandidates(p.dir / "candidates.bin");
        candidates.insert(candidates.end(), c.begin(), c.end());
    }
    const nlohmann::json& params = parts.front().j["parameters"];
    SparsifyParams sp;
    sp.cornersFirst = params["sparsify_order"] == "corners-first";
    sp.minDistanceVoxels = params["sparsify_distance_voxels"].get<double>();
    return sparsify(candidates, sp, vec3(parts.front().j["grid"]["spacing"]));
}

/// gradients.h5: each part's planes, a slab at a time, through one writer of the whole grid,
/// stored as the parts' record says (all the same: checkSameRun).
void mergeGradients(const std::vector<Part>& parts, const GridGeometry& geom, const fs::path& out) {
    const nlohmann::json record = parts.front().j.value("gradients", nlohmann::json::object());
    io::GradientH5Writer writer(out, geom, io::parseGradientCompression(record.value("compression", "none")));
    for (const Part& p : parts) {
        io::GradientH5Reader reader(p.dir / "gradients.h5");
        const GridGeometry& g = reader.geometry();
        const Index z0 = p.j["part"]["planes"][0].get<Index>();
        const Index count = p.j["part"]["planes"][1].get<Index>() - z0;
        // The file's plane 0 is the part's first (a shard's, in the grid frame) or the grid's
        // (a stopped whole run's, in the world frame as the run writes it).
        const bool world = p.j["part"].value("gradients_frame", "grid") == "world";
        const Index first = world ? z0 : 0;
        if (g.dims.x != geom.dims.x || g.dims.y != geom.dims.y || g.dims.z < first + count)
            throw FormatError((p.dir / "gradients.h5").string() + ": its planes are not the part's");
        const Index slab = std::max<Index>(1, (Index{64} << 20) / (13 * g.dims.x * g.dims.y));
        std::vector<float> grad;
        std::vector<std::uint8_t> marks;
        for (Index z = first; z < first + count; z += slab) {
            const Index z1 = std::min(first + count, z + slab);
            const std::size_t n = static_cast<std::size_t>((z1 - z) * g.dims.x * g.dims.y);
            grad.resize(3 * n);
            marks.resize(n);
            reader.readPlanes(z, z1, grad.data(), marks.data());
            const Box box{{0, 0, z0 + z - first}, {geom.dims.x, geom.dims.y, z0 + z1 - first}};
            if (world) writer.writeBoxAsStored(box, grad.data(), marks.data());
            else writer.writeBox(box, grad.data(), marks.data());
        }
    }
    writer.close();
}

/// The worked grid as one run's gradients.h5 describes it (origin and directions of the input).
GridGeometry workedGrid(const nlohmann::json& j) {
    GridGeometry g;
    const nlohmann::json& d = j["grid"]["dims"];
    g.dims = {d[0].get<Index>(), d[1].get<Index>(), d[2].get<Index>()};
    g.spacingMm = vec3(j["grid"]["spacing"]);
    g.originMm = vec3(j["origin"]);
    for (int a = 0; a < 3; ++a) g.directions[a] = vec3(j["directions"][a]);
    return g;
}

/// The diagnosis of the summed counts, as one run makes it from its own (job.hpp's diagnose).
void rediagnose(nlohmann::json& j, const nlohmann::json& d, const MergeOptions& options, const std::string& input) {
    Parameters params;
    params.reliable.model = d["paper_reliability"].get<bool>() ? ReliabilityModel::Paper : ReliabilityModel::Curvature;
    params.smoothSigmaVoxels = vec3(d["smooth_sigma_voxels"]);
    params.reliable.alpha0Deg = d["alpha0_deg"].get<double>();
    std::optional<SampledPlanes> sample;
    if (d["sampled"].get<bool>()) {
        sample = SampledPlanes{};
        sample->noiseSigma = d["noise_sigma"].get<double>();
        sample->isosurfaceStep = d["isosurface_step"].get<double>();
    }
    NearIsosurfaceCounts near;
    near.vertices = j["counts"]["near_isosurface_vertices"].get<Index>();
    near.reliable = j["counts"]["near_isosurface_reliable"].get<Index>();
    const Diagnosis diagnosis = diagnose(near, params, sample);
    j["diagnosis"]["reliable_share"] = diagnosis.reliableShare;
    j["diagnosis"]["few_reliable"] = diagnosis.fewReliable;
    j["diagnosis"].erase("suggestion");
    j["diagnosis"].erase("message");
    if (diagnosis.fewReliable) {
        j["diagnosis"]["suggestion"] = diagnosis.suggestion;
        j["diagnosis"]["message"] = diagnosis.message;
        if (options.log) options.log("sharpct: warning: " + input + ": " + diagnosis.message);
    }
}

/// Each part's engine, times, bytes and memory; the bytes all read and the largest peak.
void recordShards(nlohmann::json& j, const std::vector<Part>& parts) {
    nlohmann::json shards = nlohmann::json::array();
    std::uint64_t bytes = 0, rss = peakRssBytes();
    for (const Part& p : parts) {
        shards.push_back({{"shard", p.j["part"]["shard"]},
                          {"planes", p.j["part"]["planes"]},
                          {"window", p.j["part"]["window"]},
                          {"engine", p.j["engine"]},
                          {"seconds", p.j["seconds"]},
                          {"bytes_read", p.j["bytes_read"]},
                          {"peak_rss_bytes", p.j["peak_rss_bytes"]}});
        bytes += p.j["bytes_read"].get<std::uint64_t>();
        rss = std::max(rss, p.j["peak_rss_bytes"].get<std::uint64_t>());
    }
    j["shards"] = shards;
    j["bytes_read"] = bytes;
    j["peak_rss_bytes"] = rss;
}

/// The outputs of one run from its parts, in plane order (checked by the caller).
JobReport mergeRun(const std::vector<Part>& parts, const MergeOptions& options) {
    using Clock = std::chrono::steady_clock;
    const auto start = Clock::now();
    const nlohmann::json& first = parts.front().j;
    const std::string input = first["input"].get<std::string>();
    if (first["sharpct_version"] != version())
        throw ValueError(parts.front().dir.string() + ": made by sharpct " + first["sharpct_version"].dump() +
                         ", this is " + version() + ": run the shards and the merge with one version");
    if (options.log)
        options.log("sharpct: merging " + std::to_string(parts.size()) + " parts of " + input);

    // The value range of the whole grid, and the isovalue check a single run makes with it.
    double lo = std::numeric_limits<double>::infinity(), hi = -lo;
    for (const Part& p : parts) {
        lo = std::min(lo, p.j["value_range"][0].get<double>());
        hi = std::max(hi, p.j["value_range"][1].get<double>());
    }
    const nlohmann::json& part = first["part"];
    const auto optional = [](const nlohmann::json& v) {
        return v.is_null() ? std::optional<double>() : std::optional<double>(v.get<double>());
    };
    if (part["value_range_found"].get<bool>())
        chooseIsovalue(input, optional(part["isovalue_hint"]), optional(part["isovalue_option"]), lo, hi, 0.0);

    io::OutputSet outputs(options.outputDir);
    outputs.setRecord("summary.json", {"features.ply", "vertices.ply", "mesh.ply", "mesh.stl", "mesh.vtp",
                                       "features.vtp", "vertices.vtp", "gradients.h5", "summary.json"});
    outputs.claimExistingFolder();
    const std::vector<IsoVertex> features = mergedFeatures(parts);
    {
        io::PlyPointWriter ply(outputs.add("features.ply"), "sharpct sparse sharp features");
        ply.write(features.data(), features.size());
        ply.close();
    }
    const nlohmann::json& outs = first["outputs"];
    const auto has = [&](const char* name) { return std::find(outs.begin(), outs.end(), name) != outs.end(); };
    if (has("vertices.ply")) {
        io::PlyPointWriter ply(outputs.add("vertices.ply"), "sharpct isosurface vertices");
        for (const Part& p : parts) ply.appendRecordsOf(p.dir / "vertices.ply");
        ply.close();
    }
    if (has("gradients.h5")) mergeGradients(parts, workedGrid(first), outputs.add("gradients.h5"));

    // The summary one run writes, from the parts: sums, the whole range, the diagnosis of the
    // summed counts; per-shard engines, times and bytes.
    JobReport report;
    nlohmann::json& j = report.summary;
    j = first;
    j.erase("part");
    j["sharpct_version"] = version();
    if (!options.commandLine.empty()) j["command_line"] = options.commandLine;
    else j.erase("command_line");
    j["created"] = utcTimestamp();
    j["value_range"] = {lo, hi};
    j["counts"] = sumCounts(parts);
    Index edges = 0, corners = 0;
    for (const IsoVertex& v : features) (v.type == VertexType::Corner ? corners : edges) += 1;
    j["counts"]["features"] = static_cast<Index>(features.size());
    j["counts"]["features_edge"] = edges;
    j["counts"]["features_corner"] = corners;
    rediagnose(j, part["diagnosis_inputs"], options, input);
    recordShards(j, parts);
    j["engine"] = {{"mode", options.engine}, {"shards", parts.size()}};
    j["seconds"] = {{"merge", std::chrono::duration<double>(Clock::now() - start).count()}};
    nlohmann::json list = nlohmann::json::array({"features.ply"});
    for (const auto& o : outs) list.push_back(o);
    j["outputs"] = list;
    {
        const fs::path tmp = outputs.add("summary.json");
        std::ofstream out(tmp);
        out << j.dump(2) << "\n";
        out.close();
        if (!out) throw IoError(io::publicPath(tmp).string() + ": cannot write summary");
    }
    outputs.commit();
    return report;
}

}  // namespace

JobReport mergeParts(const std::vector<fs::path>& dirs, const MergeOptions& options) {
    std::error_code ec;
    const fs::path out = fs::weakly_canonical(options.outputDir, ec);
    for (const fs::path& d : dirs)
        if (fs::weakly_canonical(d, ec) == out)
            throw ValueError("merge: the output folder " + options.outputDir.string() +
                             " is one of the parts; merge into another folder");
    return mergeRun(readParts(dirs), options);
}

namespace detail {

nlohmann::json readPartRecord(const fs::path& dir) { return readPart(dir).j; }

JobReport mergeChain(const std::vector<fs::path>& dirs, const MergeOptions& options) {
    if (dirs.empty()) throw ValueError("merge: no parts");
    std::vector<Part> parts;
    for (const fs::path& d : dirs) parts.push_back(readPart(d));
    for (const Part& p : parts) checkSameRun(parts.front(), p);
    checkCoverage(parts);
    return mergeRun(parts, options);
}

}  // namespace detail

}  // namespace sharpct
