/// @file io/chunk_codec.hpp (internal to src/io)
/// @brief HDF5 chunks compressed by the caller (so that many threads compress at once and
///        H5Dwrite_chunk stores the result): the stream HDF5's shuffle and deflate filters
///        decode, encoded byte plane by byte plane.
///
/// HDF5's shuffle filter (elements wider than a byte) stores byte 0 of every element, then
/// byte 1, ...; its deflate filter then stores one zlib stream. Gradients of noisy scans have
/// byte planes of near-uniform bytes (the low mantissa) beside very redundant ones (sign and
/// exponent), so each plane is coded on its own inside the one stream: planes whose bytes
/// repeat at the element pattern (smooth fields: the same component of the next vertex, or
/// runs) go through zlib's LZ77 at the chosen level, the others become stored blocks or one
/// block of literals under a Huffman code of the plane's histogram (io/deflate_writer.hpp),
/// whichever is smaller by their exact sizes. Consecutive LZ77 planes are one zlib pass, so a
/// chunk whose every plane wants LZ77 is what zlib's compress2 writes at the level. The
/// choices are functions of the bytes, so a chunk's encoding depends on its content and
/// zlib's version alone. Any zlib decoder reads it; bench/README.md has the sizes and speeds
/// against plain deflate.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace sharpct::io::detail {

/// How a byte plane of a chunk was coded.
enum class PlaneCoding { Stored, Literals, Lz };

/// One thread's chunk compressor (holds a zlib stream and its buffers; not thread-safe).
class ChunkDeflater {
public:
    /// level: zlib's 1 (fastest) ... 9, for the byte planes that go through LZ77.
    explicit ChunkDeflater(int level);
    ~ChunkDeflater();
    ChunkDeflater(const ChunkDeflater&) = delete;
    ChunkDeflater& operator=(const ChunkDeflater&) = delete;

    /// Encodes n bytes (whole elements of elementBytes bytes) as the filters shuffle (when
    /// elementBytes > 1) and deflate store them, into out (resized). period: elements per
    /// record (3 for the components of a vector), where smooth data repeats. Returns false
    /// when deflating would not shrink the chunk: out then holds the shuffled bytes as they
    /// are, to be written with deflate's bit set in the chunk's filter mask — what HDF5
    /// itself stores then, deflate being an optional filter.
    bool encode(const std::uint8_t* bytes, std::size_t n, std::size_t elementBytes,
                std::size_t period, std::vector<std::uint8_t>& out);
    /// The codings of the last chunk's byte planes (whether or not it shrank).
    const std::vector<PlaneCoding>& planeCodings() const;

private:
    struct Impl;
    std::unique_ptr<Impl> mImpl;
};

}  // namespace sharpct::io::detail
