/// @file io/deflate_writer.hpp (internal to src/io)
/// @brief Deflate blocks (RFC 1951) written without LZ77: stored blocks and dynamic-Huffman
///        blocks of literals only, with their exact sizes known before they are written.
///
/// The byte planes of a shuffled chunk that LZ77 would not shrink are coded byte by byte
/// (io/chunk_codec.hpp): a block of literals needs a histogram, a code and one table lookup
/// per byte, several times faster than zlib's Huffman-only strategy, which still runs its
/// general block machinery. Any inflater decodes these blocks; the writer leaves the zlib
/// header and checksum (RFC 1950) and the LZ77 blocks to its caller.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace sharpct::io::detail {

/// How often each byte value occurs in a plane.
using ByteHistogram = std::array<std::uint32_t, 256>;

/// Code lengths of an optimal prefix code for weights[0, n) whose codes are at most
/// maxLength bits long (package-merge), into lengths[0, n): 0 for a weight of 0. Fewer than
/// two nonzero weights get two codes of length 1 anyway (the first symbols of zero weight
/// take the second one), the code every inflater accepts. The code is complete (Kraft sum 1),
/// and ties are broken by symbol, so the lengths are a function of the weights alone.
/// Needs n <= 2^maxLength; cost O(n maxLength).
void limitedCodeLengths(const std::uint32_t* weights, int n, int maxLength, std::uint8_t* lengths);

/// The code of a literal-only dynamic-Huffman block for a byte histogram (plus the end of
/// block), limited to deflate's 15 bits, and the block's header.
class LiteralCode {
public:
    explicit LiteralCode(const ByteHistogram& histogram);

    /// The whole block in bits (header, tables, the bytes of the histogram, end of block).
    std::uint64_t blockBits() const { return mHeaderBits + mDataBits; }
    /// Code length of byte value or end-of-block symbol s (0 ... 256).
    int length(int s) const { return mLengths[s]; }

private:
    friend class DeflateWriter;
    static constexpr int kSymbols = 257;  // the bytes and end-of-block
    // The header's code-length symbols (0 ... 18) with their extra bits, in order.
    struct LengthSymbol {
        std::uint8_t symbol, extra;
    };
    std::array<std::uint8_t, kSymbols> mLengths{};
    // Each symbol's code, bit-reversed (deflate sends a code from its highest bit but packs
    // bits from the lowest), with its length in bits 16 and up: one load per byte coded.
    std::array<std::uint32_t, kSymbols> mEntries{};
    std::array<std::uint8_t, 19> mLengthCodeLengths{};
    std::array<std::uint16_t, 19> mLengthCodes{};  // bit-reversed too
    std::vector<LengthSymbol> mLengthSymbols;
    int mLengthCodesSent = 4;  // HCLEN + 4
    std::uint64_t mHeaderBits = 0, mDataBits = 0;
    std::uint64_t mBytes = 0;  // the histogram's total: literals() reserves room for these
};

/// Bits that a writer had not completed to a byte (fewer than 8), for the next encoder.
struct PendingBits {
    std::uint32_t value = 0;
    int count = 0;
};

/// Appends deflate blocks to a byte vector through a 64-bit bit buffer. The vector grows as
/// needed and holds slack beyond the bytes written until finish() trims it.
class DeflateWriter {
public:
    /// Writes after the bytes out holds now.
    explicit DeflateWriter(std::vector<std::uint8_t>& out);

    /// Bits written so far.
    std::uint64_t bitCount() const { return 8 * std::uint64_t(mPos) + std::uint64_t(mCount); }
    /// The size in bits of n bytes as stored blocks (at most 65 535 bytes each) written here.
    std::uint64_t storedBits(std::size_t n) const;

    /// value's count low bits (count <= 32), first bit first.
    void bits(std::uint32_t value, int count);
    /// Bytes as stored blocks; last: the last one ends the stream (BFINAL).
    void stored(const std::uint8_t* p, std::size_t n, bool last);
    /// Bytes as one block of literals under code, which must be built from these bytes'
    /// histogram (its exact size is the room the writer makes).
    void literals(const std::uint8_t* p, std::size_t n, const LiteralCode& code, bool last);

    /// Hands the bits not completed to a byte to another encoder (zlib's deflatePrime), which
    /// then writes at reserve(): the writer stands at a byte boundary with nothing pending.
    PendingBits takePending();
    /// Room for n more bytes, at the returned pointer; advance(k) keeps k of them.
    std::uint8_t* reserve(std::size_t n);
    void advance(std::size_t k) { mPos += k; }

    /// Pads the last byte with zero bits and trims the vector to the bytes written.
    void finish();

private:
    void flushBytes();
    void header(int type, bool last);
    void blockHeader(const LiteralCode& code, bool last);

    std::vector<std::uint8_t>& mOut;
    std::size_t mPos;           // bytes complete in mOut
    std::uint64_t mBuffer = 0;  // bits not yet in mOut, first bit lowest
    int mCount = 0;             // how many
};

}  // namespace sharpct::io::detail
