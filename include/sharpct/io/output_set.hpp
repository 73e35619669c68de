/// @file io/output_set.hpp
/// @brief All-or-nothing outputs: files are written under temporary names in the output
///        folder and renamed to their final names only when the whole run succeeded.
///
/// A run that fails half-way (an exception, a full disk) must not leave a features.ply from
/// this run beside a gradients.h5 from the previous one. Every output is therefore written
/// to a hidden temporary in the same folder (`DIR/.features.ply.tmp-<pid>-<n>`) and
/// commit() renames them all at the end. Rename within one folder is atomic per file on
/// POSIX (rename(2) replaces an existing target in one step, so a reader sees either the old
/// or the new file, never a partial one); the set as a whole is not atomic, but commit()
/// checks every temporary before it renames the first, so the only way to end up with a
/// mixed set is a rename failing after an earlier one succeeded (e.g. the folder removed
/// under us), which commit() reports.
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
#include <string>
#include <vector>

namespace sharpct::io {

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

    /// Flushes every temporary to disk (fsync), then renames each to its final name in the
    /// order added, replacing an existing file of that name. Throws IoError naming the file
    /// if a temporary is missing (checked for all before any rename) or a rename fails; the
    /// temporaries not yet renamed are removed by the destructor. Cost: one fsync per file.
    void commit();

    /// Removes every temporary now (e.g. on a cancelled run); afterwards the set is closed.
    /// Never throws.
    void abandon() noexcept;

    const std::filesystem::path& dir() const { return mDir; }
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

    std::filesystem::path mDir;
    std::vector<Entry> mEntries;
    std::size_t mRenamed = 0;  ///< entries [0, mRenamed) are already at their final names
    State mState = State::Open;
};

}  // namespace sharpct::io
