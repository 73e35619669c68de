#include "record_file.hpp"

#include "sharpct/error.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <system_error>
#include <utility>

namespace sharpct::detail {

namespace fs = std::filesystem;

namespace {
constexpr std::size_t kBufferBytes = std::size_t{1} << 20;
std::string errnoText(int err) { return std::error_code(err, std::generic_category()).message(); }
}  // namespace

RecordFile::RecordFile(std::FILE* f, fs::path path, std::string what)
    : mFile(f), mPath(std::move(path)), mWhat(std::move(what)), mBuffer(kBufferBytes) {}

RecordFile::~RecordFile() {
    if (mFile) std::fclose(mFile);
}

void RecordFile::put(const void* bytes, std::size_t n) {
    const auto* b = static_cast<const unsigned char*>(bytes);
    while (n > 0) {
        const std::size_t k = std::min(n, mBuffer.size());
        std::memcpy(reserve(k), b, k);
        commit(k);
        b += k;
        n -= k;
    }
}

void RecordFile::put(const std::string& bytes) { put(bytes.data(), bytes.size()); }

void RecordFile::flush() {
    if (mFill != 0 && std::fwrite(mBuffer.data(), 1, mFill, mFile) != mFill) fail("cannot write to");
    mWritten += mFill;
    mFill = 0;
}

void RecordFile::append(RecordFile& from) {
    from.flush();
    if (std::fflush(from.mFile) != 0 || std::fseek(from.mFile, 0, SEEK_SET) != 0)
        from.fail("cannot read back");
    flush();
    for (;;) {
        const std::size_t n = std::fread(mBuffer.data(), 1, mBuffer.size(), from.mFile);
        if (n == 0) break;
        if (std::fwrite(mBuffer.data(), 1, n, mFile) != n) fail("cannot write to");
        mWritten += n;
    }
    if (std::ferror(from.mFile)) from.fail("cannot read back");
}

void RecordFile::patch(long offset, const void* bytes, std::size_t n) {
    flush();
    if (std::fseek(mFile, offset, SEEK_SET) != 0 || std::fwrite(bytes, 1, n, mFile) != n)
        fail("cannot patch the counts in");
    if (std::fseek(mFile, 0, SEEK_END) != 0) fail("cannot write to");
}

void RecordFile::close() {
    flush();
    std::FILE* f = std::exchange(mFile, nullptr);
    if (std::fclose(f) != 0) fail("cannot close");
}

void RecordFile::fail(const char* verb) const {
    const int err = errno;
    throw IoError(std::string(verb) + " " + mWhat + " '" + mPath.string() + "': " + errnoText(err));
}

std::FILE* openForWrite(const fs::path& path, const std::string& what) {
    std::FILE* f = std::fopen(path.c_str(), "wb");
    if (!f) {
        const int err = errno;
        throw IoError("cannot create " + what + " '" + path.string() + "': " + errnoText(err));
    }
    return f;
}

std::FILE* openScratch(const fs::path& dir, const fs::path& forPath, const std::string& what) {
    const int fd = ::open(dir.empty() ? "." : dir.c_str(), O_TMPFILE | O_RDWR | O_CLOEXEC, 0600);
    std::FILE* f = fd >= 0 ? ::fdopen(fd, "w+b") : std::tmpfile();
    if (!f) {
        const int err = errno;
        if (fd >= 0) ::close(fd);
        throw IoError("cannot create a scratch file for " + what + " '" + forPath.string() +
                      "': " + errnoText(err));
    }
    return f;
}

}  // namespace sharpct::detail
