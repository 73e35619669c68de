#include "mpi.hpp"

#include "sharpct/error.hpp"
#include "sharpct/shard.hpp"

#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <functional>
#include <limits>
#include <vector>
#include <filesystem>
#include <string>
#include <system_error>

#ifdef SHARPCT_HAVE_MPI
#include <mpi.h>
#endif

namespace sharpct::cli {

namespace fs = std::filesystem;

namespace {

/// The number of ranks a launcher says this process is one of (1 when none started it).
int launchedRanks() {
    for (const char* var : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE", "MPI_LOCALNRANKS"})
        if (const char* v = std::getenv(var)) return std::max(1, std::atoi(v));
    return 1;
}

}  // namespace

#ifndef SHARPCT_HAVE_MPI

void execMpiTool(char** argv) {
    if (launchedRanks() <= 1) return;
    std::error_code ec;
    const fs::path self = fs::read_symlink("/proc/self/exe", ec);
    if (ec) return;
    const fs::path tool = self.parent_path() / "sharpct-mpi";
    if (::access(tool.c_str(), X_OK) == 0) ::execv(tool.c_str(), argv);
}

MpiSession::MpiSession(int&, char**&) {}
MpiSession::~MpiSession() = default;

JobReport runRanks(const MpiSession&, JobOptions job, detail::EngineHooks hooks, Interrupter&, int) {
    if (launchedRanks() > 1)
        throw ValueError("this sharpct was built without MPI (install libopenmpi-dev and rebuild): each of the " +
                         std::to_string(launchedRanks()) + " processes would compute the whole volume");
    return detail::runJob(job, hooks);
}

#else

namespace {

constexpr int kStopTag = 7;

/// The tool's interrupter, and a stop message from a failing rank.
class RankInterrupter final : public Interrupter {
public:
    RankInterrupter(Interrupter& inner, MPI_Comm comm, bool probe)
        : mInner(inner), mComm(comm), mProbe(probe) {}
    void start(const char* phase) override { mInner.start(phase); }
    bool wasInterrupted(double fraction) override {
        if (mInner.wasInterrupted(fraction)) return true;
        if (mProbe && !mByPeer) {
            int flag = 0;
            MPI_Iprobe(MPI_ANY_SOURCE, kStopTag, mComm, &flag, MPI_STATUS_IGNORE);
            mByPeer = flag != 0;
        }
        return mByPeer;
    }
    bool stoppedByPeer() const { return mByPeer; }

private:
    Interrupter& mInner;
    MPI_Comm mComm;
    bool mProbe, mByPeer = false;
};

/// The outcome of a step on every rank: the first failing rank's message (empty: all ok).
std::string agree(const std::string& myError, bool failed, int rank) {
    int first = failed ? rank : std::numeric_limits<int>::max();
    MPI_Allreduce(MPI_IN_PLACE, &first, 1, MPI_INT, MPI_MIN, MPI_COMM_WORLD);
    if (first == std::numeric_limits<int>::max()) return {};
    int length = rank == first ? static_cast<int>(myError.size()) : 0;
    MPI_Bcast(&length, 1, MPI_INT, first, MPI_COMM_WORLD);
    std::string message = rank == first ? myError : std::string(static_cast<std::size_t>(length), ' ');
    MPI_Bcast(message.data(), length, MPI_CHAR, first, MPI_COMM_WORLD);
    return "rank " + std::to_string(first) + ": " + (message.empty() ? "failed" : message);
}

}  // namespace

void execMpiTool(char**) {}

MpiSession::MpiSession(int& argc, char**& argv) {
    if (launchedRanks() <= 1 && !std::getenv("OMPI_COMM_WORLD_RANK")) return;
    int provided = 0;
    MPI_Init_thread(&argc, &argv, MPI_THREAD_SERIALIZED, &provided);
    mInitialised = true;
    MPI_Comm_rank(MPI_COMM_WORLD, &mRank);
    MPI_Comm_size(MPI_COMM_WORLD, &mSize);
}

MpiSession::~MpiSession() {
    if (mInitialised) MPI_Finalize();
}

JobReport runRanks(const MpiSession& mpi, JobOptions job, detail::EngineHooks hooks, Interrupter& stop,
                   int failRank) {
    if (!mpi.ranks()) return detail::runJob(job, hooks);
    const int rank = mpi.rank(), size = mpi.size();
    int threading = 0;
    MPI_Query_thread(&threading);
    MPI_Comm stopComm;
    MPI_Comm_dup(MPI_COMM_WORLD, &stopComm);
    // The parts' folder, named by rank 0's process and the rank count.
    long id = rank == 0 ? static_cast<long>(::getpid()) : 0;
    MPI_Bcast(&id, 1, MPI_LONG, 0, MPI_COMM_WORLD);
    const fs::path finalDir = job.outputDir;
    const fs::path partsDir = finalDir / (".sharpct-ranks-" + std::to_string(id) + "-" + std::to_string(size));
    const fs::path myPart = partsDir / ("rank-" + std::to_string(rank));
    const std::function<void(const std::string&)> log = job.log;
    job.shard = ShardSpec{rank + 1, size};
    job.outputDir = myPart;
    if (rank != 0) job.log = nullptr;
    if (failRank >= 0 && rank != failRank) hooks.injectFailureAtChunk = -1;
    RankInterrupter interrupter(stop, stopComm, threading >= MPI_THREAD_SERIALIZED);
    job.stream.interrupter = &interrupter;

    // Each rank's shard; a failure tells every other rank at once.
    std::string error;
    bool failed = false;
    try {
        detail::runJob(job, hooks);
    } catch (const std::exception& e) {
        failed = !interrupter.stoppedByPeer();
        error = e.what();
        if (failed) {
            int one = 1;
            for (int r = 0; r < size; ++r)
                if (r != rank) MPI_Send(&one, 1, MPI_INT, r, kStopTag, stopComm);
        }
    }
    int failures = failed ? 1 : 0;
    MPI_Allreduce(MPI_IN_PLACE, &failures, 1, MPI_INT, MPI_SUM, MPI_COMM_WORLD);
    for (int i = 0; i < failures - (failed ? 1 : 0); ++i) {  // every stop message sent to this rank
        int one = 0;
        MPI_Recv(&one, 1, MPI_INT, MPI_ANY_SOURCE, kStopTag, stopComm, MPI_STATUS_IGNORE);
    }
    MPI_Comm_free(&stopComm);
    std::string outcome = agree(error, failed, rank);

    // Rank 0 merges the parts into the final folder; every rank learns how that went.
    JobReport report;
    if (outcome.empty()) {
        std::string mergeError;
        bool mergeFailed = false;
        if (rank == 0) {
            MergeOptions m;
            m.outputDir = finalDir;
            m.log = log;
            m.commandLine = job.commandLine;
            m.engine = "mpi";
            std::vector<fs::path> parts;
            for (int r = 0; r < size; ++r) parts.push_back(partsDir / ("rank-" + std::to_string(r)));
            try {
                report = mergeParts(parts, m);
            } catch (const std::exception& e) {
                mergeFailed = true;
                mergeError = e.what();
            }
        }
        outcome = agree(mergeError, mergeFailed, rank);
    }
    std::error_code ec;
    fs::remove_all(myPart, ec);
    MPI_Barrier(MPI_COMM_WORLD);
    if (rank == 0) fs::remove(partsDir, ec);
    if (!outcome.empty()) throw ValueError(outcome);
    return report;
}

#endif

}  // namespace sharpct::cli
