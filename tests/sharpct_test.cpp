// The public entry point (sharpct.hpp): findFeatures on a view equals `sharpct run` on the same
// samples in a file, byte for byte, for every sample type; strided views; the policy's choices;
// errors and cancellation.
#include "sharpct/sharpct.hpp"

#include "sharpct/io/nrrd.hpp"
#include "sharpct/io/writer.hpp"
#include "sharpct/io/ply.hpp"
#include "sharpct/phantom.hpp"
#include "sharpct/policy.hpp"
#include "sharpct/score.hpp"

#include "support/slurp.hpp"
#include "support/expect_throw.hpp"
#include "support/temp_dir.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <sys/wait.h>

#include <cmath>
#include <fstream>
#include <iterator>
#include <limits>

namespace fs = std::filesystem;
using namespace sharpct;

namespace {

using sharpct_test::slurp;

/// The "box" phantom (12 edges, 8 corners), blurred and noisy, with slices 1.5 times as thick as
/// the pixels: every default choice of a run is made (ISO-50, smoothing, z resampling).
Volume boxScan() {
    PhantomSpec spec;
    spec.part = "box";
    spec.dims = {52, 50, 40};
    spec.spacingMm = {0.1, 0.1, 0.15};
    spec.originMm = {-1.0, 2.0, 0.5};
    spec.rotationAxis = {1.0, 2.0, 3.0};
    spec.rotationDeg = 25.0;
    return makePhantom(spec);
}

/// The scan's samples (air 10000, material 40000) mapped into the range of `type`.
Volume asType(const Volume& scan, ScalarType type) {
    Volume out(scan.geometry(), type);
    double scale = 1.0, offset = 0.0;
    switch (type) {
        case ScalarType::UInt8: scale = 1.0 / 150.0, offset = -10000.0 / 150.0 + 20.0; break;
        case ScalarType::Int8: scale = 1.0 / 250.0, offset = -10000.0 / 250.0 - 60.0; break;
        case ScalarType::Int16: offset = -25000.0; break;
        case ScalarType::UInt32: scale = 1000.0; break;
        case ScalarType::Int32: scale = 1000.0, offset = -25e6; break;
        case ScalarType::Float32: case ScalarType::Float64: scale = 0.01; break;
        case ScalarType::UInt16: break;
    }
    const bool integer = type != ScalarType::Float32 && type != ScalarType::Float64;
    forEach(scan.geometry().vertexBox(), [&](const Index3& p) {
        const double v = scan.valueAt(p) * scale + offset;
        out.setValueAt(p, integer ? std::round(v) : v);
    });
    return out;
}

VolumeView viewOfVolume(const Volume& v) {
    VolumeView view;
    view.data = v.bytes();
    view.type = v.scalarType();
    view.dims = v.dims();
    view.spacingMm = v.geometry().spacingMm;
    view.originMm = v.geometry().originMm;
    return view;
}

class SharpctApi : public sharpct_test::TempDirTest {
protected:
    SharpctApi() : TempDirTest("sharpct-api") {}

    /// `sharpct run` on `volume` written as NRRD; returns the output folder.
    fs::path runCli(const Volume& volume, const std::string& args) {
        const fs::path input = mDir / "in.nrrd", out = mDir / "out";
        io::writeNrrd(input, volume);
        const std::string cmd = std::string(SHARPCT_CLI) + " run " + input.string() + " -o " +
                                out.string() + " -q " + args + " >/dev/null 2>&1";
        const int status = std::system(cmd.c_str());
        EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << cmd;
        return out;
    }

    /// Features as the tool writes them.
    std::string featuresPly(const Features& f) {
        const fs::path path = mDir / "api-features.ply";
        io::PlyPointWriter ply(path, "sharpct sparse sharp features");
        ply.write(f.features.data(), f.features.size());
        ply.close();
        return slurp(path);
    }

    void expectSameAsCli(const Volume& volume, const Options& options, const std::string& args) {
        const Features f = findFeatures(viewOfVolume(volume), options);
        const fs::path out = runCli(volume, args);
        const nlohmann::json summary = nlohmann::json::parse(slurp(out / "summary.json"));
        EXPECT_EQ(summary["isovalue"].get<double>(), f.isovalue);
        EXPECT_EQ(summary["isovalue_source"].get<std::string>(), f.isovalueSource);
        EXPECT_EQ(summary["parameters"]["min_gradient"].get<double>(), f.minGradient);
        EXPECT_EQ(summary["grid"]["resample_z_factor"].get<double>(), f.resampleZFactor);
        EXPECT_EQ(summary["counts"]["active_cubes"].get<Index>(), f.counts.activeCubes);
        EXPECT_EQ(summary["counts"]["near_isosurface_reliable"].get<Index>(), f.nearIsosurface.reliable);
        ASSERT_EQ(summary["counts"]["features"].get<std::size_t>(), f.features.size());
        EXPECT_GT(f.features.size(), 20u);
        EXPECT_TRUE(slurp(out / "features.ply") == featuresPly(f));
    }
};

TEST_F(SharpctApi, FindFeaturesEqualsTheToolOnTheSameSamplesOfEveryType) {
    const Volume scan = boxScan();
    for (ScalarType type : {ScalarType::UInt8, ScalarType::Int8, ScalarType::UInt16, ScalarType::Int16,
                            ScalarType::UInt32, ScalarType::Int32, ScalarType::Float32, ScalarType::Float64}) {
        SCOPED_TRACE(scalarTypeName(type));
        expectSameAsCli(asType(scan, type), Options(), "");
    }
}

TEST_F(SharpctApi, TheChoicesAreTheTools) {
    const Volume scan = boxScan();
    const Features f = findFeatures(viewOfVolume(scan));
    EXPECT_EQ(f.isovalueSource, "iso50");
    EXPECT_NEAR(f.isovalue, 25000.0, 500.0);  // halfway between air 10000 and material 40000
    EXPECT_NEAR(f.resampleZFactor, 1.5, 1e-12);  // a blurred scan with slices 1.5 times the pixels
    EXPECT_EQ(f.grid.dims.z, 59);
    EXPECT_EQ(f.smoothSigmaVoxels, (Vec3d{0.8, 0.8, 0.8}));
    EXPECT_GE(f.valueRange.second, 40000.0);
}

TEST_F(SharpctApi, GivenOptionsEqualTheToolsOptions) {
    const Volume scan = asType(boxScan(), ScalarType::Float32);
    Options o;
    o.isovalue = 240.0;
    o.smoothSigmaVoxels = Vec3d{1.0, 1.0, 0.5};
    o.method.resampleZ = false;
    o.method.reliable.alpha0Deg = 3.0;
    expectSameAsCli(scan, o, "--isovalue 240 --smooth 1,1,0.5 --resample-z off --alpha0 3");
    const Features f = findFeatures(viewOfVolume(scan), o);
    EXPECT_EQ(f.isovalueSource, "option");
    EXPECT_EQ(f.resampleZFactor, 1.0);
}

TEST_F(SharpctApi, AStridedViewGivesTheSameFeaturesAsAContiguousOne) {
    const Volume scan = asType(boxScan(), ScalarType::Int16);
    const Index3 n = scan.dims();
    // The samples transposed in memory (z fastest), read through strides.
    std::vector<std::int16_t> zFastest(static_cast<std::size_t>(n.volume()));
    forEach(scan.geometry().vertexBox(), [&](const Index3& p) {
        zFastest[static_cast<std::size_t>(p.z + n.z * (p.y + n.y * p.x))] =
            static_cast<std::int16_t>(scan.valueAt(p));
    });
    VolumeView strided = viewOfVolume(scan);
    strided.data = zFastest.data();
    strided.stridesBytes = {2 * n.z * n.y, 2 * n.z, 2};
    const Features a = findFeatures(viewOfVolume(scan)), b = findFeatures(strided);
    ASSERT_EQ(a.features.size(), b.features.size());
    EXPECT_TRUE(featuresPly(a) == featuresPly(b));
}

TEST_F(SharpctApi, AnAxisAlignedCubeHasItsEightCorners) {
    // f = L-infinity distance to the centre: linear across its isosurface, so no smoothing.
    const Vec3d centre{20.3, 19.7, 20.1};
    const double a = 10.4;
    std::vector<double> f(41 * 41 * 41);
    for (Index z = 0; z < 41; ++z)
        for (Index y = 0; y < 41; ++y)
            for (Index x = 0; x < 41; ++x)
                f[static_cast<std::size_t>(x + 41 * (y + 41 * z))] =
                    std::max({std::abs(x - centre[0]), std::abs(y - centre[1]), std::abs(z - centre[2])});
    Options o;
    o.isovalue = a;
    o.vertices = true;
    const Features r = findFeatures(viewOf(f.data(), {41, 41, 41}), o);
    EXPECT_EQ(r.smoothSigmaVoxels, (Vec3d{0.0, 0.0, 0.0}));
    EXPECT_EQ(static_cast<Index>(r.vertices.size()), r.counts.activeCubes);
    int corners = 0;
    for (const IsoVertex& v : r.features) {
        if (v.type != VertexType::Corner) continue;
        ++corners;
        for (int d = 0; d < 3; ++d) EXPECT_NEAR(std::abs(v.positionMm[d] - centre[d]), a, 1e-4);
    }
    EXPECT_EQ(corners, 8);
}

TEST_F(SharpctApi, BadViewsAndParametersThrowInTheLibrarysWords) {
    std::vector<float> samples(27, 0.0f);
    samples[13] = 1.0f;
    VolumeView v = viewOf(samples.data(), {3, 3, 3});
    v.name = "scan";
    VolumeView noData = v;
    noData.data = nullptr;
    EXPECT_THROW_WITH(findFeatures(noData), ValueError, "scan: ", "data is null");
    VolumeView flat = viewOf(samples.data(), {27, 1, 1});
    EXPECT_THROW_WITH(findFeatures(flat), ValueError, "volume: needs at least 2 samples per axis");
    VolumeView badSpacing = v;
    badSpacing.spacingMm = {1.0, 0.0, 1.0};
    EXPECT_THROW_WITH(findFeatures(badSpacing), FormatError, "scan: spacing of axis 1");
    Options o;
    o.isovalue = 2.0;
    EXPECT_THROW_WITH(findFeatures(v, o), ValueError, "scan: isovalue 2", "outside the data range");
    o = Options();
    o.method.reliable.alpha1Deg = 95.0;
    EXPECT_THROW_WITH(findFeatures(v, o), ValueError, "--alpha1 must be in (0, 90)");
    samples[4] = std::numeric_limits<float>::quiet_NaN();
    EXPECT_THROW(findFeatures(v), FormatError);
}

struct StopAtOnce final : Interrupter {
    int asked = 0;
    bool wasInterrupted(double) override { return ++asked > 0; }
};

TEST_F(SharpctApi, AnInterrupterStopsTheRun) {
    const Volume scan = boxScan();
    StopAtOnce stop;
    EXPECT_THROW(findFeatures(viewOfVolume(scan), {}, &stop), Cancelled);
    EXPECT_EQ(stop.asked, 1);
}

/// Every phase the interrupter is told, in order.
struct PhaseLog final : Interrupter {
    std::vector<std::string> phases;
    void start(const char* phase) override { phases.emplace_back(phase); }
    bool wasInterrupted(double) override { return false; }
};

TEST_F(SharpctApi, TheInterrupterIsToldEveryPhaseOfTheToolsRun) {
    const Volume scan = boxScan();
    PhaseLog log;
    findFeatures(viewOfVolume(scan), {}, &log);
    EXPECT_EQ(log.phases, (std::vector<std::string>{"statistics pass", "main pass", "sparsification"}));
    Options o;
    o.isovalue = 25000.0;  // no statistics pass
    log.phases.clear();
    findFeatures(viewOfVolume(scan), o, &log);
    EXPECT_EQ(log.phases, (std::vector<std::string>{"main pass", "sparsification"}));
}

}  // namespace

TEST_F(SharpctApi, AFileIsStreamedWithTheToolsChoicesInEveryFormat) {
    Volume scan = boxScan();
    const double c = std::cos(0.4), s = std::sin(0.4);  // the grid turned in the world
    scan.geometry().directions = {{{c, 0.0, -s}, {0.0, 1.0, 0.0}, {s, 0.0, c}}};
    const fs::path nrrd = mDir / "scan.nrrd";
    io::writeNrrd(nrrd, scan);
    const fs::path out = mDir / "tool";
    const std::string cmd = std::string(SHARPCT_CLI) + " run " + nrrd.string() + " -q -o " + out.string();
    ASSERT_EQ(std::system(cmd.c_str()), 0);
    const std::string toolPly = slurp(out / "features.ply");
    for (const char* name : {"scan.nrrd", "scan-gz.nrrd", "scan.h5", "scan.mha"}) {
        SCOPED_TRACE(name);
        const fs::path file = mDir / name;
        if (!fs::exists(file))
            io::convertVolume(nrrd.string(), file.string(),
                              std::string(name) == "scan-gz.nrrd" ? io::VolumeFormat::NrrdGzip
                                                                  : io::formatFromPath(file.string()));
        const Features f = findFeatures(file.string());
        EXPECT_EQ(f.isovalueSource, "iso50");
        EXPECT_NEAR(f.resampleZFactor, 1.5, 1e-12);
        EXPECT_GT(f.features.size(), 20u);
        EXPECT_TRUE(featuresPly(f) == toolPly);  // world positions and directions: the tool's bits
    }
    // A reader of one's own, opened afresh for each pass.
    const Features g = findFeatures([&] { return io::openVolume(nrrd.string()); });
    EXPECT_TRUE(featuresPly(g) == toolPly);
    EXPECT_THROW(findFeatures((mDir / "missing.nrrd").string()), IoError);
}

TEST_F(SharpctApi, SlicesBlurrierThanThePixelsAreSharpenedAsMuchAsTheirBlurWants) {
    // bench/ct_suite.py's held-out h-block-psfz-corr-z20: slices twice the pixels and a PSF
    // along z 2.7 times as wide in mm (0.2 against 0.075), correlated noise, a non-zero origin.
    PhantomSpec spec;
    spec.part = "block";
    spec.rotationAxis = {-1.0, 1.0, 3.0};
    spec.rotationDeg = 61.0;
    spec.dims = {160, 160, 80};
    spec.spacingMm = {0.1, 0.1, 0.2};
    spec.psfSigmaVoxels = {0.75, 0.75, 1.0};
    spec.noise = 0.012;
    spec.noiseCorrelationVoxels = 0.5;
    spec.originMm = {-5.0, 3.0, 10.0};
    spec.seed = 11;
    const Volume scan = makePhantom(spec);
    const PhantomTruth truth = phantomTruth(spec);
    const Features sized = findFeatures(viewOfVolume(scan));
    const FeatureScore s = scoreFeatures(truth, sized.features);
    EXPECT_NEAR(sized.resampleZFactor, 2.0, 1e-12);
    EXPECT_GE(s.edgePrecision, 0.95);
    EXPECT_GE(s.edgeRecall, 0.95);
    EXPECT_GE(s.cornerRecall, 0.90);
    EXPECT_EQ(s.filletFeatures, 0);
    // The fixed mask (what the sample planes give when they cannot measure the blur) undoes
    // less of it: the chamfer along the coarse axis stays blurred and recall is lower.
    Options fixed;
    fixed.method.sharpenZAmount = kSharpenZUnmeasured;
    const FeatureScore f = scoreFeatures(truth, findFeatures(viewOfVolume(scan), fixed).features);
    std::printf("sized: edge P %.3f R %.3f; fixed 0.6: edge P %.3f R %.3f\n", s.edgePrecision, s.edgeRecall,
                f.edgePrecision, f.edgeRecall);
    EXPECT_GT(s.edgeRecall, f.edgeRecall + 0.01);
}
