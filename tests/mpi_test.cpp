// `mpirun -np N sharpct run` (src/cli/mpi.hpp): ranks give one process's outputs byte for
// byte; a failing rank stops them all with its message and leaves no outputs. ctest label mpi.
#include "sharpct/io/nrrd.hpp"
#include "sharpct/synth.hpp"

#include "support/run_tool.hpp"
#include "support/slurp.hpp"
#include "support/temp_dir.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

using namespace sharpct;
namespace fs = std::filesystem;
using sharpct_test::slurp;

namespace {

using Result = sharpct_test::ToolResult;

class Mpi : public sharpct_test::TempDirTest {
protected:
    Mpi() : TempDirTest("sharpct-mpi") {}

    void SetUp() override {
        TempDirTest::SetUp();
#ifndef SHARPCT_CLI_MPI
        GTEST_SKIP() << "the tool was built without MPI (SHARPCT_MPI off: no libopenmpi-dev)";
#endif
        if (std::system("command -v mpirun >/dev/null 2>&1") != 0)
            GTEST_SKIP() << "no mpirun on this machine (apt install openmpi-bin)";
        // A machine where OpenMPI cannot start two processes at all (no shared memory, no
        // loopback) is not a test of sharpct: say so.
        const sharpct_test::ToolResult probe = sharpct_test::runTool(
            "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 mpirun --oversubscribe -np 2 true", mDir);
        if (probe.exitCode != 0) GTEST_SKIP() << "mpirun cannot start 2 processes here: " << probe.err;
    }

    /// `sharpct ARGS`, or under `mpirun -np ranks` (as root too, oversubscribed: CI runs as
    /// root on two cores).
    Result run(const std::string& args, int ranks = 0) {
        const std::string launch = ranks > 0 ? "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 "
                                               "mpirun --oversubscribe -np " + std::to_string(ranks) + " "
                                             : std::string();
        return sharpct_test::runTool(launch + SHARPCT_CLI + " " + args, mDir);
    }

    fs::path phantom() {
        const fs::path p = mDir / "scan.nrrd";
        EXPECT_EQ(run("phantom block -o " + p.string() +
                      " --dims 64,64,36 --spacing 0.1,0.1,0.2 --axis 2,-1,1 --angle 40 --psf 1 --noise 0.02")
                      .exitCode,
                  0);
        return p;
    }
};

}  // namespace

TEST_F(Mpi, OneTwoAndThreeRanksWriteTheSingleProcessesBytes) {
    // A CT scan (smoothed, resampled along z) and a distance field (neither).
    const fs::path cube = mDir / "cube.nrrd";
    ASSERT_EQ(run("synth cube -o " + cube.string() + " --dims 40,38,36 --no-exact").exitCode, 0);
    for (const fs::path& in : {phantom(), cube}) {
        SCOPED_TRACE(in.filename().string());
        ASSERT_EQ(run("run " + in.string() + " -q --write vertices,gradients -o " + (mDir / "single").string()).exitCode, 0);
        const char* bricks[] = {"", " --brick 16,8,2", " --brick 1000,4,3"};
        for (int n = 1; n <= 3; ++n) {
            const fs::path out = mDir / ("ranks" + std::to_string(n));
            const Result r = run("run " + in.string() + " -q --threads 1 --write vertices,gradients -o " + out.string() +
                                 bricks[n - 1], n);
            ASSERT_EQ(r.exitCode, 0) << r.err;
            for (const char* f : {"features.ply", "vertices.ply", "gradients.h5"})
                EXPECT_TRUE(slurp(mDir / "single" / f) == slurp(out / f)) << n << " ranks: " << f;
            std::ifstream a(mDir / "single" / "summary.json"), b(out / "summary.json");
            const nlohmann::json ja = nlohmann::json::parse(a), jb = nlohmann::json::parse(b);
            EXPECT_EQ(ja["counts"], jb["counts"]);
            if (n > 1) {
                EXPECT_EQ(jb["engine"]["mode"], "mpi");
                EXPECT_EQ(jb["shards"].size(), static_cast<std::size_t>(n));
            }
            for (const auto& e : fs::directory_iterator(out))  // the ranks' part folders are gone
                EXPECT_EQ(e.path().filename().string().rfind(".sharpct-ranks", 0), std::string::npos) << e.path();
        }
    }
}

TEST_F(Mpi, AFailingRankStopsEveryRankWithItsMessageAndNoOutputs) {
    const fs::path in = phantom();
    const fs::path out = mDir / "out";
    const Result r = run("run " + in.string() + " --threads 1 --brick 1000,16,2 --write vertices -o " +
                             out.string() + " --inject-failure 30 --inject-failure-rank 1",
                         3);
    EXPECT_NE(r.exitCode, 0);
    EXPECT_NE(r.err.find("sharpct: error: rank 1: feature stage"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("injected failure"), std::string::npos) << r.err;
    EXPECT_TRUE(!fs::exists(out) || fs::is_empty(out)) << "outputs or part folders left in " << out;
    // Bad input fails on every rank alike: one message, exit 2.
    const Result bad = run("run " + (mDir / "missing.nrrd").string() + " -o " + out.string(), 2);
    EXPECT_NE(bad.exitCode, 0);
    EXPECT_NE(bad.err.find("missing.nrrd"), std::string::npos) << bad.err;
}
