// End-to-end tests of the sharpct tool: outputs, determinism, and every kind of bad input
// (clear message naming the file, exit code 2, no output left behind).
#include "sharpct/io/nrrd.hpp"
#include "sharpct/io/output_set.hpp"
#include "sharpct/synth.hpp"
#include "sharpct/version.hpp"

#include "support/slurp.hpp"
#include "support/shared_data.hpp"
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "support/temp_dir.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <random>
#include <set>
#include <sstream>
#include <string>

using namespace sharpct;
namespace fs = std::filesystem;

namespace {

struct Result {
    int exitCode;
    std::string out, err;
};

using sharpct_test::slurp;

/// Each of `files` in `reference` is non-empty and byte-identical in every folder of `others`.
void expectSameFiles(const fs::path& reference, std::initializer_list<fs::path> others,
                     std::initializer_list<const char*> files) {
    for (const char* f : files) {
        const std::string ref = slurp(reference / f);
        EXPECT_FALSE(ref.empty()) << f;
        for (const fs::path& o : others) EXPECT_EQ(ref, slurp(o / f)) << o << " " << f;
    }
}

class Cli : public sharpct_test::TempDirTest {
protected:
    Cli() : TempDirTest("sharpct-cli") {}

    Result run(const std::string& args) {
        const fs::path out = mDir / "stdout.txt", err = mDir / "stderr.txt";
        const std::string cmd = std::string(SHARPCT_CLI) + " " + args + " >" + out.string() +
                                " 2>" + err.string();
        const int status = std::system(cmd.c_str());
        Result r{WIFEXITED(status) ? WEXITSTATUS(status) : -1, slurp(out), slurp(err)};
        fs::remove(out);
        fs::remove(err);
        return r;
    }

    /// A small volume with a sharp cube inside, as float NRRD.
    fs::path smallCube(const std::string& name = "cube.nrrd") {
        SynthSpec spec = defaultSynthSpec("cube");
        spec.dims = {40, 40, 40};
        const fs::path p = mDir / name;
        io::writeNrrd(p, synthesize(spec).scalar);
        return p;
    }

    /// Write a NRRD header + raw bytes by hand.
    fs::path writeRaw(const std::string& name, const std::string& header, const std::string& body) {
        const fs::path p = mDir / name;
        std::ofstream f(p, std::ios::binary);
        f << header << "\n" << body;
        return p;
    }

    bool emptyOrMissing(const fs::path& dir) { return !fs::exists(dir) || fs::is_empty(dir); }
};

std::string floatBytes(const std::vector<float>& v) {
    return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(float));
}

}  // namespace

TEST_F(Cli, RunWritesEveryOutputAndAnIndependentReaderAcceptsThem) {
    const fs::path in = smallCube();
    const Result r = run("run " + in.string() + " -o " + (mDir / "out").string() +
                         " --write features,vertices,gradients --quiet");
    ASSERT_EQ(r.exitCode, 0) << r.err;
    EXPECT_TRUE(r.err.empty()) << r.err;  // --quiet
    for (const char* f : {"features.ply", "vertices.ply", "gradients.h5", "summary.json"})
        EXPECT_TRUE(fs::exists(mDir / "out" / f)) << f;
    // No temporary file is left next to the outputs.
    for (const auto& e : fs::directory_iterator(mDir / "out"))
        EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << e.path();
    // VTK's PLY reader and h5py read them (tests/io/check_outputs.py --dir).
    const std::string check = "/usr/bin/python3 " + std::string(SHARPCT_SOURCE_DIR) +
                              "/tests/io/check_outputs.py --dir " + (mDir / "out").string() +
                              " > " + (mDir / "check.json").string();
    EXPECT_EQ(std::system(check.c_str()), 0) << slurp(mDir / "check.json");
    const std::string summary = slurp(mDir / "out" / "summary.json");
    EXPECT_NE(summary.find("\"isovalue_source\": \"header\""), std::string::npos) << summary;
    EXPECT_NE(summary.find("\"features_corner\": 8"), std::string::npos) << summary;
}

TEST_F(Cli, OutputsAreByteIdenticalAcrossRunsAndThreadCounts) {
    const fs::path in = smallCube();
    const std::string common = "run " + in.string() + " --write features,vertices,gradients -q -o ";
    ASSERT_EQ(run(common + (mDir / "a").string() + " --threads 1").exitCode, 0);
    ASSERT_EQ(run(common + (mDir / "b").string() + " --threads 2").exitCode, 0);
    ASSERT_EQ(run(common + (mDir / "c").string() + " --threads 2").exitCode, 0);
    expectSameFiles(mDir / "a", {mDir / "b", mDir / "c"},
                    {"features.ply", "vertices.ply", "gradients.h5"});
}

TEST_F(Cli, GradientsCompressionIsRecordedAndEveryStorageReadsBackTheSameValues) {
    const fs::path in = smallCube();
    std::ofstream(mDir / "deflate3.ini") << "gradients-compression = deflate:3\n";
    const std::string common = "run " + in.string() + " --write features,gradients -q --brick 16 -o ";
    const std::vector<std::pair<std::string, std::string>> runs = {
        {"none", ""},  // auto: a distance field (its planes want LZ77, which costs time)
        {"deflate:1", " --gradients-compression deflate"},
        {"deflate:6", " --gradients-compression deflate:6"},
        {"deflate:3", " --config " + (mDir / "deflate3.ini").string()},
        {"none", " --gradients-compression none --in-core"},
        {"deflate:1", " --gradients-compression deflate:1 --in-core --threads 1"},
    };
    std::string dirs;
    for (std::size_t i = 0; i < runs.size(); ++i) {
        const auto& [storage, option] = runs[i];
        const fs::path out = mDir / ("g" + std::to_string(i));
        const Result r = run(common + out.string() + option);
        ASSERT_EQ(r.exitCode, 0) << option << ": " << r.err;
        const nlohmann::json summary = nlohmann::json::parse(slurp(out / "summary.json"));
        EXPECT_EQ(summary["gradients"]["compression"], storage) << option;
        dirs += " " + out.string();
    }
    // Streaming in bricks and in-core (one box) give the same bytes for each storage.
    expectSameFiles(mDir / "g0", {mDir / "g4"}, {"gradients.h5"});
    expectSameFiles(mDir / "g1", {mDir / "g5"}, {"gradients.h5"});
    // auto on a scan (a blurred, noisy phantom): deflate, as fast as none there.
    const fs::path scan = mDir / "scan.nrrd";
    ASSERT_EQ(run("phantom box -o " + scan.string() + " --dims 40,40,40 --psf 0.8 --noise 0.01").exitCode, 0);
    ASSERT_EQ(run("run " + scan.string() + " --write features,gradients -q -o " + (mDir / "scan").string()).exitCode, 0);
    EXPECT_EQ(nlohmann::json::parse(slurp(mDir / "scan" / "summary.json"))["gradients"]["compression"], "deflate:1");
    // Anything else is refused by name before any output exists.
    for (const char* bad : {"deflate:0", "deflate:10", "gzip", "lz4"}) {
        const fs::path out = mDir / "bad";
        const Result r = run(common + out.string() + " --gradients-compression " + bad);
        EXPECT_EQ(r.exitCode, 2) << bad;
        EXPECT_NE(r.err.find("--gradients-compression '" + std::string(bad) + "'"), std::string::npos) << r.err;
        EXPECT_TRUE(emptyOrMissing(out)) << bad;
    }
    // h5py sees each storage's filters and the same values in all of them.
    const std::string script =
        "import sys, h5py, numpy as np\n"
        "expected = [(None, None, False), ('gzip', 1, True), ('gzip', 6, True), ('gzip', 3, True),\n"
        "            (None, None, False), ('gzip', 1, True)]\n"
        "ref = None\n"
        "for d, (comp, level, shuffle) in zip(sys.argv[1:], expected):\n"
        "    with h5py.File(d + '/gradients.h5', 'r') as f:\n"
        "        g, r = f['gradient'], f['reliable']\n"
        "        assert (g.compression, g.compression_opts, g.shuffle) == (comp, level, shuffle), (d, g.compression)\n"
        "        assert r.compression == comp and not r.shuffle, d\n"
        "        values = (g[...], r[...])\n"
        "    assert np.count_nonzero(values[1]) > 0 and np.abs(values[0]).max() > 0, d\n"
        "    if ref is None: ref = values\n"
        "    assert np.array_equal(ref[0], values[0]) and np.array_equal(ref[1], values[1]), d\n"
        "print('ok')\n";
    if (std::system("/usr/bin/python3 -c 'import h5py, numpy' >/dev/null 2>&1") != 0)
        GTEST_SKIP() << "/usr/bin/python3 with h5py and numpy not found";
    std::ofstream(mDir / "read.py") << script;
    const std::string cmd = "/usr/bin/python3 " + (mDir / "read.py").string() + dirs + " > " +
                            (mDir / "read.txt").string() + " 2>&1";
    EXPECT_EQ(std::system(cmd.c_str()), 0) << slurp(mDir / "read.txt");
    // VTK's VTKHDF reader and the PLY checks on the compressed file (tests/io/check_outputs.py).
    const std::string check = "/usr/bin/python3 " + std::string(SHARPCT_SOURCE_DIR) +
                              "/tests/io/check_outputs.py --dir " + (mDir / "g2").string() + " > " +
                              (mDir / "check.json").string();
    EXPECT_EQ(std::system(check.c_str()), 0) << slurp(mDir / "check.json");
}

TEST_F(Cli, BandLimitedRunsWriteTheSameVerticesAndFeatures) {
    // Without gradients.h5 the work is band-limited; with it every vertex is computed. The
    // isosurface vertices and the features must not notice, whatever the threads.
    const fs::path in = smallCube();
    const std::string common = "run " + in.string() + " -q -o ";
    ASSERT_EQ(run(common + (mDir / "full").string() + " --write features,vertices,gradients").exitCode, 0);
    ASSERT_EQ(run(common + (mDir / "b1").string() + " --write features,vertices --threads 1").exitCode, 0);
    ASSERT_EQ(run(common + (mDir / "b2").string() + " --write features,vertices --threads 2").exitCode, 0);
    expectSameFiles(mDir / "full", {mDir / "b1", mDir / "b2"}, {"features.ply", "vertices.ply"});
    EXPECT_NE(slurp(mDir / "b1" / "summary.json").find("\"band_limited\": true"), std::string::npos);
    EXPECT_NE(slurp(mDir / "full" / "summary.json").find("\"band_limited\": false"), std::string::npos);
}

TEST_F(Cli, SinglePassBaselineReadsAndDifferentiatesOnly) {
    const fs::path in = smallCube();
    const Result r = run("run " + in.string() + " --single-pass -q -o " + (mDir / "sp").string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    EXPECT_FALSE(fs::exists(mDir / "sp" / "features.ply"));
    const std::string s = slurp(mDir / "sp" / "summary.json");
    EXPECT_NE(s.find("\"mode\": \"single-pass\""), std::string::npos) << s;
    EXPECT_NE(s.find("\"voxels\": 64000"), std::string::npos) << s;
    EXPECT_NE(s.find("\"gradient\""), std::string::npos) << s;  // the central differences ran
    // It is a streaming baseline: with --in-core it is refused before any output.
    const Result bad = run("run " + in.string() + " --single-pass --in-core -q -o " + (mDir / "x").string());
    EXPECT_EQ(bad.exitCode, 2);
    EXPECT_NE(bad.err.find("--single-pass"), std::string::npos) << bad.err;
    EXPECT_TRUE(emptyOrMissing(mDir / "x"));
}

namespace {

/// The text after `"key": ` in a summary, up to the next comma or newline.
std::string summaryField(const std::string& summary, const std::string& key) {
    const std::size_t a = summary.find("\"" + key + "\": ");
    if (a == std::string::npos) return {};
    const std::size_t b = a + key.size() + 4;
    return summary.substr(b, summary.find_first_of(",\n", b) - b);
}

}  // namespace

TEST_F(Cli, GivenIsovalueTheVolumeIsReadOnce) {
    // The header gives the isovalue, so there is no statistics pass: the default minimum
    // gradient and smoothing read their 32 sample planes of the 40, then the main pass reads
    // the volume once and finds the value range as it goes. Given the same minimum gradient and
    // smoothing (none: the field is a distance function), the run reads the volume alone, and
    // finds the same range and the same outputs.
    const fs::path in = smallCube();
    const std::string common = "run " + in.string() + " --write features,vertices -q -o ";
    ASSERT_EQ(run(common + (mDir / "two").string()).exitCode, 0);
    const std::string two = slurp(mDir / "two" / "summary.json");
    const std::string minGradient = summaryField(two, "min_gradient");
    ASSERT_FALSE(minGradient.empty()) << two;
    EXPECT_EQ(summaryField(two, "bytes_read"), std::to_string((40 + 32) * 40 * 40 * 4));

    EXPECT_NE(two.find("\"sigma_voxels\": [\n      0.0,\n      0.0,\n      0.0\n    ]"), std::string::npos) << two;
    ASSERT_EQ(run(common + (mDir / "one").string() + " --min-gradient " + minGradient + " --smooth 0").exitCode, 0);
    const std::string one = slurp(mDir / "one" / "summary.json");
    EXPECT_EQ(summaryField(one, "bytes_read"), std::to_string(40 * 40 * 40 * 4));
    EXPECT_EQ(summaryField(one, "min_gradient"), minGradient);
    const std::size_t range = two.find("\"value_range\"");
    ASSERT_NE(range, std::string::npos);
    EXPECT_EQ(one.substr(one.find("\"value_range\""), 80), two.substr(range, 80));
    expectSameFiles(mDir / "two", {mDir / "one"}, {"features.ply", "vertices.ply"});

    // An isovalue outside the range is still refused, after the pass, and nothing is left.
    const Result r = run(common + (mDir / "bad").string() + " --min-gradient " + minGradient +
                         " --isovalue 1e6");
    EXPECT_EQ(r.exitCode, 2);
    EXPECT_NE(r.err.find("outside the data range"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(in.string()), std::string::npos) << r.err;
    EXPECT_TRUE(emptyOrMissing(mDir / "bad"));
}

TEST_F(Cli, DemoRunsWithoutInputAndIsovalueFallsBackToIso50) {
    const Result demo = run("run -q -o " + (mDir / "demo").string());
    ASSERT_EQ(demo.exitCode, 0) << demo.err;
    EXPECT_NE(slurp(mDir / "demo" / "summary.json").find("builtin:"), std::string::npos);

    // No header hint: ISO-50 between the histogram peaks, reported as such.
    std::string text = slurp(smallCube());
    const std::size_t hint = text.find("isovalue:=");
    ASSERT_NE(hint, std::string::npos);
    text.replace(hint, 2, "x_");  // rename the key so it is no hint any more
    const fs::path noHint = mDir / "nohint.nrrd";
    std::ofstream(noHint, std::ios::binary) << text;
    const Result r = run("run " + noHint.string() + " -o " + (mDir / "o").string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    EXPECT_NE(r.err.find("(iso50)"), std::string::npos) << r.err;
    EXPECT_NE(slurp(mDir / "o" / "summary.json").find("\"isovalue_source\": \"iso50\""),
              std::string::npos);
}

TEST_F(Cli, ConfigFileSetsParametersAndCommandLineWins) {
    const fs::path in = smallCube();
    std::ofstream(mDir / "my.ini") << "alpha2 = 30\nextend-iterations = 1\n";
    const Result r = run("run " + in.string() + " -q -o " + (mDir / "o").string() +
                         " --config " + (mDir / "my.ini").string() + " --extend-iterations 3");
    ASSERT_EQ(r.exitCode, 0) << r.err;
    const std::string s = slurp(mDir / "o" / "summary.json");
    EXPECT_NE(s.find("\"alpha2_deg\": 30.0"), std::string::npos) << s;
    EXPECT_NE(s.find("\"extend_iterations\": 3"), std::string::npos) << s;
    // The shipped configs parse; default.ini is the defaults, paper.ini the paper's values.
    for (const char* cfg : {"default.ini", "paper.ini"}) {
        const Result c = run("run " + in.string() + " --write features,vertices -q -o " + (mDir / cfg).string() +
                             " --config " + std::string(SHARPCT_SOURCE_DIR) + "/configs/" + cfg);
        EXPECT_EQ(c.exitCode, 0) << cfg << ": " << c.err;
    }
    ASSERT_EQ(run("run " + in.string() + " --write features,vertices -q -o " + (mDir / "none").string()).exitCode, 0);
    expectSameFiles(mDir / "none", {mDir / "default.ini"}, {"features.ply", "vertices.ply"});
    // Every parameter, not only those this cube's output depends on.
    const nlohmann::json byDefault = nlohmann::json::parse(slurp(mDir / "none" / "summary.json"))["parameters"];
    const nlohmann::json byFile = nlohmann::json::parse(slurp(mDir / "default.ini" / "summary.json"))["parameters"];
    EXPECT_EQ(byDefault, byFile) << "configs/default.ini is not the defaults: " << nlohmann::json::diff(byDefault, byFile);
    const std::string paper = slurp(mDir / "paper.ini" / "summary.json");
    EXPECT_NE(paper.find("\"reliability\": \"paper\""), std::string::npos) << paper;
    EXPECT_NE(paper.find("\"extend_iterations\": 2"), std::string::npos) << paper;
}

TEST_F(Cli, SynthWritesTheFieldAndItsExactGradients) {
    const fs::path out = mDir / "flange.nrrd";
    const Result r = run("synth flange -o " + out.string() + " --dims 40,40,30 --dtype uint16 --noise 20");
    ASSERT_EQ(r.exitCode, 0) << r.err;
    EXPECT_NE(r.out.find("isovalue 25000"), std::string::npos) << r.out;
    const Volume v = io::readNrrd(out);
    EXPECT_EQ(v.scalarType(), ScalarType::UInt16);
    EXPECT_EQ(v.dims(), (Index3{40, 40, 30}));
    EXPECT_EQ(io::readNrrd(mDir / "flange.grad.nrrd").components(), 3);
    const Result e = run("eval --input " + out.string() + " --exact " + (mDir / "flange.grad.nrrd").string());
    ASSERT_EQ(e.exitCode, 0) << e.err;
    EXPECT_NE(e.out.find("\"religrad\""), std::string::npos);
    const Result info = run("info " + out.string());
    ASSERT_EQ(info.exitCode, 0) << info.err;
    EXPECT_NE(info.out.find("\"suggested_isovalue\": 25000"), std::string::npos) << info.out;
}

// ---- Bad input: message names the file and the problem, exit 2, no output files. ----

struct BadCase {
    std::string label, header, body, expect;
};

TEST_F(Cli, BadInputsFailCleanlyWithoutOutputs) {
    const std::vector<float> okBody(27, 1.0f);
    std::vector<float> nanBody(64, 1.0f);
    nanBody[5] = std::numeric_limits<float>::quiet_NaN();
    std::vector<float> infBody(64, 1.0f);
    infBody[9] = std::numeric_limits<float>::infinity();
    const std::string hdr3 = "NRRD0004\ntype: float\ndimension: 3\nsizes: 3 3 3\nendian: little\nencoding: raw\n";
    const std::string hdr4 = "NRRD0004\ntype: float\ndimension: 3\nsizes: 4 4 4\nendian: little\nencoding: raw\n";
    const std::vector<BadCase> cases = {
        {"truncated", hdr4, floatBytes(okBody), "bytes"},
        {"lying", hdr3, floatBytes(std::vector<float>(40, 1.0f)), "header says"},
        {"badtype", "NRRD0004\ntype: int64\ndimension: 3\nsizes: 3 3 3\nendian: little\nencoding: raw\n",
         std::string(27 * 8, '\0'), "type"},
        {"baddim", "NRRD0004\ntype: float\ndimension: 2\nsizes: 3 9\nendian: little\nencoding: raw\n",
         floatBytes(okBody), "dimension"},
        {"nan", hdr4, floatBytes(nanBody), "NaN"},
        {"inf", hdr4, floatBytes(infBody), "infinite"},
        {"notnrrd", "P5 3 3 255", std::string(9, 'a'), "NRRD"},
        {"encoding", "NRRD0004\ntype: float\ndimension: 3\nsizes: 3 3 3\nendian: little\nencoding: bzip2\n",
         floatBytes(okBody), "bzip2"},
    };
    // With the defaults the statistics pass meets the bad samples; with the isovalue given it
    // reads the range only; with the minimum gradient given too there is no such pass.
    const std::vector<std::string> modes = {"", " --isovalue 1",
                                            " --isovalue 1 --min-gradient 0.01"};
    for (const BadCase& c : cases)
        for (const std::string& mode : modes) {
            const fs::path in = writeRaw(c.label + ".nrrd", c.header, c.body);
            const fs::path out = mDir / ("out-" + c.label);
            SCOPED_TRACE(c.label + mode);
            const Result r = run("run " + in.string() + mode + " -o " + out.string());
            EXPECT_EQ(r.exitCode, 2) << c.label << ": " << r.err;
            EXPECT_NE(r.err.find(in.string()), std::string::npos) << c.label << ": " << r.err;
            EXPECT_NE(r.err.find(c.expect), std::string::npos) << c.label << ": " << r.err;
            EXPECT_TRUE(emptyOrMissing(out)) << c.label;
            // One error line (a warning about the missing spacing may precede it).
            std::istringstream lines(r.err);
            int errors = 0;
            for (std::string line; std::getline(lines, line);)
                errors += line.rfind("sharpct: error: ", 0) == 0;
            EXPECT_EQ(errors, 1) << c.label << ": " << r.err;
        }
}

TEST_F(Cli, MissingFileUnsupportedFormatAndBadIsovalueFailCleanly) {
    const fs::path out = mDir / "out";
    Result r = run("run " + (mDir / "nope.nrrd").string() + " -o " + out.string());
    EXPECT_EQ(r.exitCode, 2);
    EXPECT_NE(r.err.find((mDir / "nope.nrrd").string()), std::string::npos) << r.err;
    EXPECT_TRUE(emptyOrMissing(out));

    std::ofstream(mDir / "scan.xyz") << "hello";
    r = run("run " + (mDir / "scan.xyz").string() + " -o " + out.string());
    EXPECT_EQ(r.exitCode, 2);
    EXPECT_NE(r.err.find("unknown volume format"), std::string::npos) << r.err;
    EXPECT_TRUE(emptyOrMissing(out));

    const fs::path in = smallCube();
    for (const char* iso : {"1e6", "-1e6"}) {
        r = run("run " + in.string() + " --isovalue " + iso + " -o " + out.string());
        EXPECT_EQ(r.exitCode, 2) << iso;
        EXPECT_NE(r.err.find("outside the data range"), std::string::npos) << r.err;
        EXPECT_NE(r.err.find(in.string()), std::string::npos) << r.err;
        EXPECT_TRUE(emptyOrMissing(out));
    }

    r = run("run " + in.string() + " --alpha2 95 -o " + out.string());
    EXPECT_EQ(r.exitCode, 2);
    EXPECT_NE(r.err.find("--alpha2"), std::string::npos) << r.err;
    EXPECT_TRUE(emptyOrMissing(out));

    std::ofstream(mDir / "bad.ini") << "alpha9 = 3\n";
    r = run("run " + in.string() + " --config " + (mDir / "bad.ini").string() + " -o " + out.string());
    EXPECT_EQ(r.exitCode, 2);
    EXPECT_NE(r.err.find("bad.ini"), std::string::npos) << r.err;
    EXPECT_TRUE(emptyOrMissing(out));

    r = run("run " + in.string() + " --write features,meshes -o " + out.string());
    EXPECT_EQ(r.exitCode, 2);
    EXPECT_NE(r.err.find("meshes"), std::string::npos) << r.err;
    EXPECT_TRUE(emptyOrMissing(out));
}

TEST_F(Cli, OptionsOutOfTheirRangeFailByNameWithOneErrorLine) {
    const fs::path in = smallCube();
    const fs::path out = mDir / "out";
    fs::create_directories(mDir / "a-folder.ini");
    {
        std::ofstream big(mDir / "big.ini");
        big << "alpha1 = 5\n" << std::string(1 << 21, '#') << "\n";
    }
    std::ofstream(mDir / "placeholder.ini") << "alpha1 = 5\n%original_token% = 1\n";
    struct Case {
        std::string args, expect;
    };
    const std::vector<Case> cases = {
        {"--config " + (mDir / "a-folder.ini").string(), "is a directory"},
        {"--config /dev/zero", "not a regular file"},
        {"--config " + (mDir / "big.ini").string(), "at most 1 MiB"},
        {"--memory-limit 0.5", "below 1M"},
        {"--memory-limit 1e19", "beyond 4E"},
        {"--memory-limit 1e30", "beyond 4E"},
        {"--threads 2147483647", "--threads"},
        {"--threads 65537 --in-core", "--threads"},
        {"--threads -1", "--threads"},
        {"--spacing 1e-308,1,1", "out of range"},
        {"--spacing 1e-12,1,1", "--spacing must be in 1e-9 .. 1e9 mm"},
        {"--spacing 1,1,inf", "--spacing"},
        {"--edge-turn-ratio -1", "--edge-turn-ratio must be in [0, 10]"},
        {"--edge-turn-ratio 11", "--edge-turn-ratio must be in [0, 10]"},
        {"--threads abc", "run: the argument ('abc') for option '--threads' is invalid"},
        {"--no-such-option", "run: unrecognised option '--no-such-option'"},
        {"--keep-going", "--keep-going: only for a batch"},
        {"--inputs-from " + (mDir / "no-such-list.txt").string(), "no-such-list.txt: cannot open the input list"},
        // Boost's message templates loop for ever on their own placeholders (found by fuzzing).
        {"--threads %value%", "'%value%' cannot be parsed"},
        {"--%canonical_option%", "'%canonical_option%' cannot be parsed"},
        {"--config " + (mDir / "placeholder.ini").string(), "placeholder.ini: '%original_token%' cannot be parsed"},
    };
    for (const Case& c : cases) {
        SCOPED_TRACE(c.args);
        const Result r = run("run " + in.string() + " " + c.args + " -o " + out.string());
        EXPECT_EQ(r.exitCode, 2) << r.err;
        EXPECT_NE(r.err.find(c.expect), std::string::npos) << r.err;
        EXPECT_EQ(r.err.rfind("sharpct: error: ", 0), 0u) << r.err;
        EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
        EXPECT_TRUE(emptyOrMissing(out));
    }
}

TEST_F(Cli, ABatchRunsEachVolumeIntoItsOwnFolderWithTheSameOutputsAsSingleRuns) {
    const fs::path a = smallCube("a.nrrd"), b = smallCube("b.nrrd");
    ASSERT_EQ(run("run -q " + a.string() + " -o " + (mDir / "single").string()).exitCode, 0);
    std::ofstream(mDir / "list.txt") << "# the second volume, from a list\n  " << b.string() << "  \n\n";
    const fs::path out = mDir / "batch";
    const Result r = run("run " + a.string() + " --inputs-from " + (mDir / "list.txt").string() + " -o " + out.string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    expectSameFiles(mDir / "single", {out / "a", out / "b"}, {"features.ply"});
    EXPECT_NE(r.err.find("batch of 2: 2 succeeded"), std::string::npos) << r.err;
    const nlohmann::json j = nlohmann::json::parse(slurp(out / "batch.json"));
    ASSERT_EQ(j["volumes"].size(), 2u);
    EXPECT_EQ(j["volumes"][1]["input"], b.string());
    EXPECT_EQ(j["volumes"][1]["output"], (out / "b").string());
    EXPECT_EQ(j["volumes"][0]["status"], "ok");
    EXPECT_EQ(j["volumes"][0]["counts"]["features_corner"], 8);
    EXPECT_EQ(j["summary"]["ok"], 2);
}

TEST_F(Cli, ABatchChecksEveryHeaderFirstAndRefusesTwoInputsForOneFolder) {
    const fs::path a = smallCube("a.nrrd"), out = mDir / "batch";
    fs::create_directories(mDir / "other");
    const fs::path twin = smallCube("other/a.nrrd");
    for (const auto& [inputs, expect] : std::vector<std::pair<std::string, std::string>>{
             {a.string() + " " + twin.string(), "would both write to " + (out / "a").string()},
             {a.string() + " " + (mDir / "missing.nrrd").string(), "missing.nrrd"}}) {
        SCOPED_TRACE(inputs);
        const Result r = run("run -q " + inputs + " -o " + out.string());
        EXPECT_EQ(r.exitCode, 2);
        EXPECT_EQ(r.err.rfind("sharpct: error: ", 0), 0u) << r.err;
        EXPECT_NE(r.err.find(expect), std::string::npos) << r.err;
        EXPECT_FALSE(fs::exists(out)) << "nothing runs, nothing is created";
    }
}

TEST_F(Cli, ABatchStopsAtAFailureOrWithKeepGoingRunsTheRestAndRecordsEach) {
    const fs::path a = smallCube("a.nrrd"), c = smallCube("c.nrrd");
    // A header that reads, and a NaN in the data: fails in its run, not in the header check.
    std::vector<float> samples(40 * 40 * 40, 0.0f);
    samples[12345] = std::numeric_limits<float>::quiet_NaN();
    const fs::path bad = writeRaw("bad.nrrd",
                                  "NRRD0004\ntype: float\ndimension: 3\nsizes: 40 40 40\nspacings: 1 1 1\n"
                                  "encoding: raw\nendian: little\n",
                                  floatBytes(samples));
    const std::string inputs = a.string() + " " + bad.string() + " " + c.string();
    const fs::path stop = mDir / "stop", go = mDir / "go";
    const Result r1 = run("run -q " + inputs + " -o " + stop.string());
    EXPECT_EQ(r1.exitCode, 2);
    const nlohmann::json j1 = nlohmann::json::parse(slurp(stop / "batch.json"));
    EXPECT_EQ(j1["volumes"][0]["status"], "ok");
    EXPECT_EQ(j1["volumes"][1]["status"], "failed");
    EXPECT_NE(j1["volumes"][1]["error"].get<std::string>().find("bad.nrrd"), std::string::npos);
    EXPECT_EQ(j1["volumes"][2]["status"], "skipped");
    EXPECT_TRUE(emptyOrMissing(stop / "bad"));
    EXPECT_FALSE(fs::exists(stop / "c"));

    const Result r2 = run("run " + inputs + " " + (mDir / "missing.nrrd").string() + " --keep-going -o " + go.string());
    EXPECT_EQ(r2.exitCode, 2);
    const nlohmann::json j2 = nlohmann::json::parse(slurp(go / "batch.json"));
    EXPECT_EQ(j2["summary"]["ok"], 2);
    EXPECT_EQ(j2["summary"]["failed"], 2);
    EXPECT_EQ(j2["volumes"][3]["status"], "failed");
    EXPECT_NE(r2.err.find("batch of 4: 2 succeeded, 2 not"), std::string::npos) << r2.err;
    expectSameFiles(go / "a", {go / "c", stop / "a"}, {"features.ply"});
}

TEST_F(Cli, HelpShowsDefaultsAsWrittenAndTheLogCountsThreadsInEnglish) {
    const Result help = run("run --help");
    ASSERT_EQ(help.exitCode, 0);
    EXPECT_NE(help.out.find("--eigen-threshold arg (=0.1)"), std::string::npos) << help.out;
    EXPECT_EQ(help.out.find("0000000"), std::string::npos) << help.out;
    const Result one = run("run " + smallCube().string() + " --threads 1 -o " + (mDir / "o").string());
    ASSERT_EQ(one.exitCode, 0) << one.err;
    EXPECT_NE(one.err.find(", 1 thread\n"), std::string::npos) << one.err;
}

TEST_F(Cli, OnATerminalTheRunDrawsEachPhaseWithItsShareDoneAndNothingWithQuiet) {
    // script(1) (util-linux) gives the run a terminal; its output comes back on stdout.
    const fs::path in = smallCube();
    for (const bool quiet : {false, true}) {
        SCOPED_TRACE(quiet);
        const std::string cli = std::string(SHARPCT_CLI) + " run " + in.string() + (quiet ? " -q" : "") +
                                " -o " + (mDir / (quiet ? "q" : "p")).string();
        const fs::path out = mDir / "tty.txt";
        const std::string cmd = "script -qec '" + cli + "' /dev/null >" + out.string() + " 2>&1";
        ASSERT_EQ(std::system(cmd.c_str()), 0) << slurp(out);
        const std::string tty = slurp(out);
        for (const char* phase : {"main pass", "sparsification", "writing outputs"})  // isovalue in the header: no statistics pass
            EXPECT_EQ(tty.find(std::string("\rsharpct: ") + phase) != std::string::npos, !quiet) << phase << tty;
        EXPECT_EQ(tty.find("main pass 100 %") != std::string::npos, !quiet) << tty;
        // The last line starts a line of its own: the progress line was ended first.
        if (!quiet) EXPECT_NE(tty.find("\nsharpct: ", tty.rfind("writing outputs")), std::string::npos) << tty;
    }
}

TEST_F(Cli, TheSummaryRecordsVersionCommandLineTimeAndUnits) {
    const fs::path in = smallCube(), out = mDir / "o";
    ASSERT_EQ(run("run -q " + in.string() + " --alpha0 3 -o " + out.string()).exitCode, 0);
    const nlohmann::json j = nlohmann::json::parse(slurp(out / "summary.json"));
    EXPECT_EQ(j["sharpct_version"], version());
    EXPECT_EQ(j["command_line"], (std::vector<std::string>{"sharpct", "run", "-q", in.string(), "--alpha0", "3",
                                                           "-o", out.string()}));
    const std::string created = j["created"];
    EXPECT_EQ(created.size(), 20u) << created;  // YYYY-MM-DDTHH:MM:SSZ
    EXPECT_EQ(created.substr(0, 2), "20");
    EXPECT_EQ(created.back(), 'Z');
    EXPECT_EQ(j["units"], "mm");
}

TEST_F(Cli, MoreThreadsThanTheMachineRunsIsANoteAndTheSameOutputs) {
    const fs::path in = smallCube();
    const Result a = run("run " + in.string() + " --threads 1 -q -o " + (mDir / "a").string());
    const Result b = run("run " + in.string() + " --threads 4096 -o " + (mDir / "b").string());
    ASSERT_EQ(a.exitCode, 0) << a.err;
    ASSERT_EQ(b.exitCode, 0) << b.err;
    EXPECT_NE(b.err.find("--threads 4096: this machine runs"), std::string::npos) << b.err;
    EXPECT_EQ(b.err.find("TBB Warning"), std::string::npos) << b.err;
    const auto summary = nlohmann::json::parse(slurp(mDir / "b" / "summary.json"));
    EXPECT_LT(summary["engine"]["threads"].get<int>(), 4096);
    expectSameFiles(mDir / "a", {mDir / "b"}, {"features.ply"});
}

TEST_F(Cli, HeaderSpacingBeyondAPicometreToAThousandKilometresIsAnErrorThatSpacingOverrides) {
    std::vector<float> ramp(64);
    for (std::size_t i = 0; i < ramp.size(); ++i) ramp[i] = static_cast<float>(i % 4);
    const std::string body = floatBytes(ramp);
    for (const char* dirs : {"(1e308,0,0) (0,1e308,0) (0,0,1e308)", "(1e200,0,0) (0,1,0) (0,0,1)",
                             "(1e-200,0,0) (0,1,0) (0,0,1)"}) {
        SCOPED_TRACE(dirs);
        const fs::path p = writeRaw("far.nrrd",
                                    std::string("NRRD0004\ntype: float\ndimension: 3\nsizes: 4 4 4\n"
                                                "space: left-posterior-superior\nspace directions: ") +
                                        dirs + "\nendian: little\nencoding: raw\n",
                                    body);
        const fs::path out = mDir / "out";
        for (const std::string& command : {"info " + p.string(), "run " + p.string() + " -o " + out.string()}) {
            const Result r = run(command);
            EXPECT_EQ(r.exitCode, 2) << r.err;
            EXPECT_NE(r.err.find(p.string() + ": spacing of axis 0 is"), std::string::npos) << r.err;
            EXPECT_TRUE(emptyOrMissing(out));
        }
        const Result ok = run("run " + p.string() + " --spacing 1,1,1 -q -o " + out.string());
        EXPECT_EQ(ok.exitCode, 0) << ok.err;
        fs::remove_all(out);
    }
}

TEST_F(Cli, AFifoOrADeviceAsInputIsRefusedAtOnce) {
    // Opening a FIFO without a writer would block for ever; the command must not even open it.
    const fs::path fifo = mDir / "scan.nrrd";
    ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
    const fs::path out = mDir / "out";
    for (const std::string& command : {"timeout 20 " + std::string(SHARPCT_CLI) + " info " + fifo.string(),
                                       "timeout 20 " + std::string(SHARPCT_CLI) + " run " + fifo.string() + " -o " + out.string(),
                                       "timeout 20 " + std::string(SHARPCT_CLI) + " run /dev/zero -o " + out.string()}) {
        SCOPED_TRACE(command);
        const fs::path err = mDir / "err.txt";
        const int status = std::system((command + " 2>" + err.string()).c_str());
        ASSERT_TRUE(WIFEXITED(status));
        EXPECT_EQ(WEXITSTATUS(status), 2);
        EXPECT_NE(slurp(err).find("not a regular file"), std::string::npos) << slurp(err);
        EXPECT_TRUE(emptyOrMissing(out));
    }
}

TEST_F(Cli, RunningOutOfMemoryIsAnErrorWithExitTwoAndNoOutputs) {
    // 50 MB of address space: the process starts, the in-core demo (its volume and gradient
    // field alone are 50 MB) cannot allocate.
#ifdef SHARPCT_SANITIZED
    GTEST_SKIP() << "a sanitizer reserves more address space than the limit";
#endif
    const fs::path out = mDir / "out", err = mDir / "err.txt";
    const std::string cmd = "(ulimit -v 50000; " + std::string(SHARPCT_CLI) + " run --in-core -q -o " +
                            out.string() + ") 2>" + err.string();
    const int status = std::system(cmd.c_str());
    ASSERT_TRUE(WIFEXITED(status));
    EXPECT_EQ(WEXITSTATUS(status), 2) << slurp(err);
    EXPECT_EQ(slurp(err), "sharpct: error: run: out of memory (give a --memory-limit below the memory free)\n");
    EXPECT_TRUE(emptyOrMissing(out));
}

TEST_F(Cli, ASecondRunOnAFolderInUseFailsAndLeavesItAlone) {
    const fs::path in = smallCube();
    const fs::path out = mDir / "out";
    ASSERT_EQ(run("run " + in.string() + " -q -o " + out.string()).exitCode, 0);
    const std::string before = slurp(out / "features.ply");
    // The folder's lock, as a running sharpct holds it.
    const int fd = ::open(out.c_str(), O_RDONLY | O_DIRECTORY);
    ASSERT_GE(fd, 0);
    ASSERT_EQ(::flock(fd, LOCK_EX | LOCK_NB), 0);
    const Result r = run("run " + in.string() + " --write features,vertices -o " + out.string());
    ::close(fd);
    EXPECT_EQ(r.exitCode, 2) << r.err;
    EXPECT_NE(r.err.find(out.string() + "' is in use by another sharpct run"), std::string::npos) << r.err;
    EXPECT_EQ(slurp(out / "features.ply"), before);
    EXPECT_FALSE(fs::exists(out / "vertices.ply"));
}

TEST_F(Cli, ARunRemovesThePreviousRunsOutputsItDoesNotWriteAgain) {
    const fs::path in = smallCube();
    const fs::path out = mDir / "out";
    ASSERT_EQ(run("run " + in.string() + " -q --write features,vertices,gradients -o " + out.string()).exitCode, 0);
    ASSERT_TRUE(fs::exists(out / "gradients.h5"));
    std::ofstream(out / "notes.txt") << "mine";
    ASSERT_EQ(run("run " + in.string() + " -q -o " + out.string()).exitCode, 0);
    EXPECT_FALSE(fs::exists(out / "gradients.h5"));
    EXPECT_FALSE(fs::exists(out / "vertices.ply"));
    EXPECT_TRUE(fs::exists(out / "features.ply"));
    EXPECT_TRUE(fs::exists(out / "summary.json"));
    EXPECT_EQ(slurp(out / "notes.txt"), "mine");
}

TEST_F(Cli, SigtermStopsSynthPhantomAndConvertWithNothingWrittenAndTheEarlierFileKept) {
    // Each writes into a temporary folder beside its output (io::writeVolume); SIGTERM while it
    // exists: exit 2, "stopped", the folder gone, the earlier file of that name as it was.
    const fs::path dir = mDir / "vols", big = mDir / "big.nrrd";
    fs::create_directories(dir);
    ASSERT_EQ(run("synth flange -o " + big.string() + " --dims 300,300,300 --no-exact").exitCode, 0);
    const std::vector<std::pair<std::string, std::vector<std::string>>> commands = {
        {"synth.nrrd", {"synth", "flange", "--dims", "300,300,300", "-o"}},
        {"phantom.nrrd", {"phantom", "block", "--dims", "300,300,300", "-o"}},
        {"converted.mha", {"convert", big.string()}},
    };
    for (const auto& [name, args] : commands) {
        SCOPED_TRACE(name);
        const fs::path out = dir / name;
        std::ofstream(out) << "earlier";
        const pid_t pid = ::fork();
        ASSERT_GE(pid, 0);
        if (pid == 0) {
            std::freopen((mDir / "err.txt").c_str(), "w", stderr);
            std::vector<const char*> argv{SHARPCT_CLI};
            for (const std::string& a : args) argv.push_back(a.c_str());
            argv.push_back(out.c_str());
            argv.push_back(nullptr);
            ::execv(SHARPCT_CLI, const_cast<char* const*>(argv.data()));
            std::_Exit(127);
        }
        auto temporaries = [&] {
            int n = 0;
            for (const auto& e : fs::directory_iterator(dir))
                n += e.path().filename().string().rfind(io::kTemporaryFolderPrefix, 0) == 0;
            return n;
        };
        int status = 0;
        bool signalled = false;
        for (int i = 0; i < 300000 && !signalled; ++i) {  // up to 5 min: sanitized builds make the phantom slowly
            if (::waitpid(pid, &status, WNOHANG) == pid) break;
            if (temporaries() > 0) {
                ::kill(pid, SIGTERM);
                signalled = true;
            } else {
                ::usleep(1000);
            }
        }
        ASSERT_TRUE(signalled) << "it ended before its temporary folder was seen";
        ASSERT_EQ(::waitpid(pid, &status, 0), pid);
        ASSERT_TRUE(WIFEXITED(status)) << "killed by signal " << WTERMSIG(status);
        const std::string err = slurp(mDir / "err.txt");
        EXPECT_EQ(WEXITSTATUS(status), 2) << err;
        EXPECT_NE(err.find("sharpct: error: " + out.string() + ": stopped"), std::string::npos) << err;
        EXPECT_EQ(temporaries(), 0);
        EXPECT_EQ(slurp(out), "earlier");
    }
}

TEST_F(Cli, SigtermStopsARunAtItsNextChunkWithExitTwoAndTheEarlierOutputsKept) {
    // A run in its main pass (its temporaries exist) gets SIGTERM, as Slurm sends at a time
    // limit: it stops, removes its temporaries, says so, exits 2, and the folder keeps the
    // previous run's outputs byte for byte.
    const fs::path in = mDir / "flange.nrrd";
    ASSERT_EQ(run("synth flange -o " + in.string() + " --dims 240,240,200 --no-exact").exitCode, 0);
    const fs::path out = mDir / "out";
    ASSERT_EQ(run("run " + in.string() + " -q -o " + out.string()).exitCode, 0);
    const std::string before = slurp(out / "features.ply") + slurp(out / "summary.json");
    const fs::path err = mDir / "err.txt";
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
        std::freopen(err.c_str(), "w", stderr);
        ::execl(SHARPCT_CLI, SHARPCT_CLI, "run", in.c_str(), "--threads", "1", "--brick", "8",
                "--write", "features,vertices,gradients", "-o", out.c_str(), static_cast<char*>(nullptr));
        std::_Exit(127);
    }
    auto temporaries = [&] {
        int n = 0;
        for (const auto& e : fs::directory_iterator(out))
            n += e.path().filename().string().find(".tmp-") != std::string::npos;
        return n;
    };
    int status = 0;
    bool signalled = false;
    for (int i = 0; i < 20000 && !signalled; ++i) {  // up to 20 s
        if (::waitpid(pid, &status, WNOHANG) == pid) break;  // finished first: reported below
        if (temporaries() > 0) {
            ::kill(pid, SIGTERM);
            signalled = true;
        } else {
            ::usleep(1000);
        }
    }
    ASSERT_TRUE(signalled) << "the run ended before its main pass was seen";
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    ASSERT_TRUE(WIFEXITED(status)) << "killed by signal " << WTERMSIG(status);
    EXPECT_EQ(WEXITSTATUS(status), 2) << slurp(err);
    EXPECT_NE(slurp(err).find("sharpct: error: run: stopped by SIGTERM; nothing written to " + out.string()),
              std::string::npos) << slurp(err);
    EXPECT_EQ(temporaries(), 0);
    EXPECT_EQ(slurp(out / "features.ply") + slurp(out / "summary.json"), before);
    EXPECT_FALSE(fs::exists(out / "vertices.ply"));
    EXPECT_FALSE(fs::exists(out / "gradients.h5"));
}

TEST_F(Cli, AFullDiskWhileWritingIsOneErrorLineExitTwoAndNoFolderLeft) {
    // A file-size limit with SIGXFSZ ignored makes writes fail as a full disk does (EFBIG
    // instead of ENOSPC), at 300 KB: inside gradients.h5 (HDF5 used to crash at exit after
    // such a failure) and inside vertices.ply.
    const fs::path out = mDir / "out", err = mDir / "err.txt";
    for (const char* outputs : {"features,vertices,gradients", "features,vertices"}) {
        SCOPED_TRACE(outputs);
        const std::string cmd = "bash -c \"trap '' XFSZ; ulimit -f 300; " + std::string(SHARPCT_CLI) +
                                " run -q --write " + outputs + " -o " + out.string() + "\" 2>" + err.string();
        const int status = std::system(cmd.c_str());
        ASSERT_TRUE(WIFEXITED(status));
        EXPECT_EQ(WEXITSTATUS(status), 2) << slurp(err);
        const std::string e = slurp(err);
        EXPECT_EQ(e.rfind("sharpct: error: ", 0), 0u) << e;
        EXPECT_EQ(std::count(e.begin(), e.end(), '\n'), 1) << e;
        EXPECT_NE(e.find("File too large"), std::string::npos) << e;
        EXPECT_EQ(e.find(".tmp-"), std::string::npos) << "the output is named as the user knows it: " << e;
        EXPECT_NE(e.find((out / "vertices.ply").string()) + e.find((out / "gradients.h5").string()),
                  2 * std::string::npos) << e;
        EXPECT_FALSE(fs::exists(out)) << "the folder the run created is removed with its temporaries";
    }
}

TEST_F(Cli, SigkillAtTwentyMomentsLeavesTheEarlierOrTheNewSetWholeAndTheNextRunSweeps) {
    // The earlier set: features.ply + summary.json. The new run adds vertices.ply. Killed at
    // random moments over its whole duration, the folder must hold one set or the other, each
    // file byte-identical to a reference run's (or, killed inside the commit, the journal that
    // the next run completes); the next run leaves no temporary.
    const fs::path ref = mDir / "ref", out = mDir / "out";
    ASSERT_EQ(run("run -q --write features,vertices -o " + ref.string()).exitCode, 0);
    const std::string features = slurp(ref / "features.ply"), vertices = slurp(ref / "vertices.ply");
    const auto earlierRun = [&] { return run("run -q -o " + out.string()).exitCode; };
    ASSERT_EQ(earlierRun(), 0);
    const auto start = std::chrono::steady_clock::now();
    ASSERT_EQ(run("run -q --write features,vertices -o " + (mDir / "timed").string()).exitCode, 0);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::mt19937 rng(20261218);
    std::uniform_real_distribution<double> moment(0.0, 1.1 * seconds);
    int earlier = 0, fresh = 0, journal = 0;
    for (int i = 0; i < 20; ++i) {
        SCOPED_TRACE("kill " + std::to_string(i));
        const pid_t pid = ::fork();
        ASSERT_GE(pid, 0);
        if (pid == 0) {
            std::freopen("/dev/null", "w", stderr);
            ::execl(SHARPCT_CLI, SHARPCT_CLI, "run", "-q", "--write", "features,vertices", "-o", out.c_str(),
                    static_cast<char*>(nullptr));
            std::_Exit(127);
        }
        ::usleep(static_cast<useconds_t>(moment(rng) * 1e6));
        ::kill(pid, SIGKILL);
        int status = 0;
        ASSERT_EQ(::waitpid(pid, &status, 0), pid);
        std::set<std::string> visible;
        for (const auto& e : fs::directory_iterator(out))
            if (e.path().filename().string()[0] != '.') visible.insert(e.path().filename().string());
        if (fs::exists(out / ".sharpct-commit")) {
            ++journal;
        } else if (visible == std::set<std::string>{"features.ply", "summary.json"}) {
            ++earlier;
            EXPECT_EQ(slurp(out / "features.ply"), features);
        } else {
            ++fresh;
            EXPECT_EQ(visible, (std::set<std::string>{"features.ply", "summary.json", "vertices.ply"}));
            EXPECT_EQ(slurp(out / "features.ply"), features);
            EXPECT_EQ(slurp(out / "vertices.ply"), vertices);
        }
        ASSERT_EQ(earlierRun(), 0);  // the next run: back to the earlier set, nothing hidden left
        for (const auto& e : fs::directory_iterator(out))
            EXPECT_NE(e.path().filename().string()[0], '.') << e.path();
    }
    std::printf("20 kills: %d earlier sets, %d new sets, %d inside the commit\n", earlier, fresh, journal);
    EXPECT_GT(earlier, 0);  // the moments span the run: some before its commit
}

TEST_F(Cli, TheVersionIsPrintedAndRecordedInEverySummary) {
    const Result v = run("--version");
    EXPECT_EQ(v.exitCode, 0);
    EXPECT_EQ(v.out, std::string("sharpct ") + sharpct::version() + "\n");
    const std::string version = sharpct::version();
    EXPECT_EQ(std::count(version.begin(), version.end(), '.'), 2) << version;
    const fs::path out = mDir / "out";
    ASSERT_EQ(run("run -q -o " + out.string()).exitCode, 0);
    EXPECT_EQ(nlohmann::json::parse(slurp(out / "summary.json"))["sharpct_version"], version);
}

TEST_F(Cli, AnHdf5FileThatCrashesTheHdf5LibraryIsAnErrorNotACrash) {
    // Found by fuzz/fuzz_hdf5: libhdf5 1.10 reads through a null pointer in its group heap
    // code on this file. sharpct opens each HDF5 file in a child process first.
    const fs::path bad = fs::path(SHARPCT_SOURCE_DIR) / "fuzz/corpus/hdf5/segv-in-libhdf5-group-heap.h5";
    ASSERT_TRUE(fs::exists(bad));
    const fs::path out = mDir / "out";
    for (const std::string& command : {"info " + bad.string(), "run " + bad.string() + " -o " + out.string()}) {
        SCOPED_TRACE(command);
        const Result r = run(command);
        EXPECT_EQ(r.exitCode, 2) << r.err;
        EXPECT_NE(r.err.find("sharpct: error: HDF5 file '" + bad.string() +
                             "': the HDF5 library crashed reading the file's structure"),
                  std::string::npos) << r.err;
        EXPECT_TRUE(emptyOrMissing(out));
    }
}

TEST_F(Cli, MissingSpacingOfAVolumeMadeHereDefaultsToOneWithAWarning) {
    const std::string body(4 * 4 * 4 * sizeof(float), '\0');
    const fs::path p = writeRaw("nospacing.nrrd",
                                "NRRD0004\ntype: float\ndimension: 3\nsizes: 4 4 4\nendian: little\n"
                                "encoding: raw\n",
                                body);
    const Result r = run("info " + p.string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    EXPECT_NE(r.err.find("warning"), std::string::npos) << r.err;
    EXPECT_NE(r.out.find("\"spacing\": [\n    1.0,\n    1.0,\n    1.0"), std::string::npos) << r.out;
}

TEST_F(Cli, AMissingSpacingWarnsOnceARunAndNotAtAllWithSpacingGiven) {
    // A run opens its input three times (statistics, sample planes, main pass): one warning.
    std::vector<float> ramp(8 * 8 * 8);
    for (std::size_t i = 0; i < ramp.size(); ++i) ramp[i] = static_cast<float>(i % 8);
    const fs::path p = writeRaw("nospacing.nrrd",
                                "NRRD0004\ntype: float\ndimension: 3\nsizes: 8 8 8\nendian: little\n"
                                "encoding: raw\n",
                                floatBytes(ramp));
    auto count = [](const std::string& text, const std::string& what) {
        int n = 0;
        for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
        return n;
    };
    Result r = run("run " + p.string() + " -q -o " + (mDir / "a").string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    EXPECT_EQ(count(r.err, "no spacing given"), 1) << r.err;
    r = run("run " + p.string() + " -q --spacing 0.5,0.5,1 -o " + (mDir / "b").string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    EXPECT_EQ(r.err, "");
}

TEST_F(Cli, MissingSpacingDefaultsToOneWithAWarning) {
    SHARPCT_REQUIRE_SHARED_DATA();
    const fs::path data = SHARPCT_TESTDATA_DIR;
    const Result r = run("info " + (data / "cube3D.A10x.unoiseB.nrrd").string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    EXPECT_NE(r.err.find("warning"), std::string::npos) << r.err;
    EXPECT_NE(r.out.find("\"spacing\": [\n    1.0,\n    1.0,\n    1.0"), std::string::npos) << r.out;
}

TEST_F(Cli, PhantomWritesTheScanAndItsTruthAndScoreReadsThemBack) {
    const fs::path vol = mDir / "box.nrrd", out = mDir / "out";
    Result r = run("phantom box -o " + vol.string() + " --dims 56,52,48 --axis 1,2,3 --angle 30 --psf 0.8 "
                   "--noise 0.01");
    ASSERT_EQ(r.exitCode, 0) << r.err;
    ASSERT_TRUE(fs::exists(vol));
    ASSERT_TRUE(fs::exists(mDir / "box.truth.json"));
    EXPECT_NE(r.err.find("12 edges, 8 corners"), std::string::npos) << r.err;
    r = run("run " + vol.string() + " -q -o " + out.string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    r = run("score --truth " + (mDir / "box.truth.json").string() + " " + (out / "features.ply").string() +
            " -o " + (mDir / "score.json").string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    const nlohmann::json s = nlohmann::json::parse(slurp(mDir / "score.json"));
    EXPECT_EQ(s["counts"]["true_corners"], 8);
    EXPECT_GT(s["counts"]["edge_points"].get<int>(), 0);
    for (const char* key : {"edge_precision", "edge_recall", "corner_precision", "corner_recall"}) {
        EXPECT_GE(s[key].get<double>(), 0.0) << key;
        EXPECT_LE(s[key].get<double>(), 1.0) << key;
    }
}

TEST_F(Cli, PhantomAndScoreRejectBadArgumentsByName) {
    Result r = run("phantom teapot -o " + (mDir / "t.nrrd").string());
    EXPECT_EQ(r.exitCode, 2);
    EXPECT_NE(r.err.find("teapot"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(mDir / "t.nrrd"));
    r = run("phantom box --noise 2 -o " + (mDir / "t.nrrd").string());
    EXPECT_EQ(r.exitCode, 2);
    EXPECT_NE(r.err.find("--noise"), std::string::npos) << r.err;
    std::ofstream(mDir / "truth.json") << "{\"format\": \"something else\"}";
    std::ofstream(mDir / "empty.ply") << "";
    r = run("score --truth " + (mDir / "truth.json").string() + " " + (mDir / "empty.ply").string());
    EXPECT_EQ(r.exitCode, 2);
    EXPECT_NE(r.err.find("truth.json"), std::string::npos) << r.err;
    r = run("score --truth " + (mDir / "missing.json").string() + " " + (mDir / "empty.ply").string());
    EXPECT_EQ(r.exitCode, 2);
    EXPECT_NE(r.err.find("missing.json"), std::string::npos) << r.err;
}

TEST_F(Cli, ARunThatFindsAlmostNothingReliableSaysWhyAndWhatToTry) {
    // A flange buried in noise of +-0.5 mm (2.5 voxels): the paper's algorithm marks almost
    // nothing; the run says so, with the noise it measured and what to try.
    const fs::path in = mDir / "noisy.nrrd";
    ASSERT_EQ(run("synth flange -o " + in.string() + " --dims 64,64,48 --noise 0.5 --no-exact").exitCode, 0);
    Result r = run("run " + in.string() + " --config " + std::string(SHARPCT_SOURCE_DIR) +
                   "/configs/paper.ini -o " + (mDir / "paper").string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    EXPECT_NE(r.err.find("warning"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("reliable gradients"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("configs/default.ini"), std::string::npos) << r.err;
    const nlohmann::json paper = nlohmann::json::parse(slurp(mDir / "paper" / "summary.json"));
    EXPECT_TRUE(paper["diagnosis"]["few_reliable"].get<bool>());
    EXPECT_LT(paper["diagnosis"]["reliable_share"].get<double>(), 0.05);
    // Uniform noise of +-0.5 has sigma 0.29: the estimate from the sample planes is near it.
    EXPECT_NEAR(paper["diagnosis"]["noise_sigma"].get<double>(), 0.5 / std::sqrt(3.0), 0.05);
    // Unsmoothed, the defaults suggest smoothing.
    r = run("run " + in.string() + " --smooth 0 -o " + (mDir / "raw").string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    const nlohmann::json raw = nlohmann::json::parse(slurp(mDir / "raw" / "summary.json"));
    if (raw["diagnosis"]["few_reliable"].get<bool>()) {
        EXPECT_EQ(raw["diagnosis"]["suggestion"], "--smooth 0.8");
    }
    // A clean field gives no warning.
    r = run("run " + smallCube().string() + " -o " + (mDir / "clean").string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    EXPECT_EQ(r.err.find("warning"), std::string::npos) << r.err;
    const nlohmann::json clean = nlohmann::json::parse(slurp(mDir / "clean" / "summary.json"));
    EXPECT_FALSE(clean["diagnosis"]["few_reliable"].get<bool>());
    EXPECT_LT(clean["diagnosis"]["noise_sigma"].get<double>(), 1e-5);  // float rounding of a linear field
}
