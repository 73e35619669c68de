#include "chunk_codec.hpp"

#include "sharpct/error.hpp"

#include <zlib.h>

#include <array>
#include <cmath>
#include <cstring>
#include <string>

namespace sharpct::io::detail {

namespace {

enum class Coding { Stored, Huffman, Lz };

// The deflate settings of one byte plane, from its byte histogram and its repeats. Order-0
// entropy of 7.8 bits or more leaves Huffman codes under 2.5 % to gain: stored. Repeats of the
// previous byte or of the byte one record back (LZ77's matches) beyond what independent bytes
// of that histogram would give (at most twice the sum of squared frequencies), or an entropy
// under 1.5 bits (runs), pay for LZ77; otherwise Huffman coding alone compresses as well and
// several times faster.
Coding chooseCoding(const std::uint8_t* p, std::size_t n, std::size_t period) {
    std::array<std::uint32_t, 256> histogram{};
    std::size_t repeats = 0;
    for (std::size_t i = 0; i < n; ++i) ++histogram[p[i]];
    for (std::size_t i = period; i < n; ++i) repeats += (p[i] == p[i - 1]) | (p[i] == p[i - period]);
    double entropy = 0.0, collision = 0.0;
    for (const std::uint32_t count : histogram) {
        if (count == 0) continue;
        const double q = static_cast<double>(count) / static_cast<double>(n);
        entropy -= q * std::log2(q);
        collision += q * q;
    }
    if (entropy >= 7.8) return Coding::Stored;
    const double repeatRate = static_cast<double>(repeats) / static_cast<double>(n);
    if (entropy < 1.5 || repeatRate > 2.0 * collision + 0.05) return Coding::Lz;
    return Coding::Huffman;
}

void shuffle(const std::uint8_t* in, std::size_t n, std::size_t elementBytes, std::uint8_t* out) {
    const std::size_t count = n / elementBytes;
    for (std::size_t b = 0; b < elementBytes; ++b) {
        std::uint8_t* plane = out + b * count;
        for (std::size_t i = 0; i < count; ++i) plane[i] = in[i * elementBytes + b];
    }
}

}  // namespace

struct ChunkDeflater::Impl {
    z_stream stream{};
    int level = 1;
    std::vector<std::uint8_t> shuffled;

    std::size_t deflatePlanes(const std::uint8_t* planes, std::size_t n, std::size_t elementBytes,
                              const std::vector<Coding>& codings, std::vector<std::uint8_t>& out);
};

// One zlib stream of the byte planes, each with its own settings; 0 if it does not fit out.
std::size_t ChunkDeflater::Impl::deflatePlanes(const std::uint8_t* planes, std::size_t n,
                                               std::size_t elementBytes,
                                               const std::vector<Coding>& codings,
                                               std::vector<std::uint8_t>& out) {
    const std::size_t planeBytes = n / elementBytes;
    deflateReset(&stream);
    stream.next_out = out.data();
    stream.avail_out = static_cast<uInt>(out.size());
    int rc = Z_OK;
    for (std::size_t b = 0; b < elementBytes && rc == Z_OK; ++b) {
        rc = deflateParams(&stream, codings[b] == Coding::Stored ? 0 : level,
                           codings[b] == Coding::Huffman ? Z_HUFFMAN_ONLY : Z_DEFAULT_STRATEGY);
        if (rc != Z_OK) break;
        stream.next_in = const_cast<Bytef*>(planes + b * planeBytes);
        stream.avail_in = static_cast<uInt>(planeBytes);
        rc = deflate(&stream, b + 1 == elementBytes ? Z_FINISH : Z_NO_FLUSH);
    }
    return rc == Z_STREAM_END ? out.size() - stream.avail_out : 0;
}

ChunkDeflater::ChunkDeflater(int level) : mImpl(std::make_unique<Impl>()) {
    mImpl->level = level;
    // zlib's defaults otherwise (32 KiB window, memLevel 8): what compress2, and so HDF5's
    // own deflate filter, uses.
    if (deflateInit(&mImpl->stream, level) != Z_OK)
        throw IoError("cannot start a zlib compressor at level " + std::to_string(level));
}

ChunkDeflater::~ChunkDeflater() {
    deflateEnd(&mImpl->stream);
}

bool ChunkDeflater::encode(const std::uint8_t* bytes, std::size_t n, std::size_t elementBytes,
                           std::size_t period, std::vector<std::uint8_t>& out) {
    const std::uint8_t* planes = bytes;
    if (elementBytes > 1) {
        mImpl->shuffled.resize(n);
        shuffle(bytes, n, elementBytes, mImpl->shuffled.data());
        planes = mImpl->shuffled.data();
    }
    const std::size_t planeBytes = n / elementBytes;
    std::vector<Coding> codings(elementBytes);
    for (std::size_t b = 0; b < elementBytes; ++b)
        codings[b] = chooseCoding(planes + b * planeBytes, planeBytes, period);
    // Room for any plane stored (5 bytes a block of at most 16 KiB) plus the flushes
    // between planes; a stream that would not fit is not smaller than n anyway.
    out.resize(compressBound(static_cast<uLong>(n)) + 64 * elementBytes);
    const std::size_t size = mImpl->deflatePlanes(planes, n, elementBytes, codings, out);
    if (size != 0 && size < n) {
        out.resize(size);
        return true;
    }
    out.assign(planes, planes + n);
    return false;
}

}  // namespace sharpct::io::detail
