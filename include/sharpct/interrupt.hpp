/// @file interrupt.hpp
/// @brief Cancellation and progress of a long run through an interface the caller
///        implements, as OpenVDB's util::NullInterrupter: the library never installs signal
///        handlers or prints; the command-line tool maps SIGINT/SIGTERM onto one of these and
///        draws its progress line from what it is told.
#pragma once

namespace sharpct {

class Interrupter {
public:
    virtual ~Interrupter() = default;
    /// A phase of the run begins ("statistics pass", "main pass", "sparsification", "writing
    /// outputs"); the fractions that follow are of this phase. Default: nothing.
    virtual void start(const char* phase) { (void)phase; }
    /// Asked between units of work (the engine's chunks, the job's passes), from one thread at
    /// a time, with the share of the current pass done in [0, 1]. True stops the run: it
    /// throws Cancelled, and a job leaves no output behind.
    virtual bool wasInterrupted(double fractionDone) = 0;
};

}  // namespace sharpct
