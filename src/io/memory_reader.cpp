#include "sharpct/io/memory_reader.hpp"

#include <cstring>

namespace sharpct::io {

MemoryReader::MemoryReader(const Volume& volume) : mVolume(volume) {
    if (volume.components() != 1) throw ValueError(volume.sourcePath + ": not a scalar volume");
    mInfo.geometry = volume.geometry();
    mInfo.type = volume.scalarType();
    mInfo.sourcePath = volume.sourcePath;
    mInfo.format = "memory";
    mInfo.isovalueHint = volume.isovalueHint;
    mInfo.keyValues = volume.keyValues;
}

void MemoryReader::readBox(const Box& box, void* out) {
    const GridGeometry& g = mVolume.geometry();
    if (!g.vertexBox().contains(box) || box.empty())
        throw ValueError(mInfo.sourcePath + ": box outside the volume");
    const std::size_t size = scalarSize(mInfo.type);
    const std::size_t row = static_cast<std::size_t>(box.hi.x - box.lo.x) * size;
    auto* dst = static_cast<std::byte*>(out);
    for (Index z = box.lo.z; z < box.hi.z; ++z)
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            const std::size_t src = static_cast<std::size_t>(g.linearVertex({box.lo.x, y, z})) * size;
            std::memcpy(dst, mVolume.bytes() + src, row);
            dst += row;
        }
    mBytesRead += static_cast<std::uint64_t>(box.count()) * size;
    checkSamples(box, out, mInfo.sourcePath);  // as every reader: finite samples only
}

}  // namespace sharpct::io
