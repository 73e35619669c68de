#include "box_spill.hpp"

#include "record_file.hpp"
#include "sharpct/error.hpp"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <string>
#include <system_error>

namespace sharpct::io::detail {

namespace fs = std::filesystem;

namespace {
constexpr const char* kWhat = "gradients file";
}

BoxSpill::BoxSpill(const fs::path& forPath)
    : mPath(forPath), mFile(sharpct::detail::openScratch(forPath.parent_path(), forPath, kWhat)) {}

BoxSpill::~BoxSpill() { std::fclose(mFile); }

void BoxSpill::writeAt(const void* data, std::uint64_t bytes, std::uint64_t offset) {
    const auto* p = static_cast<const char*>(data);
    while (bytes > 0) {
        const ssize_t n = ::pwrite(::fileno(mFile), p, bytes, static_cast<off_t>(offset));
        if (n <= 0) {
            if (n < 0 && errno == EINTR) continue;
            throw IoError("cannot write the scratch file of " + std::string(kWhat) + " '" +
                          mPath.string() + "': " + std::generic_category().message(errno));
        }
        p += n;
        bytes -= static_cast<std::uint64_t>(n);
        offset += static_cast<std::uint64_t>(n);
    }
}

void BoxSpill::readAt(void* data, std::uint64_t bytes, std::uint64_t offset) {
    auto* p = static_cast<char*>(data);
    while (bytes > 0) {
        const ssize_t n = ::pread(::fileno(mFile), p, bytes, static_cast<off_t>(offset));
        if (n <= 0) {
            if (n < 0 && errno == EINTR) continue;
            throw IoError("cannot read back the scratch file of " + std::string(kWhat) + " '" +
                          mPath.string() + "': " +
                          (n == 0 ? std::string("short read") : std::generic_category().message(errno)));
        }
        p += n;
        bytes -= static_cast<std::uint64_t>(n);
        offset += static_cast<std::uint64_t>(n);
    }
}

void BoxSpill::add(const Box& box, const float* gradientXYZ, const std::uint8_t* reliable) {
    const auto count = static_cast<std::uint64_t>(box.count());
    writeAt(gradientXYZ, count * 3 * sizeof(float), mEnd);
    writeAt(reliable, count, mEnd + count * 3 * sizeof(float));
    mRecords.push_back({box, mEnd});
    mEnd += count * (3 * sizeof(float) + 1);
}

void BoxSpill::fill(const Index3& dims, Index first, Index last, float* gradientXYZ,
                    std::uint8_t* reliable) {
    const Index plane = dims.x * dims.y;
    const Index zFirst = first / plane, zLast = (last - 1) / plane;
    for (const Record& r : mRecords)
        for (Index z = std::max(r.box.lo.z, zFirst); z < std::min(r.box.hi.z, zLast + 1); ++z) {
            // The rows of plane z inside [first, last), then inside the box.
            const Index rowLo = z == zFirst ? (first - z * plane) / dims.x : 0;
            const Index rowHi = z == zLast ? (last - z * plane) / dims.x : dims.y;
            const Index y0 = std::max(rowLo, r.box.lo.y), y1 = std::min(rowHi, r.box.hi.y);
            if (y0 < y1) fillPlane(r, dims, z, y0, y1, first, gradientXYZ, reliable);
        }
}

// Rows [y0, y1) of plane z of record r: one read of each array (they are contiguous in the
// record, x fastest), then a copy row by row into the grid's layout.
void BoxSpill::fillPlane(const Record& r, const Index3& dims, Index z, Index y0, Index y1,
                         Index first, float* gradientXYZ, std::uint8_t* reliable) {
    const Index3 s = r.box.size();
    const auto width = static_cast<std::size_t>(s.x);
    const auto rows = static_cast<std::size_t>(y1 - y0);
    const auto start = static_cast<std::uint64_t>(((z - r.box.lo.z) * s.y + (y0 - r.box.lo.y)) * s.x);
    const auto count = static_cast<std::uint64_t>(r.box.count());
    mRowsGradient.resize(rows * width * 3);
    mRowsReliable.resize(rows * width);
    readAt(mRowsGradient.data(), mRowsGradient.size() * sizeof(float),
           r.offset + start * 3 * sizeof(float));
    readAt(mRowsReliable.data(), mRowsReliable.size(), r.offset + count * 3 * sizeof(float) + start);
    for (std::size_t j = 0; j < rows; ++j) {
        const auto at = static_cast<std::size_t>(
            (z * dims.y + y0 + static_cast<Index>(j)) * dims.x + r.box.lo.x - first);
        std::memcpy(gradientXYZ + 3 * at, mRowsGradient.data() + 3 * j * width, 3 * width * sizeof(float));
        std::memcpy(reliable + at, mRowsReliable.data() + j * width, width);
    }
}

}  // namespace sharpct::io::detail
