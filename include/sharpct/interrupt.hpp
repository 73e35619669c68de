/// @file interrupt.hpp
/// @brief Cancellation (and the share done) of a long run through an interface the caller
///        implements, as OpenVDB's util::NullInterrupter: the library never installs signal
///        handlers or prints; the command-line tool maps SIGINT/SIGTERM onto one of these.
#pragma once

namespace sharpct {

class Interrupter {
public:
    virtual ~Interrupter() = default;
    /// Asked between units of work (the engine's chunks, the job's passes), from one thread at
    /// a time, with the share of the current pass done in [0, 1]. True stops the run: it
    /// throws Cancelled, and a job leaves no output behind.
    virtual bool wasInterrupted(double fractionDone) = 0;
};

}  // namespace sharpct
