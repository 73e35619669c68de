#include "sharpct/io/output_set.hpp"

#include "sharpct/error.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <optional>
#include <stdexcept>
#include <system_error>
#include <utility>

namespace sharpct::io {

namespace fs = std::filesystem;

namespace {

// Process-wide, so two OutputSets on the same folder in one process never hand out the same
// temporary name.
std::atomic<unsigned long> gTempCounter{0};

// The commit journal in the output folder (see writeJournal).
constexpr const char* kJournal = ".sharpct-commit";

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

std::optional<std::string> temporaryFinalName(const std::string& n) {
    const std::size_t at = n.rfind(".tmp-");
    if (n.size() < 2 || n[0] != '.' || at == std::string::npos || at < 2) return std::nullopt;
    const std::string tail = n.substr(at + 5);  // <pid>-<n>
    const std::size_t dash = tail.find('-');
    const auto digits = [](const std::string& t) {
        return !t.empty() && t.find_first_not_of("0123456789") == std::string::npos;
    };
    if (dash == std::string::npos || !digits(tail.substr(0, dash)) || !digits(tail.substr(dash + 1)))
        return std::nullopt;
    return n.substr(1, at - 1);
}

std::filesystem::path publicPath(const std::filesystem::path& p) {
    if (const auto name = temporaryFinalName(p.filename().string())) return p.parent_path() / *name;
    const std::string folder = p.parent_path().filename().string();
    if (folder.rfind(kTemporaryFolderPrefix, 0) == 0) return p.parent_path().parent_path() / p.filename();
    return p;
}

OutputSet::OutputSet(fs::path dir) : mDir(std::move(dir)) {}

OutputSet::~OutputSet() {
    if (mState == State::Open) abandon();
    unlockFolder();
}

void OutputSet::setRecord(std::string recordName, std::vector<std::string> ownedNames) {
    requireOpen("setRecord()");
    mRecord = std::move(recordName);
    mOwned = std::move(ownedNames);
}

void OutputSet::claimExistingFolder() {
    requireOpen("claimExistingFolder()");
    std::error_code ec;
    if (mLockFd >= 0 || !fs::is_directory(mDir, ec)) return;
    lockFolder();
    replayJournal(false);
    removeStaleTemporaries();
}

void OutputSet::lockFolder() {
    mLockFd = ::open(mDir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (mLockFd < 0) {
        const int err = errno;
        throw IoError("cannot open output folder '" + mDir.string() + "': " + errnoText(err));
    }
    if (::flock(mLockFd, LOCK_EX | LOCK_NB) == 0) return;
    const int err = errno;
    if (err == EWOULDBLOCK) {
        unlockFolder();
        throw IoError("output folder '" + mDir.string() +
                      "' is in use by another sharpct run (wait for it, or choose another -o)");
    }
    // ENOLCK / EINVAL: a file system without locks; the run goes on without one.
}

void OutputSet::unlockFolder() noexcept {
    if (mLockFd >= 0) ::close(mLockFd);  // closing releases the flock
    mLockFd = -1;
}

// Temporaries are named .<name>.tmp-<pid>-<n>; with the folder locked, none can be live.
void OutputSet::removeStaleTemporaries() const {
    std::error_code ec;
    fs::remove(mDir / (std::string(kJournal) + ".tmp"), ec);
    for (const fs::directory_entry& e : fs::directory_iterator(mDir, ec)) {
        if (!temporaryFinalName(e.path().filename().string())) continue;
        std::error_code rm;
        if (e.is_regular_file(rm)) fs::remove(e.path(), rm);
    }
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
        mCreatedDir = !fs::exists(mDir, ec);
        fs::create_directories(mDir, ec);
        if (ec || !fs::is_directory(mDir))
            throw IoError("cannot create output folder '" + mDir.string() +
                          "': " + (ec ? ec.message() : std::string("not a folder")));
        if (mLockFd < 0) {
            lockFolder();
            replayJournal(false);
            removeStaleTemporaries();
        }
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
    // The record goes last: it is renamed into place only beside the complete set.
    std::stable_partition(mEntries.begin(), mEntries.end(),
                          [&](const Entry& e) { return e.finalName != mRecord; });
    writeJournal();
    try {
        replayJournal(true);
    } catch (...) {
        std::error_code ec;
        fs::remove(mDir / kJournal, ec);  // the rest is abandoned: nothing left to roll forward
        throw;
    }
    mRenamed = mEntries.size();
    mState = State::Committed;
    unlockFolder();
}

// One line per step: "remove<TAB>name" for the previous record and the superseded outputs,
// then "rename<TAB>temporary<TAB>name" per entry, the record last. Written under a temporary
// name, flushed, then renamed into place: it exists whole or not at all.
void OutputSet::writeJournal() const {
    std::string text;
    if (!mRecord.empty()) text += "remove\t" + mRecord + "\n";
    for (const std::string& name : mOwned) {
        bool written = false;
        for (const Entry& e : mEntries) written = written || e.finalName == name;
        if (!written && name != mRecord) text += "remove\t" + name + "\n";
    }
    for (const Entry& e : mEntries)
        text += "rename\t" + e.tempPath.filename().string() + "\t" + e.finalName + "\n";
    const fs::path tmp = mDir / (std::string(kJournal) + ".tmp");
    {
        std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
        out << text;
        out.close();
        if (!out) throw IoError("cannot write the commit journal '" + tmp.string() + "'");
    }
    syncFile(tmp);
    std::error_code ec;
    fs::rename(tmp, mDir / kJournal, ec);
    if (ec) throw IoError("cannot rename '" + tmp.string() + "' into place: " + ec.message());
    syncDir(mDir);
}

// Carries out the journal's steps, then removes it. Live (this run's commit), a failed rename
// throws; replaying a killed run's journal at claim, steps whose temporary is gone are done
// already and failures are skipped (the stale temporaries are removed next).
void OutputSet::replayJournal(bool live) const {
    std::ifstream in(mDir / kJournal, std::ios::binary);
    if (!in) return;
    std::vector<std::vector<std::string>> steps;
    for (std::string line; std::getline(in, line);) {
        std::vector<std::string> fields;
        std::size_t from = 0;
        for (std::size_t tab; (tab = line.find('\t', from)) != std::string::npos; from = tab + 1)
            fields.push_back(line.substr(from, tab - from));
        fields.push_back(line.substr(from));
        steps.push_back(std::move(fields));
    }
    in.close();
    const auto plainName = [](const std::string& n) {
        return !n.empty() && n != "." && n != ".." && n.find('/') == std::string::npos;
    };
    bool renamed = false;
    for (const std::vector<std::string>& f : steps) {
        std::error_code ec;
        if (f.size() == 2 && f[0] == "remove" && plainName(f[1])) {
            fs::remove(mDir / f[1], ec);
        } else if (f.size() == 3 && f[0] == "rename" && plainName(f[1]) && plainName(f[2])) {
            if (!live && !fs::exists(mDir / f[1], ec)) continue;
            fs::rename(mDir / f[1], mDir / f[2], ec);
            if (ec && live)
                throw IoError("cannot rename '" + (mDir / f[1]).string() + "' to '" +
                              (mDir / f[2]).string() + "': " + ec.message() +
                              (renamed ? " (earlier outputs of this run were already renamed)" : ""));
            renamed = renamed || !ec;
        }
    }
    syncDir(mDir);
    std::error_code ec;
    fs::remove(mDir / kJournal, ec);
    syncDir(mDir);
}

void OutputSet::abandon() noexcept {
    if (mState != State::Open) return;
    for (std::size_t i = mRenamed; i < mEntries.size(); ++i) {
        std::error_code ec;
        fs::remove(mEntries[i].tempPath, ec);  // a temporary never written is fine
    }
    // A folder this set created goes too if nothing else was put in it meanwhile.
    std::error_code ec;
    if (mCreatedDir && mRenamed == 0 && fs::is_empty(mDir, ec) && !ec) {
        unlockFolder();
        fs::remove(mDir, ec);
    }
    mState = State::Abandoned;
}

}  // namespace sharpct::io
