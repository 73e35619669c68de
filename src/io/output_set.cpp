#include "sharpct/io/output_set.hpp"

#include "sharpct/error.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <system_error>
#include <utility>

namespace sharpct::io {

namespace fs = std::filesystem;

namespace {

// Process-wide, so two OutputSets on the same folder in one process never hand out the same
// temporary name.
std::atomic<unsigned long> gTempCounter{0};

std::string errnoText(int err) { return std::error_code(err, std::generic_category()).message(); }

// Data must be on disk before the rename is, or a crash right after commit can leave a final
// name pointing at an empty file on file systems that reorder metadata ahead of data.
void syncFile(const fs::path& p) {
    const int fd = ::open(p.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
        const int err = errno;
        throw IoError("cannot open output '" + p.string() + "' to flush it: " + errnoText(err));
    }
    const int rc = ::fsync(fd);
    const int err = errno;
    ::close(fd);
    // EINVAL: the file system does not support fsync (some FUSE/network mounts); nothing
    // more can be done there, and the rename is still correct.
    if (rc != 0 && err != EINVAL)
        throw IoError("cannot flush output '" + p.string() + "' to disk: " + errnoText(err));
}

// Makes the renames themselves durable. Best effort: some file systems refuse fsync on a
// folder, and the outputs are complete and correctly named either way.
void syncDir(const fs::path& dir) noexcept {
    const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd < 0) return;
    (void)::fsync(fd);
    ::close(fd);
}

}  // namespace

OutputSet::OutputSet(fs::path dir) : mDir(std::move(dir)) {}

OutputSet::~OutputSet() {
    if (mState == State::Open) abandon();
}

void OutputSet::requireOpen(const char* what) const {
    if (mState != State::Open)
        throw std::logic_error(std::string("OutputSet::") + what + " called after " +
                               (mState == State::Committed ? "commit()" : "abandon()") +
                               " for output folder '" + mDir.string() + "'");
}

fs::path OutputSet::add(const std::string& finalName) {
    requireOpen("add()");
    const fs::path name(finalName);
    if (finalName.empty() || name.has_parent_path() || name.filename() != name ||
        finalName == "." || finalName == "..")
        throw ValueError("output name '" + finalName +
                         "' must be a plain file name without a folder part");
    for (const Entry& e : mEntries) {
        if (e.finalName == finalName)
            throw ValueError("output '" + finalName + "' added twice to '" + mDir.string() +
                             "'");
    }
    if (mEntries.empty()) {
        std::error_code ec;
        fs::create_directories(mDir, ec);
        if (ec || !fs::is_directory(mDir))
            throw IoError("cannot create output folder '" + mDir.string() +
                          "': " + (ec ? ec.message() : std::string("not a folder")));
    }
    const std::string tempName = "." + finalName + ".tmp-" + std::to_string(::getpid()) + "-" +
                                 std::to_string(gTempCounter.fetch_add(1));
    mEntries.push_back({finalName, mDir / tempName});
    return mEntries.back().tempPath;
}

void OutputSet::commit() {
    requireOpen("commit()");
    // Check and flush everything first: a missing output (a writer that never ran) is by far
    // the most likely failure, and finding it before the first rename keeps the folder
    // unchanged.
    for (const Entry& e : mEntries) {
        std::error_code ec;
        if (!fs::is_regular_file(e.tempPath, ec))
            throw IoError("output '" + (mDir / e.finalName).string() +
                          "' was never written (temporary '" + e.tempPath.string() +
                          "' is missing)");
        syncFile(e.tempPath);
    }
    for (; mRenamed < mEntries.size(); ++mRenamed) {
        const Entry& e = mEntries[mRenamed];
        const fs::path target = mDir / e.finalName;
        std::error_code ec;
        fs::rename(e.tempPath, target, ec);
        if (ec)
            throw IoError("cannot rename '" + e.tempPath.string() + "' to '" + target.string() +
                          "': " + ec.message() +
                          (mRenamed > 0 ? " (earlier outputs of this run were already renamed)"
                                        : ""));
    }
    syncDir(mDir);
    mState = State::Committed;
}

void OutputSet::abandon() noexcept {
    if (mState != State::Open) return;
    for (std::size_t i = mRenamed; i < mEntries.size(); ++i) {
        std::error_code ec;
        fs::remove(mEntries[i].tempPath, ec);  // a temporary never written is fine
    }
    mState = State::Abandoned;
}

}  // namespace sharpct::io
