// Shards and their merge (shard.hpp): `run --shard I/N` + `merge` give one run's outputs byte
// for byte, for any N, brick and volume; the merge refuses parts that are not one run's.
#include "sharpct/io/nrrd.hpp"
#include "sharpct/shard.hpp"
#include "sharpct/synth.hpp"

#include "support/run_tool.hpp"
#include "support/slurp.hpp"
#include "support/temp_dir.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

using namespace sharpct;
namespace fs = std::filesystem;
using sharpct_test::slurp;

TEST(ShardPlanes, ShardsCoverThePlanesOnceInOrder) {
    for (Index nz : {2, 7, 64, 1000})
        for (int n = 1; n <= std::min<Index>(nz, 9); ++n) {
            Index next = 0;
            for (int i = 1; i <= n; ++i) {
                const auto [lo, hi] = shardPlanes(nz, {i, n});
                EXPECT_EQ(lo, next) << nz << " " << i << "/" << n;
                EXPECT_GT(hi, lo);
                next = hi;
            }
            EXPECT_EQ(next, nz);
        }
    EXPECT_THROW(shardPlanes(3, {1, 4}), ValueError);
}

TEST(ShardPlanes, ParsesIOfNAndRefusesAnythingElse) {
    const ShardSpec s = parseShard("3/8");
    EXPECT_EQ(s.index, 3);
    EXPECT_EQ(s.count, 8);
    for (const char* bad : {"0/4", "5/4", "1/0", "1", "/4", "2/", "-1/4", "a/4", "1/4/2", "1.5/4", ""})
        EXPECT_THROW(parseShard(bad), ValueError) << bad;
}

namespace {

using Result = sharpct_test::ToolResult;

class Shards : public sharpct_test::TempDirTest {
protected:
    Shards() : TempDirTest("sharpct-shard") {}

    Result run(const std::string& args) {
        return sharpct_test::runTool(std::string(SHARPCT_CLI) + " " + args, mDir);
    }

    /// A CT-like scan (blur, noise, z twice as coarse: smoothed and resampled by default).
    fs::path phantom() {
        const fs::path p = mDir / "scan.nrrd";
        EXPECT_EQ(run("phantom block -o " + p.string() +
                      " --dims 64,64,36 --spacing 0.1,0.1,0.2 --axis 1,2,3 --angle 30 --psf 1 --noise 0.02")
                      .exitCode,
                  0);
        return p;
    }

    /// The paper's cube (a distance field: neither smoothed nor resampled), its grid rotated
    /// in the world, so that gradients.h5 holds world vectors.
    fs::path rotatedCube() {
        SynthSpec spec = defaultSynthSpec("cube");
        spec.dims = {36, 34, 33};
        Volume v = synthesize(spec).scalar;
        const double c = std::cos(0.3), s = std::sin(0.3);
        v.geometry().directions = {{{c, s, 0.0}, {-s, c, 0.0}, {0.0, 0.0, 1.0}}};
        v.geometry().originMm = {1.5, -2.0, 0.25};
        const fs::path p = mDir / "cube.nrrd";
        io::writeNrrd(p, v);
        return p;
    }

    /// Runs `input` whole into `single` and as n shards (each with `brick`) merged into `merged`.
    void runBoth(const fs::path& input, const std::string& options, int n, const std::string& brick,
                 const fs::path& single, const fs::path& merged) {
        if (!fs::exists(single / "summary.json"))
            ASSERT_EQ(run("run " + input.string() + " -q -o " + single.string() + " " + options).exitCode, 0);
        std::string parts;
        for (int i = n; i >= 1; --i) {  // any order
            const fs::path part = mDir / ("part" + std::to_string(n) + "-" + std::to_string(i));
            const Result r = run("run " + input.string() + " -q --shard " + std::to_string(i) + "/" +
                                 std::to_string(n) + " -o " + part.string() + " " + options + brick);
            ASSERT_EQ(r.exitCode, 0) << r.err;
            parts += " " + part.string();
        }
        const Result m = run("merge -q" + parts + " -o " + merged.string());
        ASSERT_EQ(m.exitCode, 0) << m.err;
    }

    void expectSame(const fs::path& a, const fs::path& b, std::initializer_list<const char*> files) {
        for (const char* f : files) {
            const std::string x = slurp(a / f);
            EXPECT_FALSE(x.empty()) << f;
            EXPECT_TRUE(x == slurp(b / f)) << b << "/" << f << " differs from " << a;
        }
        const auto counts = [](const fs::path& d) {
            std::ifstream in(d / "summary.json");
            return nlohmann::json::parse(in)["counts"];
        };
        EXPECT_EQ(counts(a), counts(b)) << b;
    }
};

}  // namespace

TEST_F(Shards, OneToFourShardsMergeIntoTheSingleRunsBytesOnACtScan) {
    const fs::path in = phantom();
    const std::string out = "--write vertices,gradients";
    const char* bricks[] = {"", " --brick 16,8,3", " --brick 1000,4,1", " --brick 24,12,5"};
    for (int n = 1; n <= 4; ++n) {
        const fs::path merged = mDir / ("merged" + std::to_string(n));
        runBoth(in, out, n, bricks[n - 1], mDir / "single", merged);
        expectSame(mDir / "single", merged, {"features.ply", "vertices.ply", "gradients.h5"});
    }
    std::ifstream in2(mDir / "single" / "summary.json");
    const nlohmann::json single = nlohmann::json::parse(in2);
    EXPECT_GT(single["grid"]["resample_z_factor"].get<double>(), 1.5);  // the scan was resampled
    EXPECT_GT(single["counts"]["features_edge"].get<Index>(), 20);
}

TEST_F(Shards, ShardsOfARotatedDistanceFieldMergeIntoTheSameBytes) {
    const fs::path in = rotatedCube();
    runBoth(in, "--write vertices,gradients", 3, " --brick 12,12,2", mDir / "single", mDir / "merged");
    expectSame(mDir / "single", mDir / "merged", {"features.ply", "vertices.ply", "gradients.h5"});
    // Features only: the part folders hold no vertices or gradients, the merge none either.
    runBoth(in, "", 2, "", mDir / "single-f", mDir / "merged-f");
    expectSame(mDir / "single-f", mDir / "merged-f", {"features.ply"});
    EXPECT_FALSE(fs::exists(mDir / "merged-f" / "vertices.ply"));
    std::ifstream s(mDir / "merged-f" / "summary.json");
    const nlohmann::json j = nlohmann::json::parse(s);
    EXPECT_EQ(j["shards"].size(), 2u);
    EXPECT_EQ(j["counts"]["features_corner"].get<Index>(), 8);  // the cube's corners
}

TEST_F(Shards, TheSlurmArrayExampleRunsItsTasksAndTheMerge) {
    const fs::path in = rotatedCube();
    ASSERT_EQ(run("run " + in.string() + " -q -o " + (mDir / "single").string() + " --write vertices").exitCode, 0);
    const std::string examples = std::string(SHARPCT_SOURCE_DIR) + "/examples/slurm/";
    const fs::path out = mDir / "job";
    for (int task = 4; task <= 6; ++task) {  // an array --array=4-6: tasks 4, 5, 6 are shards 1..3
        const std::string env = "SHARPCT=" + std::string(SHARPCT_CLI) + " SLURM_ARRAY_TASK_ID=" +
                                std::to_string(task) + " SLURM_ARRAY_TASK_MIN=4 SLURM_ARRAY_TASK_MAX=6 " +
                                "SLURM_CPUS_PER_TASK=1";
        const std::string cmd = env + " bash " + examples + "sharpct-shard.sbatch " + in.string() + " " +
                                out.string() + " -q --write vertices";
        ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
    }
    EXPECT_TRUE(fs::exists(out / "parts" / "3" / "part.json"));
    const std::string merge = "SHARPCT=" + std::string(SHARPCT_CLI) + " bash " + examples +
                              "sharpct-merge.sbatch " + out.string() + " 3 2>/dev/null";
    ASSERT_EQ(std::system(merge.c_str()), 0);
    expectSame(mDir / "single", out, {"features.ply", "vertices.ply"});
}

TEST_F(Shards, MergeRefusesPartsThatAreNotOneWholeRun) {
    const fs::path in = rotatedCube();
    const auto shard = [&](const std::string& name, const std::string& spec, const std::string& extra = "") {
        const Result r = run("run " + in.string() + " -q --shard " + spec + " -o " + (mDir / name).string() + extra);
        ASSERT_EQ(r.exitCode, 0) << r.err;
    };
    shard("a1", "1/3");
    shard("a2", "2/3");
    shard("a3", "3/3");
    shard("b2", "2/3", " --alpha0 3");
    const auto merge = [&](const std::string& parts) {
        std::string args;
        std::istringstream names(parts);
        for (std::string p; names >> p;) args += " " + (mDir / p).string();
        return run("merge -q" + args + " -o " + (mDir / "out").string());
    };
    const auto refused = [&](const Result& r, const std::string& words) {
        EXPECT_EQ(r.exitCode, 2) << r.err;
        EXPECT_NE(r.err.find(words), std::string::npos) << r.err;
        EXPECT_FALSE(fs::exists(mDir / "out" / "features.ply"));
    };
    refused(merge("a1 a3"), "shard 2 of 3 missing");
    refused(merge("a1"), "shards 2, 3 of 3 missing");
    refused(merge("a1 a2 a2 a3"), "shard 2/3 given twice");
    refused(merge("a1 b2 a3"), "parameters differ");
    fs::create_directories(mDir / "empty");
    refused(merge("a1 empty a3"), "no part.json");
    const Result into = run("merge -q " + (mDir / "a1").string() + " " + (mDir / "a2").string() + " " +
                            (mDir / "a3").string() + " -o " + (mDir / "a2").string());
    EXPECT_EQ(into.exitCode, 2);
    EXPECT_NE(into.err.find("is one of the parts"), std::string::npos) << into.err;
    // A part of another input (same name, other contents).
    fs::copy_file(in, mDir / "keep.nrrd");
    SynthSpec spec = defaultSynthSpec("annulus");
    spec.dims = {36, 34, 33};
    io::writeNrrd(in, synthesize(spec).scalar);
    shard("c3", "3/3");
    refused(merge("a1 a2 c3"), "differ");
    // A part of another version.
    {
        std::ifstream f(mDir / "a3" / "part.json");
        nlohmann::json j = nlohmann::json::parse(f);
        for (const char* p : {"a1", "a2", "a3"}) {
            std::ifstream g(mDir / p / "part.json");
            nlohmann::json k = nlohmann::json::parse(g);
            k["sharpct_version"] = "0.0.1";
            std::ofstream(mDir / p / "part.json") << k.dump();
        }
    }
    refused(merge("a1 a2 a3"), "made by sharpct \"0.0.1\"");
}

TEST_F(Shards, RunRefusesShardsItCannotMake) {
    const fs::path in = rotatedCube();
    const auto refused = [&](const std::string& args, const std::string& words) {
        const Result r = run("run " + in.string() + " -q -o " + (mDir / "p").string() + " " + args);
        EXPECT_EQ(r.exitCode, 2) << args;
        EXPECT_NE(r.err.find(words), std::string::npos) << r.err;
        EXPECT_FALSE(fs::exists(mDir / "p" / "part.json"));
    };
    refused("--shard 1/34", "at most one shard a plane");
    refused("--shard 2/1", "expected I/N");
    refused("--shard 1/2 --in-core", "--shard streams");
    refused("--shard 1/2 --write mesh", "single run only");
}

// --- Stop and resume (JobOptions::resumable / resume): a checkpoint is a chain of parts.

TEST_F(Shards, AStopKeepsACheckpointAndResumeFinishesWithTheSameBytes) {
    const fs::path in = phantom();
    const std::string opts = " -q --write vertices,gradients --brick 1000,8,2";
    ASSERT_EQ(run("run " + in.string() + " -o " + (mDir / "single").string() + opts).exitCode, 0);
    for (int stopAt : {15, 27, 40}) {  // the feature stage delivers from chunk 12 on
        SCOPED_TRACE(stopAt);
        const fs::path out = mDir / ("out" + std::to_string(stopAt));
        const Result stopped = run("run " + in.string() + " -o " + out.string() + opts +
                                   " --stop-after-chunk " + std::to_string(stopAt));
        EXPECT_EQ(stopped.exitCode, 2);
        EXPECT_NE(stopped.err.find("a checkpoint is in"), std::string::npos) << stopped.err;
        EXPECT_FALSE(fs::exists(out / "features.ply"));
        EXPECT_TRUE(fs::exists(out / ".sharpct-checkpoint" / "part-1" / "part.json"));
        // Stopped once more while resuming, then finished.
        EXPECT_EQ(run("run " + in.string() + " -o " + out.string() + opts + " --resume --stop-after-chunk 9").exitCode, 2);
        const Result resumed = run("run " + in.string() + " -o " + out.string() + opts + " --resume");
        ASSERT_EQ(resumed.exitCode, 0) << resumed.err;
        expectSame(mDir / "single", out, {"features.ply", "vertices.ply", "gradients.h5"});
        EXPECT_FALSE(fs::exists(out / ".sharpct-checkpoint"));
        for (const auto& e : fs::directory_iterator(out))  // no temporaries either
            EXPECT_NE(e.path().filename().string()[0], '.') << e.path();
    }
}

TEST_F(Shards, AStopLeavesTheEarlierOutputsAndResumeRefusesAnotherRunsCheckpoint) {
    const fs::path in = rotatedCube();
    const fs::path out = mDir / "out";
    const std::string opts = " -q --write vertices --brick 1000,8,1";
    ASSERT_EQ(run("run " + in.string() + " -o " + out.string() + opts + " --alpha0 3").exitCode, 0);
    const std::string earlier = slurp(out / "features.ply") + slurp(out / "summary.json");
    ASSERT_EQ(run("run " + in.string() + " -o " + out.string() + opts + " --stop-after-chunk 40").exitCode, 2);
    ASSERT_TRUE(fs::exists(out / ".sharpct-checkpoint" / "part-1" / "part.json"));
    EXPECT_EQ(slurp(out / "features.ply") + slurp(out / "summary.json"), earlier);  // untouched
    const Result other = run("run " + in.string() + " -o " + out.string() + opts + " --resume --alpha0 3");
    EXPECT_EQ(other.exitCode, 2);
    EXPECT_NE(other.err.find("a checkpoint of another parameter set"), std::string::npos) << other.err;
    const Result vertices = run("run " + in.string() + " -o " + out.string() + " -q --brick 1000,8,1 --resume");
    EXPECT_NE(vertices.err.find("a checkpoint of another set of outputs"), std::string::npos) << vertices.err;
    EXPECT_EQ(slurp(out / "features.ply") + slurp(out / "summary.json"), earlier);
    // A run without --resume starts afresh and drops the checkpoint; --resume without one runs.
    ASSERT_EQ(run("run " + in.string() + " -o " + out.string() + opts).exitCode, 0);
    EXPECT_FALSE(fs::exists(out / ".sharpct-checkpoint"));
    ASSERT_EQ(run("run " + in.string() + " -o " + (mDir / "fresh").string() + opts + " --resume").exitCode, 0);
    expectSame(out, mDir / "fresh", {"features.ply", "vertices.ply"});
}

TEST_F(Shards, SigtermMidRunThenResumeGivesTheSameBytes) {
    const fs::path in = mDir / "big.nrrd";  // a run long enough for a signal to land in it
    ASSERT_EQ(run("phantom block -o " + in.string() + " --dims 128,128,96 --axis 1,2,3 --angle 30").exitCode, 0);
    const std::string opts = " -q --write vertices,gradients --threads 1 --brick 1000,4,1";
    ASSERT_EQ(run("run " + in.string() + " -o " + (mDir / "single").string() + opts).exitCode, 0);
    const fs::path out = mDir / "out";
    bool checkpointed = false;
    for (int delayMs = 40; delayMs <= 640 && !checkpointed; delayMs *= 2) {  // until a stop lands mid-run
        fs::remove_all(out);
        const std::string cmd = "(" + std::string(SHARPCT_CLI) + " run " + in.string() + " -o " + out.string() + opts +
                                " 2>/dev/null & pid=$!; sleep " + std::to_string(delayMs / 1000.0) +
                                "; kill -TERM $pid; wait $pid; exit $?)";
        const int status = std::system(cmd.c_str());
        checkpointed = fs::exists(out / ".sharpct-checkpoint" / "part-1" / "part.json");
        if (checkpointed) EXPECT_EQ(WEXITSTATUS(status), 2);
    }
    if (!checkpointed) GTEST_SKIP() << "no SIGTERM landed in the main pass of this run";
    const Result resumed = run("run " + in.string() + " -o " + out.string() + opts + " --resume");
    ASSERT_EQ(resumed.exitCode, 0) << resumed.err;
    expectSame(mDir / "single", out, {"features.ply", "vertices.ply", "gradients.h5"});
}

TEST_F(Shards, CompressedGradientsMergeResumeAndColumnIntoTheSingleRunsBytesAndMixedStorageIsRefused) {
    const fs::path in = phantom();
    const std::string opts = "--write vertices,gradients --gradients-compression deflate:2";
    const auto compression = [](const fs::path& d, const char* record) {
        std::ifstream f(d / record);
        return nlohmann::json::parse(f)["gradients"]["compression"];
    };
    runBoth(in, opts, 3, " --brick 16,8,3", mDir / "single", mDir / "merged");
    expectSame(mDir / "single", mDir / "merged", {"features.ply", "vertices.ply", "gradients.h5"});
    EXPECT_EQ(compression(mDir / "single", "summary.json"), "deflate:2");
    EXPECT_EQ(compression(mDir / "part3-1", "part.json"), "deflate:2");
    EXPECT_EQ(compression(mDir / "merged", "summary.json"), "deflate:2");
    // Parts made with another storage are not of the run.
    ASSERT_EQ(run("run " + in.string() + " -q --shard 2/3 -o " + (mDir / "plain2").string() +
                  " --write vertices,gradients")
                  .exitCode,
              0);
    const Result mixed = run("merge -q " + (mDir / "part3-1").string() + " " + (mDir / "plain2").string() + " " +
                             (mDir / "part3-3").string() + " -o " + (mDir / "mixed").string());
    EXPECT_EQ(mixed.exitCode, 2);
    EXPECT_NE(mixed.err.find("gradients.h5 storage (--gradients-compression) differ"), std::string::npos)
        << mixed.err;
    EXPECT_FALSE(fs::exists(mDir / "mixed" / "features.ply"));
    // A checkpoint resumes with its own storage only.
    const fs::path out = mDir / "stopped";
    const std::string stream = " -q " + opts + " --brick 1000,8,2";
    ASSERT_EQ(run("run " + in.string() + " -o " + out.string() + stream + " --stop-after-chunk 27").exitCode, 2);
    const Result other = run("run " + in.string() + " -o " + out.string() + " -q --write vertices,gradients" +
                             " --brick 1000,8,2 --resume");
    EXPECT_EQ(other.exitCode, 2);
    EXPECT_NE(other.err.find("a checkpoint of another gradients.h5 storage"), std::string::npos) << other.err;
    const Result resumed = run("run " + in.string() + " -o " + out.string() + stream + " --resume");
    ASSERT_EQ(resumed.exitCode, 0) << resumed.err;
    expectSame(mDir / "single", out, {"features.ply", "vertices.ply", "gradients.h5"});
    // Columns: boxes that split the compressed chunks wait in a scratch file, same bytes.
    const fs::path columns = mDir / "columns";
    const Result c = run("run " + in.string() + " -q -o " + columns.string() + " " + opts + " --columns 24,40");
    ASSERT_EQ(c.exitCode, 0) << c.err;
    expectSame(mDir / "single", columns, {"features.ply", "vertices.ply", "gradients.h5"});
}

// --- Columns (stream.hpp's runStreamingColumns): the grid cut across x, y.

TEST_F(Shards, ColumnsGiveTheWholeSlicesBytesForEveryOutput) {
    const fs::path in = phantom();
    const std::string outs = " -q --write vertices,gradients,mesh --vtp";
    ASSERT_EQ(run("run " + in.string() + " -o " + (mDir / "single").string() + outs).exitCode, 0);
    for (const char* columns : {"16,16", "24,40", "48,16"}) {
        SCOPED_TRACE(columns);
        const fs::path out = mDir / (std::string("c") + columns);
        const Result r = run("run " + in.string() + " -o " + out.string() + outs + " --columns " + columns +
                             " --brick 16,8,3");
        ASSERT_EQ(r.exitCode, 0) << r.err;
        expectSame(mDir / "single", out,
                   {"features.ply", "vertices.ply", "gradients.h5", "mesh.ply", "features.vtp", "vertices.vtp"});
        std::ifstream s(out / "summary.json");
        EXPECT_GT(nlohmann::json::parse(s)["engine"]["columns"]["count"].get<int>(), 1);
    }
    // Shards of columns, merged.
    runBoth(in, "--write vertices,gradients", 2, " --columns 32,24", mDir / "single-s", mDir / "merged");
    expectSame(mDir / "single-s", mDir / "merged", {"features.ply", "vertices.ply", "gradients.h5"});
}

TEST_F(Shards, ASliceTooLargeForTheMemoryLimitIsCutIntoColumns) {
    const fs::path in = mDir / "wide.nrrd";  // 640 x 600 slices need ~100 MiB even in 1-plane chunks
    ASSERT_EQ(run("phantom box -o " + in.string() + " --dims 640,600,40 --axis 1,1,2 --angle 20").exitCode, 0);
    ASSERT_EQ(run("run " + in.string() + " -q -o " + (mDir / "single").string()).exitCode, 0);
    const Result r = run("run " + in.string() + " -q --memory-limit 48M -o " + (mDir / "small").string());
    ASSERT_EQ(r.exitCode, 0) << r.err;
    expectSame(mDir / "single", mDir / "small", {"features.ply"});
    std::ifstream s(mDir / "small" / "summary.json");
    const nlohmann::json j = nlohmann::json::parse(s);
    EXPECT_GT(j["engine"]["columns"]["count"].get<int>(), 1);
    EXPECT_LE(j["engine"]["estimated_resident_bytes"].get<std::uint64_t>(), std::uint64_t{48} << 20);
#ifndef SHARPCT_SANITIZED  // a sanitizer's shadow memory and quarantine are not the run's
    EXPECT_LE(j["peak_rss_bytes"].get<std::uint64_t>(), std::uint64_t{48} << 20);
#endif
}
