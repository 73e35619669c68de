#include "chunk_codec.hpp"

#include "deflate_writer.hpp"

#include "sharpct/error.hpp"

#include <zlib.h>

#include <array>
#include <cmath>
#include <cstring>
#include <string>

namespace sharpct::io::detail {

namespace {

// A byte plane's histogram and whether LZ77 pays on it. Order-0 entropy of 7.8 bits or more
// leaves nothing for LZ77 either. A match costs LZ77 some 15-20 bits, more than a few
// literals of a skewed plane: single repeated bytes do not pay (the sign and exponent bytes
// of a noisy scan's gradients repeat often and lose a fifth with LZ77), strings of 4 bytes
// of one value or equal to those one record back do. LZ77 when more than 6 % of the
// bytes start such a string (noisy CT scans: at most 5.1 %; a distance field: 8.7 % and up,
// bench/README.md) or the entropy is under 1.5 bits (runs); otherwise Huffman coding alone
// compresses better and several times faster.
struct PlaneCensus {
    ByteHistogram histogram{};
    bool lz = false;
};

// Four tables summed at the end: a run of one byte value would otherwise make every
// increment wait for the one before.
void countBytes(const std::uint8_t* p, std::size_t n, ByteHistogram& histogram) {
    std::array<ByteHistogram, 4> tables{};
    std::size_t i = 0;
    for (; i + 4 <= n; i += 4) {
        ++tables[0][p[i]];
        ++tables[1][p[i + 1]];
        ++tables[2][p[i + 2]];
        ++tables[3][p[i + 3]];
    }
    for (; i < n; ++i) ++tables[0][p[i]];
    for (std::size_t v = 0; v < 256; ++v)
        histogram[v] = tables[0][v] + tables[1][v] + tables[2][v] + tables[3][v];
}

PlaneCensus census(const std::uint8_t* p, std::size_t n, std::size_t period) {
    PlaneCensus c;
    countBytes(p, n, c.histogram);
    double entropy = 0.0;
    for (const std::uint32_t count : c.histogram) {
        if (count == 0) continue;
        const double q = static_cast<double>(count) / static_cast<double>(n);
        entropy -= q * std::log2(q);
    }
    if (entropy >= 7.8) return c;
    std::size_t repeats = 0;
    const auto word = [p](std::size_t i) {
        std::uint32_t w;
        std::memcpy(&w, p + i, sizeof w);
        return w;
    };
    // Bytes i ... i + 3: one value four times, or the 4 bytes one record back.
    for (std::size_t i = period; i + 4 <= n; ++i) {
        const std::uint32_t w = word(i);
        repeats += (w == (w & 0xFFu) * 0x01010101u) | (w == word(i - period));
    }
    c.lz = entropy < 1.5 || static_cast<double>(repeats) > 0.06 * static_cast<double>(n);
    return c;
}

void shuffle(const std::uint8_t* in, std::size_t n, std::size_t elementBytes, std::uint8_t* out) {
    const std::size_t count = n / elementBytes;
    for (std::size_t b = 0; b < elementBytes; ++b) {
        std::uint8_t* plane = out + b * count;
        for (std::size_t i = 0; i < count; ++i) plane[i] = in[i * elementBytes + b];
    }
}

// RFC 1950's header: deflate with a 32 KiB window, the level's class as zlib writes it.
std::uint16_t zlibHeader(int level) {
    const unsigned levelClass = level < 2 ? 0 : level < 6 ? 1 : level == 6 ? 2 : 3;
    const unsigned header = (0x78u << 8) | levelClass << 6;
    return static_cast<std::uint16_t>(header + 31 - header % 31);
}

}  // namespace

struct ChunkDeflater::Impl {
    z_stream lz{};  // raw deflate (no zlib wrapper): the LZ77 planes' blocks
    int level = 1;
    std::vector<std::uint8_t> shuffled;
    std::vector<PlaneCensus> planes;
    std::vector<PlaneCoding> codings;

    void lzBlocks(DeflateWriter& writer, const std::uint8_t* p, std::size_t n, bool last);
};

// n bytes through zlib's LZ77 at the level, continuing the writer's stream: zlib takes the
// writer's last bits (deflatePrime) and, unless its blocks end the stream, ends them with an
// empty stored block (Z_SYNC_FLUSH), so the writer goes on at a byte boundary.
void ChunkDeflater::Impl::lzBlocks(DeflateWriter& writer, const std::uint8_t* p, std::size_t n,
                                   bool last) {
    deflateReset(&lz);
    const PendingBits pending = writer.takePending();
    if (pending.count != 0 &&
        deflatePrime(&lz, pending.count, static_cast<int>(pending.value)) != Z_OK)
        throw IoError("zlib could not continue a chunk's deflate stream");
    const std::size_t room = deflateBound(&lz, static_cast<uLong>(n)) + 16;
    lz.next_in = const_cast<Bytef*>(p);
    lz.avail_in = static_cast<uInt>(n);
    lz.next_out = writer.reserve(room);
    lz.avail_out = static_cast<uInt>(room);
    const int rc = deflate(&lz, last ? Z_FINISH : Z_SYNC_FLUSH);
    if (last ? rc != Z_STREAM_END : rc != Z_OK || lz.avail_in != 0 || lz.avail_out == 0)
        throw IoError("zlib could not compress a chunk (deflate returned " + std::to_string(rc) +
                      ")");
    writer.advance(room - lz.avail_out);
}

ChunkDeflater::ChunkDeflater(int level) : mImpl(std::make_unique<Impl>()) {
    mImpl->level = level;
    // zlib's defaults otherwise (32 KiB window, memLevel 8): what compress2, and so HDF5's
    // own deflate filter, uses.
    if (deflateInit2(&mImpl->lz, level, Z_DEFLATED, -15, 8, Z_DEFAULT_STRATEGY) != Z_OK)
        throw IoError("cannot start a zlib compressor at level " + std::to_string(level));
}

ChunkDeflater::~ChunkDeflater() {
    deflateEnd(&mImpl->lz);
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
    mImpl->planes.resize(elementBytes);
    mImpl->codings.assign(elementBytes, PlaneCoding::Lz);
    for (std::size_t b = 0; b < elementBytes; ++b)
        mImpl->planes[b] = census(planes + b * planeBytes, planeBytes, period);

    out.clear();
    DeflateWriter writer(out);
    writer.bits(zlibHeader(mImpl->level) >> 8, 8);
    writer.bits(zlibHeader(mImpl->level) & 0xFF, 8);
    for (std::size_t b = 0; b < elementBytes;) {
        const std::uint8_t* p = planes + b * planeBytes;
        std::size_t e = b + 1;
        if (mImpl->planes[b].lz) {
            while (e < elementBytes && mImpl->planes[e].lz) ++e;
            mImpl->lzBlocks(writer, p, (e - b) * planeBytes, e == elementBytes);
        } else {
            // The smaller of the two by their exact sizes; stored when they are equal.
            const LiteralCode code(mImpl->planes[b].histogram);
            const bool literals = code.blockBits() < writer.storedBits(planeBytes);
            if (literals)
                writer.literals(p, planeBytes, code, e == elementBytes);
            else
                writer.stored(p, planeBytes, e == elementBytes);
            mImpl->codings[b] = literals ? PlaneCoding::Literals : PlaneCoding::Stored;
        }
        b = e;
    }
    writer.finish();
    const uLong adler = adler32_z(adler32_z(0, nullptr, 0), planes, n);
    for (int shift = 24; shift >= 0; shift -= 8)
        out.push_back(static_cast<std::uint8_t>(adler >> shift));
    if (out.size() < n) return true;
    out.assign(planes, planes + n);
    return false;
}

const std::vector<PlaneCoding>& ChunkDeflater::planeCodings() const {
    return mImpl->codings;
}

}  // namespace sharpct::io::detail
