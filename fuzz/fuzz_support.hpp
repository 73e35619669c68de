/// @file fuzz/fuzz_support.hpp
/// @brief What every fuzz target shares: the input as a file (the parsers read files), a
///        bounded read of what opened, and the one outcome allowed besides success, a
///        sharpct::Error. Anything else (a crash, another exception, a hang) is a finding.
#pragma once

#include "sharpct/error.hpp"
#include "sharpct/io/reader.hpp"

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <system_error>
#include <vector>

namespace sharpct_fuzz {

/// A folder of this process's own under TMPDIR (or /tmp), made once.
inline const std::filesystem::path& scratch() {
    static const std::filesystem::path dir = [] {
        const char* t = std::getenv("TMPDIR");
        std::filesystem::path d = std::filesystem::path(t && *t ? t : "/tmp") /
                                  ("sharpct-fuzz-" + std::to_string(::getpid()));
        std::filesystem::create_directories(d);
        return d;
    }();
    return dir;
}

/// Writes `bytes` to a file of its own, scratch()/N-name, removed with the object: each input
/// is a new file (inode), as a user's files are, so nothing keyed by the file (the HDF5 child
/// check) mistakes one input for the last.
class InputFile {
public:
    InputFile(const std::string& name, const std::uint8_t* data, std::size_t size) {
        static unsigned long counter = 0;
        mPath = (scratch() / (std::to_string(counter++) + "-" + name)).string();
        std::ofstream out(mPath, std::ios::binary | std::ios::trunc);
        out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    }
    ~InputFile() {
        std::error_code ec;
        std::filesystem::remove(mPath, ec);
    }
    InputFile(const InputFile&) = delete;
    InputFile& operator=(const InputFile&) = delete;
    const std::string& path() const { return mPath; }

private:
    std::string mPath;
};

/// A fixed file in scratch() (made once): what an input may name beside it.
inline std::string writeFixedFile(const std::string& name, const std::uint8_t* data, std::size_t size) {
    const std::filesystem::path p = scratch() / name;
    std::ofstream out(p, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    return p.string();
}

/// Reads the first planes of what opened (at most 4 MiB of samples): the sample checks and
/// decoders run, but a header that validly promises a large volume costs no time.
inline void readSome(sharpct::io::VolumeReader& reader) {
    const sharpct::io::VolumeInfo& info = reader.info();
    const sharpct::Index3 n = info.geometry.dims;
    const std::uint64_t planeBytes =
        static_cast<std::uint64_t>(n.x) * static_cast<std::uint64_t>(n.y) * sharpct::scalarSize(info.type);
    if (planeBytes == 0 || planeBytes > (4u << 20)) return;
    const sharpct::Index planes = std::min<sharpct::Index>(n.z, std::max<sharpct::Index>(1, (4u << 20) / planeBytes));
    std::vector<std::byte> buffer(static_cast<std::size_t>(planeBytes * static_cast<std::uint64_t>(planes)));
    reader.readBox({{0, 0, 0}, {n.x, n.y, planes}}, buffer.data());
}

/// Opens `path` as a volume and reads some of it; a sharpct::Error is a correct answer.
inline void openAndRead(const std::string& path, const sharpct::io::RawOptions& raw = {}) {
    try {
        auto reader = sharpct::io::openVolume(path, raw);
        readSome(*reader);
    } catch (const sharpct::Error&) {
    }
}

}  // namespace sharpct_fuzz
