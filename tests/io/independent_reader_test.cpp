// Checks sharpct's PLY and gradients.h5 files with readers that share no code with sharpct:
// tests/io/check_outputs.py reads them with VTK's vtkPLYReader, with numpy from the PLY
// header text, and with h5py, and compares them to expectations written here as JSON.

#include "sharpct/io/gradients_h5.hpp"
#include "sharpct/io/output_set.hpp"
#include "sharpct/io/ply.hpp"

#include "../../src/io/chunk_codec.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

namespace fs = std::filesystem;
using sharpct::Box;
using sharpct::GridGeometry;
using sharpct::Index3;
using sharpct::IsoVertex;
using sharpct::VertexType;

namespace {

const std::string kPython = "/usr/bin/python3";
const std::string kChecker = std::string(SHARPCT_SOURCE_DIR) + "/tests/io/check_outputs.py";

class IndependentReaderTest : public ::testing::Test {
protected:
    void SetUp() override {
        if (std::system((kPython + " -c 'import vtk, h5py, numpy' >/dev/null 2>&1").c_str()) != 0)
            GTEST_SKIP() << kPython << " with vtk, h5py and numpy not found";
        const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
        mDir = fs::temp_directory_path() /
               ("sharpct-independent-" + std::to_string(::getpid()) + "-" + info->name());
        fs::remove_all(mDir);
        fs::create_directories(mDir);
    }
    void TearDown() override {
        if (!mDir.empty()) fs::remove_all(mDir);
    }

    /// Runs the checker with args; returns its exit status, its JSON report in report.
    int runChecker(const std::string& args, nlohmann::json* report = nullptr) {
        const fs::path out = mDir / "report.json";
        const std::string cmd = kPython + " " + kChecker + " " + args + " > " + out.string();
        const int status = std::system(cmd.c_str());
        std::ifstream in(out);
        const std::string text((std::istreambuf_iterator<char>(in)),
                               std::istreambuf_iterator<char>());
        if (report) *report = nlohmann::json::parse(text, nullptr, false);
        if (status != 0) std::cerr << cmd << "\n" << text << "\n";
        return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    }

    fs::path mDir;
};

// 19 vertices: the count field 0000000019 holds a 9, which a reader that took the leading
// zeros for octal would misread (and fail on).
std::vector<IsoVertex> knownVertices() {
    std::vector<IsoVertex> out;
    for (int n = 0; n < 19; ++n) {
        IsoVertex v;
        v.cube = {n, 2 * n, 3 * n + 1};
        v.positionMm = {0.1 * n + 0.05, -12.375 + 0.7 * n, 250.0 + 0.013 * n};
        v.type = static_cast<VertexType>(1 + n % 3);
        if (v.type == VertexType::Edge) v.direction = {0.0f, 0.6f, 0.8f};
        v.selectedCount = static_cast<std::uint8_t>(n * 13 % 256);
        out.push_back(v);
    }
    return out;
}

nlohmann::json plyExpectation(const std::vector<IsoVertex>& vertices,
                              const std::vector<std::string>& comments) {
    nlohmann::json list = nlohmann::json::array();
    for (const IsoVertex& v : vertices) {
        list.push_back({{"position", {v.positionMm[0], v.positionMm[1], v.positionMm[2]}},
                        {"type", static_cast<int>(v.type)},
                        {"direction", {v.direction[0], v.direction[1], v.direction[2]}},
                        {"cube", {v.cube.x, v.cube.y, v.cube.z}},
                        {"gradients", v.selectedCount}});
    }
    return {{"comments", comments}, {"vertices", list}};
}

GridGeometry smallGeometry() {
    GridGeometry g;
    g.dims = {5, 4, 3};
    g.spacingMm = {0.5, 0.75, 2.0};
    g.originMm = {1.0, -2.0, 30.5};
    return g;
}

float gradientValue(const Index3& p, int c) {
    return static_cast<float>(p.x) - 0.5f * static_cast<float>(p.y) +
           10.0f * static_cast<float>(p.z) + 0.1f * static_cast<float>(c);
}
std::uint8_t reliableValue(const Index3& p) {
    return static_cast<std::uint8_t>((p.x + p.y + p.z) % 2);
}

// Writes the field in two boxes and returns its expectation.
nlohmann::json writeGradients(const fs::path& path, const GridGeometry& g) {
    sharpct::io::GradientH5Writer w(path, g);
    for (const Box& b : {Box{{0, 0, 0}, {5, 4, 2}}, Box{{0, 0, 2}, {5, 4, 3}}}) {
        std::vector<float> grad;
        std::vector<std::uint8_t> rel;
        sharpct::forEach(b, [&](const Index3& p) {
            for (int c = 0; c < 3; ++c) grad.push_back(gradientValue(p, c));
            rel.push_back(reliableValue(p));
        });
        w.writeBox(b, grad.data(), rel.data());
    }
    w.close();
    std::vector<double> grad;
    std::vector<int> rel;
    sharpct::forEach(g.vertexBox(), [&](const Index3& p) {
        // The file holds world axes (D g).
        const sharpct::Vec3d world =
            g.worldVector({gradientValue(p, 0), gradientValue(p, 1), gradientValue(p, 2)});
        for (int c = 0; c < 3; ++c) grad.push_back(world[c]);
        rel.push_back(reliableValue(p));
    });
    nlohmann::json e = {{"dims", {g.dims.x, g.dims.y, g.dims.z}},
                        {"spacing", g.spacingMm},
                        {"origin", g.originMm},
                        {"gradient", grad},
                        {"reliable", rel}};
    if (!g.axisAligned()) {
        std::vector<double> d;
        for (const auto& axis : g.directions) d.insert(d.end(), axis.begin(), axis.end());
        e["directions"] = d;
    }
    return e;
}

// smallGeometry turned about z and flipped along z: grid x along world y, grid y along world
// -x, grid z along world -z.
GridGeometry rotatedGeometry() {
    GridGeometry g = smallGeometry();
    g.directions = {{{0.0, 1.0, 0.0}, {-1.0, 0.0, 0.0}, {0.0, 0.0, -1.0}}};
    return g;
}

void writePly(const fs::path& path, const std::vector<IsoVertex>& vertices,
              const std::string& comment) {
    sharpct::io::PlyPointWriter w(path, comment);
    w.write(vertices.data(), vertices.size());
    w.close();
}

void writeJson(const fs::path& path, const nlohmann::json& j) {
    std::ofstream out(path);
    out << j.dump(1);
}

}  // namespace

TEST_F(IndependentReaderTest, VtkNumpyAndH5pyReadWhatWeWrote) {
    const auto vertices = knownVertices();
    const fs::path ply = mDir / "features.ply", h5 = mDir / "gradients.h5",
                   expect = mDir / "expect.json";
    writePly(ply, vertices, "sharpct test\nsecond line");
    nlohmann::json e;
    e["tolerance"] = 1e-6;
    e["ply"] = plyExpectation(vertices, {"sharpct test", "second line"});
    e["h5"] = writeGradients(h5, smallGeometry());
    writeJson(expect, e);

    nlohmann::json report;
    ASSERT_EQ(runChecker("--ply " + ply.string() + " --h5 " + h5.string() + " --expect-json " +
                             expect.string(),
                         &report),
              0);
    EXPECT_EQ(report["ply"][0]["vertices"], 19);
    EXPECT_EQ(report["ply"][0]["edge"], 6);
    EXPECT_EQ(report["h5"]["vertices"], 60);
    EXPECT_EQ(report["h5"]["vtk"]["read"], "whole grid") << report.dump(1);
    EXPECT_EQ(report["h5"]["vtk"]["point_arrays"],
              (std::vector<std::string>{"gradient", "reliable"}));
}

// The file read as VTKHDF by vtkHDFReader: dims, spacing, origin, direction matrix, both point
// arrays against h5py, and world positions of the corners against origin + D (index * spacing),
// for a grid that is rotated and flipped.
TEST_F(IndependentReaderTest, VtkHdfReaderReadsARotatedGridAsH5pyDoes) {
    const fs::path h5 = mDir / "gradients.h5", expect = mDir / "expect.json";
    nlohmann::json e;
    e["h5"] = writeGradients(h5, rotatedGeometry());
    writeJson(expect, e);
    nlohmann::json report;
    ASSERT_EQ(runChecker("--h5 " + h5.string() + " --expect-json " + expect.string(), &report),
              0);
    EXPECT_EQ(report["h5"]["directions"].size(), 9u) << report.dump(1);
    EXPECT_EQ(report["h5"]["vtk"]["point_arrays"],
              (std::vector<std::string>{"gradient", "reliable"}));
}

// Noisy gradients (planes 0, 1), a linear field (plane 2) and zeros (plane 3), one chunk a
// plane, written with deflate: chunks whose byte planes are stored blocks, Huffman-coded
// literals (sharpct's deflate writer) and zlib's LZ77, which h5py and vtkHDFReader decode.
TEST_F(IndependentReaderTest, VtkAndH5pyDecodeEveryPlaneCodingOfADeflatedFile) {
    GridGeometry g;
    g.dims = {48, 40, 4};
    g.spacingMm = {0.5, 0.5, 1.0};
    std::uint64_t state = 12345;
    const auto noise = [&state] {
        state = state * 6364136223846793005ull + 1442695040888963407ull;
        const double u = static_cast<double>(state >> 11) / 9007199254740992.0;
        return static_cast<float>(std::ldexp(u - 0.5, static_cast<int>(state >> 60) % 6 + 4));
    };
    std::vector<float> grad;
    std::vector<std::uint8_t> rel;
    sharpct::forEach(g.vertexBox(), [&](const Index3& p) {
        for (int c = 0; c < 3; ++c)
            grad.push_back(p.z < 2    ? noise()
                           : p.z == 2 ? 0.25f * float(p.x + c) - 0.5f * float(p.y)
                                      : 0.0f);
        rel.push_back(p.z < 2 ? static_cast<std::uint8_t>(state >> 63) : 0);
    });
    // The chunk codec's choices for the planes' gradient bytes.
    const std::size_t plane = 3 * 48 * 40;
    std::vector<sharpct::io::detail::PlaneCoding> codings;
    sharpct::io::detail::ChunkDeflater deflater(1);
    for (int z = 0; z < 4; ++z) {
        std::vector<std::uint8_t> bytes(plane * sizeof(float)), out;
        std::memcpy(bytes.data(), grad.data() + z * plane, bytes.size());
        ASSERT_TRUE(deflater.encode(bytes.data(), bytes.size(), 4, 3, out));
        const auto& chosen = deflater.planeCodings();
        codings.insert(codings.end(), chosen.begin(), chosen.end());
    }
    for (const auto kind : {sharpct::io::detail::PlaneCoding::Stored,
                            sharpct::io::detail::PlaneCoding::Literals,
                            sharpct::io::detail::PlaneCoding::Lz})
        EXPECT_NE(std::count(codings.begin(), codings.end(), kind), 0) << int(kind);

    const fs::path h5 = mDir / "gradients.h5", expect = mDir / "expect.json";
    {
        sharpct::io::GradientH5Writer w(h5, g, sharpct::io::GradientCompression{1});
        w.writeBox(g.vertexBox(), grad.data(), rel.data());
        w.close();
    }
    nlohmann::json e;
    e["tolerance"] = 0.0;
    e["h5"] = {{"dims", {g.dims.x, g.dims.y, g.dims.z}}, {"spacing", g.spacingMm},
               {"origin", g.originMm}, {"gradient", std::vector<double>(grad.begin(), grad.end())},
               {"reliable", std::vector<int>(rel.begin(), rel.end())}};
    writeJson(expect, e);
    nlohmann::json report;
    ASSERT_EQ(runChecker("--h5 " + h5.string() + " --expect-json " + expect.string(), &report), 0);
    EXPECT_EQ(report["h5"]["gradient_compression"], "gzip") << report.dump(1);
    EXPECT_EQ(report["h5"]["vtk"]["read"], "whole grid") << report.dump(1);
    EXPECT_EQ(report["h5"]["vtk"]["point_arrays"],
              (std::vector<std::string>{"gradient", "reliable"}));
}

TEST_F(IndependentReaderTest, CheckerCatchesAWrongVtkHdfDirection) {
    // The identity as /VTKHDF's Direction of a rotated grid: VTK would place it wrongly.
    const fs::path h5 = mDir / "gradients.h5", script = mDir / "break.py";
    writeGradients(h5, rotatedGeometry());
    std::ofstream(script) << "import h5py, numpy as np\n"
                             "with h5py.File('" << h5.string() << "', 'r+') as f:\n"
                             "    f['VTKHDF'].attrs['Direction'] = np.eye(3).ravel()\n";
    ASSERT_EQ(std::system((kPython + " " + script.string()).c_str()), 0);
    nlohmann::json report;
    EXPECT_EQ(runChecker("--h5 " + h5.string() + " 2>/dev/null", &report), 1);
    ASSERT_FALSE(report["problems"].empty()) << report.dump(1);
    bool named = false, placed = false;
    for (const auto& p : report["problems"]) {
        named = named || p.get<std::string>().find("attribute 'Direction'") != std::string::npos;
        placed = placed || p.get<std::string>().find("world position") != std::string::npos;
    }
    EXPECT_TRUE(named) << report.dump(1);
    EXPECT_TRUE(placed) << report.dump(1);
}

TEST_F(IndependentReaderTest, CheckerCatchesAWrongExpectation) {
    // The checker must be able to fail: a value off by far more than the tolerance.
    const auto vertices = knownVertices();
    const fs::path ply = mDir / "features.ply", h5 = mDir / "gradients.h5",
                   expect = mDir / "expect.json";
    writePly(ply, vertices, "");
    nlohmann::json e;
    e["ply"] = plyExpectation(vertices, {});
    e["ply"]["vertices"][4]["position"][1] = vertices[4].positionMm[1] + 1e-3;
    e["h5"] = writeGradients(h5, smallGeometry());
    e["h5"]["reliable"][7] = 1 - e["h5"]["reliable"][7].get<int>();
    writeJson(expect, e);
    nlohmann::json report;
    EXPECT_EQ(runChecker("--ply " + ply.string() + " --h5 " + h5.string() + " --expect-json " +
                             expect.string() + " 2>/dev/null",
                         &report),
              1);
    EXPECT_EQ(report["problems"].size(), 2u) << report.dump(1);
}

TEST_F(IndependentReaderTest, DirModeChecksACommittedOutputFolder) {
    const fs::path out = mDir / "run";
    {
        sharpct::io::OutputSet outputs(out);
        auto vertices = knownVertices();
        writePly(outputs.add("vertices.ply"), vertices, "all vertices");
        IsoVertex feature = vertices[1];
        feature.cube = {3, 2, 1};  // the last cube of the 5x4x3 grid
        const std::vector<IsoVertex> features = {feature};
        writePly(outputs.add("features.ply"), features, "features");
        writeGradients(outputs.add("gradients.h5"), smallGeometry());
        // vertices.ply has cubes outside this small grid; the checker must notice that.
        outputs.commit();
    }
    nlohmann::json report;
    EXPECT_EQ(runChecker("--dir " + out.string(), &report), 1);
    ASSERT_EQ(report["problems"].size(), 1u) << report.dump(1);
    EXPECT_NE(report["problems"][0].get<std::string>().find("vertices.ply"), std::string::npos);

    fs::remove(out / "vertices.ply");
    ASSERT_EQ(runChecker("--dir " + out.string(), &report), 0);
    EXPECT_EQ(report["dir"]["features.ply"]["vertices"], 1);
    EXPECT_EQ(report["dir"]["gradients.h5"]["dims"], (std::vector<int>{5, 4, 3}));

    // A leftover temporary means a run did not finish cleanly.
    std::ofstream(out / ".features.ply.tmp-1-0") << "x";
    EXPECT_EQ(runChecker("--dir " + out.string(), &report), 1);
}
