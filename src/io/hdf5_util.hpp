/// @file io/hdf5_util.hpp (internal to src/io)
/// @brief Small shared pieces of the HDF5 readers and writers: error silencing, the innermost
///        error message, and an owning handle for hid_t.
#pragma once

#include <hdf5.h>

#include <string>
#include <utility>

namespace sharpct::io::detail {

// HDF5 prints its error stack to stderr by default; sharpct reports errors as exceptions.
// In a thread-safe HDF5 build (Debian's is one) the setting belongs to the calling thread,
// and a streaming engine may call from any worker, so every entry point calls this.
//
// The first call (before any other HDF5 call: every entry point starts here) also keeps HDF5
// from shutting itself down at exit: after a write failed (a full disk), closing leaves the
// file half-open, and HDF5's exit handler would crash on it (SIGSEGV in H5F__close_cb). Every
// file sharpct opens is closed by its owner before a normal exit.
inline void silenceHdf5() {
    static const bool noExitHandler = (H5dont_atexit(), true);
    (void)noExitHandler;
    thread_local bool done = false;
    if (!done) {
        H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
        done = true;
    }
}

// The innermost message of HDF5's error stack (the most specific one, e.g. "unable to open
// file: ... errno = 2, ... 'No such file or directory'"); clears the stack.
inline std::string hdf5Detail() {
    std::string detail;
    H5Ewalk2(
        H5E_DEFAULT, H5E_WALK_DOWNWARD,
        [](unsigned, const H5E_error2_t* e, void* out) -> herr_t {
            if (e && e->desc && *e->desc) *static_cast<std::string*>(out) = e->desc;
            return 0;
        },
        &detail);
    H5Eclear2(H5E_DEFAULT);
    if (detail.empty()) return {};
    // A failed system call comes as "file write failed: time = ...\n, filename = ..., errno =
    // 28, error message = 'No space left on device', buf = ...": keep what failed and why.
    const std::size_t colon = detail.find(':'), message = detail.find("error message = '");
    if (colon != std::string::npos && message != std::string::npos) {
        const std::size_t from = message + 17, to = detail.find('\'', from);
        detail = detail.substr(0, colon) + ": " + detail.substr(from, to == std::string::npos ? to : to - from);
    }
    for (char& c : detail)
        if (c == '\n' || c == '\r') c = ' ';
    return " (HDF5: " + detail + ")";
}

/// Owns one HDF5 identifier and closes it with the matching H5?close.
class Handle {
public:
    using Closer = herr_t (*)(hid_t);
    Handle() = default;
    Handle(hid_t id, Closer closer) : mId(id), mCloser(closer) {}
    ~Handle() { reset(); }
    Handle(Handle&& o) noexcept : mId(std::exchange(o.mId, H5I_INVALID_HID)), mCloser(o.mCloser) {}
    Handle& operator=(Handle&& o) noexcept {
        if (this != &o) {
            reset();
            mId = std::exchange(o.mId, H5I_INVALID_HID);
            mCloser = o.mCloser;
        }
        return *this;
    }
    Handle(const Handle&) = delete;
    Handle& operator=(const Handle&) = delete;

    hid_t get() const { return mId; }
    bool valid() const { return mId >= 0; }
    /// Closes now; returns false if HDF5 reported an error.
    bool close() {
        if (mId < 0) return true;
        const herr_t rc = mCloser(std::exchange(mId, H5I_INVALID_HID));
        return rc >= 0;
    }
    void reset() noexcept { (void)close(); }

private:
    hid_t mId = H5I_INVALID_HID;
    Closer mCloser = nullptr;
};

}  // namespace sharpct::io::detail
