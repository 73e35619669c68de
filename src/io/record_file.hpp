/// @file io/record_file.hpp (internal)
/// @brief A buffered output file of binary records, with scratch files that are appended to
///        it at the end — the streamed outputs whose counts are known only at close (mesh.ply,
///        the VTP files). Every error is an IoError naming the output.
#pragma once

#include <cstddef>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

namespace sharpct::detail {

/// A FILE with a buffer of records in front of it; errors name `what` ("mesh file") and path.
class RecordFile {
public:
    RecordFile(std::FILE* f, std::filesystem::path path, std::string what);
    ~RecordFile();
    RecordFile(const RecordFile&) = delete;
    RecordFile& operator=(const RecordFile&) = delete;

    /// Room for n bytes (at most the buffer's 1 MiB) at the returned pointer; commit(n) keeps them.
    unsigned char* reserve(std::size_t n) {
        if (mBuffer.size() - mFill < n) flush();
        return mBuffer.data() + mFill;
    }
    void commit(std::size_t n) { mFill += n; }
    void put(const std::string& bytes);
    void put(const void* bytes, std::size_t n);
    void flush();
    /// Bytes written so far (flushed or buffered).
    std::size_t size() const { return mWritten + mFill; }
    /// Appends everything `from` holds (its buffer flushed) at the end of this file.
    void append(RecordFile& from);
    /// Rewrites bytes at offset (a count field), leaving the file's length as it is.
    void patch(long offset, const void* bytes, std::size_t n);
    void close();
    [[noreturn]] void fail(const char* verb) const;

private:
    std::FILE* mFile;
    std::filesystem::path mPath;
    std::string mWhat;
    std::vector<unsigned char> mBuffer;
    std::size_t mFill = 0, mWritten = 0;
};

/// Creates (truncates) path for writing.
std::FILE* openForWrite(const std::filesystem::path& path, const std::string& what);

/// An unnamed file in `dir` (O_TMPFILE: gone when closed or when the process dies), or,
/// where the file system lacks those, tmpfile()'s; for the output `forPath`.
std::FILE* openScratch(const std::filesystem::path& dir, const std::filesystem::path& forPath,
                       const std::string& what);

}  // namespace sharpct::detail
