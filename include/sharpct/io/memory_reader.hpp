/// @file io/memory_reader.hpp
/// @brief A VolumeReader over a volume already in memory (the built-in demo volume, tests), so
///        the streaming engine and the slab statistics can run on it like on a file.
#pragma once

#include "sharpct/io/reader.hpp"

namespace sharpct::io {

class MemoryReader final : public VolumeReader {
public:
    /// Reads from `volume`, which must outlive the reader (a scalar volume).
    explicit MemoryReader(const Volume& volume);
    void readBox(const Box& box, void* out) override;

private:
    const Volume& mVolume;
};

}  // namespace sharpct::io
