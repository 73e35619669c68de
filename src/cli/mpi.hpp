/// @file cli/mpi.hpp
/// @brief `mpirun -np N sharpct run IN -o DIR`: each rank computes one shard (shard.hpp) into
///        a part folder under DIR, rank 0 merges them into DIR; every rank ends with the same
///        outcome.
///
/// Rank r computes shard r + 1 of N into `DIR/.sharpct-ranks-<id>/rank-<r>` (DIR on a file
/// system every rank sees, as a cluster's scratch is) and reads only its planes, their halo
/// and the sample planes. A rank that fails tells the others at once; they stop at their next
/// chunk (the Interrupter), and every rank then throws the first failing rank's error (exit 2,
/// one message, from rank 0), with no outputs in DIR and the part folders removed. When all
/// succeed, rank 0 merges: the outputs are byte-identical to one process's for any N.
///
/// OpenMPI is optional. The tool built without it (sharpct) becomes sharpct-mpi, the same
/// tool linked with MPI, from its own folder, when a launcher started it as one of several
/// ranks (execMpiTool), so a plain run loads no MPI library; where there is no sharpct-mpi a
/// rank refuses to run rather than compute the whole volume N times.
#pragma once

#include "sharpct/detail/engine_hooks.hpp"
#include "sharpct/interrupt.hpp"
#include "sharpct/job.hpp"

namespace sharpct::cli {

/// In the tool built without MPI, started as one of several ranks: replaces the process by
/// sharpct-mpi from the same folder with the same arguments, if it is there (else returns).
void execMpiTool(char** argv);

/// MPI for the life of the tool: initialised only when a launcher (mpirun, srun) started the
/// process, finalised at the end.
class MpiSession {
public:
    MpiSession(int& argc, char**& argv);
    ~MpiSession();
    MpiSession(const MpiSession&) = delete;
    MpiSession& operator=(const MpiSession&) = delete;

    int rank() const { return mRank; }
    int size() const { return mSize; }
    /// Started as one of several ranks (size() > 1).
    bool ranks() const { return mSize > 1; }

private:
    int mRank = 0, mSize = 1;
    bool mInitialised = false;
};

/// Runs `job` as this rank's shard and merges on rank 0 (see the file comment). `stop` is the
/// tool's interrupter (signals, progress), asked as well. `hooks`: the tool's testing aids;
/// `failRank` >= 0: only that rank keeps hooks.injectFailureAtChunk. Returns rank 0's report
/// on every rank.
JobReport runRanks(const MpiSession& mpi, JobOptions job, detail::EngineHooks hooks, Interrupter& stop,
                   int failRank);

}  // namespace sharpct::cli
