// End-to-end tests of the streaming engine through the tool: byte-identical outputs to
// --in-core on the authors' test volumes for every brick size and thread count, in every input
// format, and the cancel path.
#include "support/slurp.hpp"
#include "support/shared_data.hpp"
#include <gtest/gtest.h>

#include "support/temp_dir.hpp"

#include <sys/wait.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

namespace fs = std::filesystem;

namespace {

struct Result {
    int exitCode;
    std::string err;
};

using sharpct_test::slurp;

class StreamCli : public sharpct_test::TempDirTest {
protected:
    StreamCli() : TempDirTest("sharpct-scli") {}

    Result run(const std::string& args) {
        const fs::path err = mDir / "stderr.txt";
        const std::string cmd = std::string(SHARPCT_CLI) + " " + args + " >/dev/null 2>" + err.string();
        const int status = std::system(cmd.c_str());
        Result r{WIFEXITED(status) ? WEXITSTATUS(status) : -1, slurp(err)};
        fs::remove(err);
        return r;
    }

    /// Outputs of a run, with summary.json reduced to its counts (timings differ).
    std::vector<std::string> outputs(const fs::path& dir) {
        std::vector<std::string> out;
        for (const char* f : {"features.ply", "vertices.ply", "mesh.ply", "gradients.h5", "features.vtp", "vertices.vtp"})
            out.push_back(slurp(dir / f));
        const std::string s = slurp(dir / "summary.json");
        const std::size_t a = s.find("\"counts\""), b = s.find('}', a);
        out.push_back(s.substr(a, b - a));
        return out;
    }

    void expectSameOutputs(const fs::path& a, const fs::path& b, const std::string& what) {
        const auto x = outputs(a), y = outputs(b);
        ASSERT_FALSE(x[0].empty()) << what;
        for (std::size_t i = 0; i < x.size(); ++i) EXPECT_TRUE(x[i] == y[i]) << what << " output " << i;
    }
};

const std::string kAll = " --write features,vertices,mesh,gradients --vtp -q";

}  // namespace

TEST_F(StreamCli, SharedVolumesAreByteIdenticalToInCoreForEveryBrickAndThreadCount) {
    SHARPCT_REQUIRE_SHARED_DATA();
    const fs::path data = SHARPCT_TESTDATA_DIR;
    int files = 0;
    for (const auto& e : fs::directory_iterator(data)) {
        const std::string name = e.path().filename().string();
        if (e.path().extension() != ".nrrd" || name.find(".grad.") != std::string::npos) continue;
        const fs::path ref = mDir / (name + "-incore");
        ASSERT_EQ(run("run " + e.path().string() + " --in-core -o " + ref.string() + kAll).exitCode, 0)
            << name;
        for (const char* brick : {"8", "16", "23", "37", "64", "10,10,10"}) {
            for (const char* threads : {"1", "2"}) {
                const fs::path out = mDir / (name + "-" + brick + "-" + threads);
                const Result r = run("run " + e.path().string() + " --brick " + brick +
                                     " --threads " + threads + " -o " + out.string() + kAll);
                ASSERT_EQ(r.exitCode, 0) << name << ": " << r.err;
                expectSameOutputs(ref, out, name + " brick " + brick + " threads " + threads);
                fs::remove_all(out);
            }
        }
        ++files;
    }
    EXPECT_GE(files, 19);
}

TEST_F(StreamCli, EveryInputFormatGivesTheSameOutputs) {
    const fs::path src = mDir / "flange.nrrd";
    ASSERT_EQ(run("synth flange -o " + src.string() + " --dims 48,44,40 --dtype uint16 --noise 40 --no-exact").exitCode, 0);
    struct Format {
        std::string name, convertTo, inputSpec;
    };
    const std::vector<Format> formats = {
        {"nrrd-gzip", (mDir / "g.nrrd").string() + " --format nrrd-gzip", (mDir / "g.nrrd").string()},
        {"raw", (mDir / "v.raw").string(),
         (mDir / "v.raw").string() + " --raw-dims 48,44,40 --raw-type uint16 --raw-spacing 0.2,0.2,0.4 --isovalue 25000"},
        {"raw-nhdr", (mDir / "w.raw").string(), (mDir / "w.nhdr").string()},
        // Naming the header: the samples go to x.raw beside it, not into the header itself.
        {"raw-named-by-header", (mDir / "x.nhdr").string() + " --format raw", (mDir / "x.nhdr").string()},
        {"mha", (mDir / "v.mha").string(), (mDir / "v.mha").string()},
        {"mhd", (mDir / "v.mhd").string(), (mDir / "v.mhd").string()},
        {"hdf5", (mDir / "v.h5").string(), (mDir / "v.h5").string()},
        {"hdf5-named", (mDir / "n.h5").string(), (mDir / "n.h5").string() + ":/volume"},
        {"tiff", (mDir / "tiff").string() + " --format tiff",
         (mDir / "tiff").string() + " --spacing 0.2,0.2,0.4 --isovalue 25000"},
    };
    const fs::path ref = mDir / "ref";
    Result r = run("run " + src.string() + " --in-core -o " + ref.string() + kAll);
    ASSERT_EQ(r.exitCode, 0) << r.err;
    for (const Format& f : formats) {
        r = run("convert " + src.string() + " " + f.convertTo);
        ASSERT_EQ(r.exitCode, 0) << f.name << ": " << r.err;
        const fs::path out = mDir / ("out-" + f.name);
        r = run("run " + f.inputSpec + " --brick 16 -o " + out.string() + kAll);
        ASSERT_EQ(r.exitCode, 0) << f.name << ": " << r.err;
        // Geometry matters for the world positions: TIFF and headerless raw get their spacing
        // (and the isovalue the NRRD header carried) from the options above.
        expectSameOutputs(ref, out, f.name);
    }
}

TEST_F(StreamCli, AFailureInAMiddleBrickLeavesNoOutputs) {
    const fs::path src = mDir / "cube.nrrd";
    ASSERT_EQ(run("synth cube -o " + src.string() + " --dims 40,40,80 --no-exact").exitCode, 0);
    const fs::path out = mDir / "out";
    const Result r = run("run " + src.string() + " --brick 16 --inject-failure 3 -o " + out.string() + kAll);
    EXPECT_EQ(r.exitCode, 2) << r.err;
    EXPECT_NE(r.err.find("sharpct: error: feature stage, brick x[0,16) y[0,16) z["), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("injected failure"), std::string::npos) << r.err;
    EXPECT_TRUE(!fs::exists(out) || fs::is_empty(out)) << "partial outputs left in " << out;
}

TEST_F(StreamCli, TooSmallMemoryLimitFailsBeforeWritingAnything) {
    const fs::path src = mDir / "wide.nrrd";
    ASSERT_EQ(run("synth cube -o " + src.string() + " --dims 400,400,24 --no-exact").exitCode, 0);
    const fs::path out = mDir / "out";
    // 24M leaves nothing past the reserve (with more, the slices would be cut into columns).
    const Result r = run("run " + src.string() + " --memory-limit 24M -o " + out.string());
    EXPECT_EQ(r.exitCode, 2);
    EXPECT_NE(r.err.find("--memory-limit 24 MiB is too small for 400x400 slices"), std::string::npos) << r.err;
    EXPECT_TRUE(!fs::exists(out) || fs::is_empty(out));
}

TEST_F(StreamCli, MeshVtpIsTheSameBytesForEveryBrickThreadCountAndEngine) {
    const fs::path src = mDir / "flange.nrrd";
    ASSERT_EQ(run("synth flange -o " + src.string() + " --dims 48,44,40 --no-exact").exitCode, 0);
    const std::string args = " --write mesh --mesh-format vtp -q -o ";
    const fs::path ref = mDir / "ref";
    ASSERT_EQ(run("run " + src.string() + " --in-core" + args + ref.string()).exitCode, 0);
    const std::string expected = slurp(ref / "mesh.vtp");
    ASSERT_GT(expected.size(), 10000u);
    for (const char* options : {" --brick 8 --threads 1", " --brick 23 --threads 2", " --brick 10,10,10"}) {
        const fs::path out = mDir / "out";
        const Result r = run("run " + src.string() + options + args + out.string());
        ASSERT_EQ(r.exitCode, 0) << options << ": " << r.err;
        EXPECT_TRUE(slurp(out / "mesh.vtp") == expected) << options;
        fs::remove_all(out);
    }
}

TEST_F(StreamCli, AmbiguousCubesMeshTheSameBytesForEveryBrickThreadCountColumnAndEngine) {
    // A noisy unsmoothed scan: cubes of several surface components and tube faces, whose
    // mesh-only vertices come from the cube's own brick (and its neighbours' samples).
    const fs::path src = mDir / "noisy.nrrd";
    ASSERT_EQ(run("synth cube -o " + src.string() + " --dims 48,40,28 --dtype uint16 --noise 3000 --no-exact").exitCode, 0);
    const std::string args = " --smooth 0 --write features,vertices,mesh -q -o ";
    const fs::path ref = mDir / "ref";
    ASSERT_EQ(run("run " + src.string() + " --in-core" + args + ref.string()).exitCode, 0);
    const auto expected = outputs(ref);
    const std::string summary = slurp(ref / "summary.json");
    const auto number = [&](const std::string& key, std::size_t from) {
        return std::stoull(summary.substr(summary.find(':', summary.find("\"" + key + "\"", from)) + 1));
    };
    // More mesh vertices than active cubes: the mesh-only records are there.
    EXPECT_GT(number("vertices", summary.find("\"mesh\": {")), number("active_cubes", 0) + 100);
    for (const char* options : {" --brick 8 --threads 1", " --brick 23 --threads 2", " --brick 5,7,9", " --columns 16,16"}) {
        const fs::path out = mDir / "out";
        const Result r = run("run " + src.string() + options + args + out.string());
        ASSERT_EQ(r.exitCode, 0) << options << ": " << r.err;
        const auto got = outputs(out);
        for (std::size_t i = 0; i < got.size(); ++i) EXPECT_TRUE(got[i] == expected[i]) << options << " output " << i;
        fs::remove_all(out);
    }
    // vertices.ply does not hold them: the same as a run without the mesh.
    const fs::path plain = mDir / "plain";
    ASSERT_EQ(run("run " + src.string() + " --in-core --smooth 0 --write features,vertices -q -o " + plain.string()).exitCode, 0);
    EXPECT_TRUE(slurp(plain / "vertices.ply") == expected[1]);
    EXPECT_TRUE(slurp(plain / "features.ply") == expected[0]);
}

TEST_F(StreamCli, TheMeshIsTheSameWithAndWithoutVerticesPly) {
    // Without vertices.ply the smooth vertices the bounds settle are not solved (their mesh
    // position needs no solve): mesh.ply, features.ply and the counts must not change.
    const fs::path src = mDir / "flange.nrrd";
    ASSERT_EQ(run("synth flange -o " + src.string() + " --dims 48,44,40 --dtype uint16 --noise 40 --no-exact").exitCode, 0);
    const fs::path both = mDir / "both", mesh = mDir / "mesh";
    for (const char* engine : {"", " --in-core"}) {
        ASSERT_EQ(run("run " + src.string() + engine + " --write vertices,mesh -q -o " + both.string()).exitCode, 0);
        ASSERT_EQ(run("run " + src.string() + engine + " --write mesh -q -o " + mesh.string()).exitCode, 0);
        const auto x = outputs(both), y = outputs(mesh);
        EXPECT_GT(x[2].size(), 10000u);
        EXPECT_TRUE(x[0] == y[0]) << "features.ply" << engine;
        EXPECT_TRUE(x[2] == y[2]) << "mesh.ply" << engine;
        EXPECT_TRUE(x.back() == y.back()) << "counts" << engine;
        fs::remove_all(both);
        fs::remove_all(mesh);
    }
}

TEST_F(StreamCli, MeshPlyAndStlHoldTheSameTrianglesAndBadFormatsAreRefused) {
    const fs::path src = mDir / "twocube.nrrd";
    ASSERT_EQ(run("synth twocube -o " + src.string() + " --dims 40,40,40 --no-exact").exitCode, 0);
    const fs::path ply = mDir / "ply", stl = mDir / "stl";
    Result r = run("run " + src.string() + " --write mesh -q -o " + ply.string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    r = run("run " + src.string() + " --write mesh --mesh-format stl -q -o " + stl.string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    const std::string p = slurp(ply / "mesh.ply"), s = slurp(stl / "mesh.stl");
    const std::string summary = slurp(ply / "summary.json");
    const auto count = [&](const std::string& key) {
        const std::size_t at = summary.find("\"" + key + "\"", summary.find("\"mesh\""));
        return std::stoull(summary.substr(summary.find(':', at) + 1));
    };
    const std::uint64_t vertices = count("vertices"), triangles = count("triangles");
    ASSERT_GT(triangles, 1000u);
    const std::size_t end = p.find("end_header\n") + 11;
    char v[11] = {}, f[11] = {};
    std::snprintf(v, sizeof v, "%010llu", static_cast<unsigned long long>(vertices));
    std::snprintf(f, sizeof f, "%010llu", static_cast<unsigned long long>(triangles));
    EXPECT_NE(p.find(std::string("element vertex ") + v + "\n"), std::string::npos);
    EXPECT_NE(p.find(std::string("element face ") + f + "\nproperty list uchar int vertex_indices\n"),
              std::string::npos);
    ASSERT_EQ(p.size(), end + 13 * vertices + 13 * triangles);
    for (std::uint64_t t = 0; t < triangles; ++t) {
        const char* rec = p.data() + end + 13 * vertices + 13 * t;
        ASSERT_EQ(rec[0], 3);
        for (int k = 0; k < 3; ++k) {
            std::int32_t i;
            std::memcpy(&i, rec + 1 + 4 * k, 4);
            ASSERT_GE(i, 0);
            ASSERT_LT(static_cast<std::uint64_t>(i), vertices);
        }
    }
    ASSERT_EQ(s.size(), 84 + 50 * triangles);
    std::uint32_t n;
    std::memcpy(&n, s.data() + 80, 4);
    EXPECT_EQ(n, triangles);
    EXPECT_NE(s.compare(0, 5, "solid"), 0);
    r = run("run " + src.string() + " --write mesh --mesh-format obj -o " + (mDir / "bad").string());
    EXPECT_EQ(r.exitCode, 2);
    EXPECT_NE(r.err.find("--mesh-format: unknown format 'obj'"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(mDir / "bad" / "mesh.ply"));
}
