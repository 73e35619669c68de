/// @file io/box_spill.hpp (internal to src/io)
/// @brief Boxes of per-vertex gradients and marks kept in an unnamed scratch file until the
///        planes they belong to are stored in order (gradients.h5 of a columns run, or boxes
///        written out of plane order).
#pragma once

#include "sharpct/grid.hpp"

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <vector>

namespace sharpct::io::detail {

class BoxSpill {
public:
    /// An unnamed scratch file in forPath's folder (gone when closed or when the process
    /// dies), named after forPath in errors. Throws IoError if it cannot be created.
    explicit BoxSpill(const std::filesystem::path& forPath);
    ~BoxSpill();
    BoxSpill(const BoxSpill&) = delete;
    BoxSpill& operator=(const BoxSpill&) = delete;

    /// Appends a box: box.count() * 3 floats and box.count() marks, x fastest. 13 bytes of
    /// disk a vertex; no memory kept but the box. Throws IoError on a write failure.
    void add(const Box& box, const float* gradientXYZ, const std::uint8_t* reliable);
    /// Copies what the boxes hold of the vertices [first, last) of a grid of dims (linear
    /// vertex indices, x fastest; whole rows) into gradientXYZ and reliable, which hold those
    /// vertices; boxes are applied in the order added, so where they overlap the last wins.
    void fill(const Index3& dims, Index first, Index last, float* gradientXYZ,
              std::uint8_t* reliable);

private:
    struct Record {
        Box box;
        std::uint64_t offset;  // of its gradients; its marks follow them
    };
    void writeAt(const void* data, std::uint64_t bytes, std::uint64_t offset);
    void readAt(void* data, std::uint64_t bytes, std::uint64_t offset);
    void fillPlane(const Record& r, const Index3& dims, Index z, Index y0, Index y1, Index first,
                   float* gradientXYZ, std::uint8_t* reliable);

    std::filesystem::path mPath;
    std::FILE* mFile;
    std::vector<Record> mRecords;
    std::uint64_t mEnd = 0;
    std::vector<float> mRowsGradient;  // one plane's rows of a box, read back
    std::vector<std::uint8_t> mRowsReliable;
};

}  // namespace sharpct::io::detail
