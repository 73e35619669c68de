/// @file io/output_set.hpp
/// @brief All-or-nothing outputs: files are written under temporary names in the output
///        folder and renamed to their final names only when the whole run succeeded.
///
/// A run that fails half-way (an exception, a full disk) must not leave a features.ply from
/// this run beside a gradients.h5 from the previous one. Every output is therefore written
/// to a hidden temporary in the same folder (`DIR/.features.ply.tmp-<pid>-<n>`) and
/// commit() renames them all at the end. Rename within one folder is atomic per file on
/// POSIX (rename(2) replaces an existing target in one step, so a reader sees either the old
/// or the new file, never a partial one). The set as a whole is made safe by three rules:
///
/// - **One writer per folder**: the first add() takes an exclusive lock on the folder
///   (flock(2) on the folder itself, held until the set is committed or destroyed); a second
///   run on the same folder fails there with an IoError, before it writes anything. With the
///   lock held, temporaries left in the folder by a killed run are stale and are removed.
/// - **A record file**: with setRecord(), commit() removes the previous record first and
///   renames the new one last, so a folder holds a record only beside the complete set it
///   describes (a run killed during the renames leaves no record, never a wrong one).
/// - **Owned names**: the previous outputs of the tool that this set does not write again are
///   removed at commit, so nothing stale looks current.
///
/// - **A journal**: commit() first writes its steps (removals, then renames) to
///   `.sharpct-commit`, flushed, then carries them out and removes it. A run killed during
///   the renames leaves the journal; the next set to claim the folder completes those steps
///   first, so the interrupted set ends up complete (its temporaries were flushed whole).
///
/// commit() checks every temporary before it renames the first; a rename failing after an
/// earlier one succeeded (e.g. the folder removed under us) is reported, with no record left.
///
/// Typical use:
/// @code
///     io::OutputSet outputs(dir);
///     io::PlyPointWriter ply(outputs.add("features.ply"), comment);
///     ... write, ply.close() ...
///     outputs.commit();   // if anything above throws, ~OutputSet removes the temporaries
/// @endcode
#pragma once

#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace sharpct::io {

/// Prefix of the temporary folders that writers of several files (io/writer.hpp's convert)
/// make beside their output: `DIR/.sharpct-tmp-<pid>-<n>-<name>/`, renamed into DIR at the end.
inline constexpr const char* kTemporaryFolderPrefix = ".sharpct-tmp-";

/// The final name of an OutputSet temporary's file name (`.<name>.tmp-<pid>-<n>` -> `<name>`),
/// or nothing for any other name.
std::optional<std::string> temporaryFinalName(const std::string& fileName);

/// The path a user knows an output by, for messages: DIR/NAME for an OutputSet temporary
/// (DIR/.NAME.tmp-<pid>-<n>) or a file in a writer's temporary folder
/// (DIR/.sharpct-tmp-<pid>-<n>-<name>/NAME); any other path as it is.
std::filesystem::path publicPath(const std::filesystem::path& path);

class OutputSet {
public:
    /// Outputs will go to folder dir; nothing is created until the first add().
    explicit OutputSet(std::filesystem::path dir);
    /// Removes every temporary unless commit() succeeded; never throws.
    ~OutputSet();

    OutputSet(const OutputSet&) = delete;
    OutputSet& operator=(const OutputSet&) = delete;

    /// Registers output finalName (a plain file name, no folder part) and returns the
    /// temporary path to write it to, `DIR/.<finalName>.tmp-<pid>-<n>`. Creates DIR (and its
    /// parents) on the first call. The file itself is not created. Throws ValueError for a
    /// name with a folder part or a name added twice, IoError if DIR cannot be created, and
    /// std::logic_error after commit() or abandon().
    std::filesystem::path add(const std::string& finalName);

    /// If the folder exists, takes its lock now, so that a second run on it fails before its
    /// work rather than after (and removes stale temporaries); otherwise the first add()
    /// creates the folder and locks it. Throws IoError when another run holds it.
    void claimExistingFolder();

    /// The record (a final name this set will add; summary.json for a run) and every name the
    /// tool may leave in such a folder (the record among them or not). See the file comment.
    void setRecord(std::string recordName, std::vector<std::string> ownedNames);

    /// Flushes every temporary to disk (fsync), then renames each to its final name in the
    /// order added (the record last, the previous record and stale owned outputs removed
    /// first), replacing an existing file of that name. Throws IoError naming the file
    /// if a temporary is missing (checked for all before any rename) or a rename fails; the
    /// temporaries not yet renamed are removed by the destructor. Cost: one fsync per file.
    void commit();

    /// Removes every temporary now (e.g. on a cancelled run), and the folder if this set
    /// created it and it is empty; afterwards the set is closed. Never throws.
    void abandon() noexcept;

    const std::filesystem::path& dir() const { return mDir; }
    /// The temporary path of an added output, or empty if finalName was not added.
    std::filesystem::path tempPath(const std::string& finalName) const {
        for (const Entry& e : mEntries)
            if (e.finalName == finalName) return e.tempPath;
        return {};
    }
    /// Final path of an added output (DIR/finalName).
    std::filesystem::path finalPath(const std::string& finalName) const { return mDir / finalName; }
    bool committed() const { return mState == State::Committed; }

private:
    struct Entry {
        std::string finalName;
        std::filesystem::path tempPath;
    };
    enum class State { Open, Committed, Abandoned };

    void requireOpen(const char* what) const;
    void lockFolder();
    void removeStaleTemporaries() const;
    void writeJournal() const;
    void replayJournal(bool live) const;
    void unlockFolder() noexcept;

    std::filesystem::path mDir;
    std::vector<Entry> mEntries;
    std::size_t mRenamed = 0;  ///< entries [0, mRenamed) are already at their final names
    State mState = State::Open;
    int mLockFd = -1;          ///< the folder, open and flock()ed from the first add()
    bool mCreatedDir = false;  ///< the first add() created the folder (abandon() removes it if empty)
    std::string mRecord;
    std::vector<std::string> mOwned;
};

}  // namespace sharpct::io
