// The deflate block writer and the chunk codec on top of it (internal to src/io): every stream
// decodes with zlib's own uncompress, sizes are exact, codes are optimal within 15 bits.
#include "../../src/io/chunk_codec.hpp"
#include "../../src/io/deflate_writer.hpp"

#include <gtest/gtest.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <numeric>
#include <queue>
#include <string>
#include <utility>
#include <vector>

using sharpct::io::detail::ByteHistogram;
using sharpct::io::detail::ChunkDeflater;
using sharpct::io::detail::DeflateWriter;
using sharpct::io::detail::limitedCodeLengths;
using sharpct::io::detail::LiteralCode;
using sharpct::io::detail::PlaneCoding;

namespace {

using Bytes = std::vector<std::uint8_t>;

struct Random {
    std::uint64_t state = 0x9E3779B97F4A7C15ull;
    std::uint32_t next() {
        state = state * 6364136223846793005ull + 1442695040888963407ull;
        return static_cast<std::uint32_t>(state >> 33);
    }
};

Bytes uniformBytes(std::size_t n, Random& r) {
    Bytes b(n);
    for (auto& v : b) v = static_cast<std::uint8_t>(r.next() >> 7);
    return b;
}

// Independent bytes of about 3 bits of entropy (no runs beyond chance): Huffman's case.
Bytes skewedBytes(std::size_t n, Random& r) {
    Bytes b(n);
    for (auto& v : b) {
        const std::uint32_t x = r.next();
        v = static_cast<std::uint8_t>(
            std::min(31u, static_cast<std::uint32_t>(__builtin_ctz(x | 1u << 30)) * 4 + (x >> 28)));
    }
    return b;
}

// Runs and a repeating pattern: LZ77's case.
Bytes repetitiveBytes(std::size_t n, Random& r) {
    Bytes b(n);
    for (std::size_t i = 0; i < n; ++i)
        b[i] = static_cast<std::uint8_t>((i / 64) % 7 * 3 + (r.next() % 50 == 0));
    return b;
}

// Bytes whose counts are the Fibonacci numbers 1, 2, 3, 5, ... (values of them, in a shuffled
// order): with the end-of-block's count of 1 in front, the one optimal unlimited code of
// them is `values` bits deep.
Bytes fibonacciBytes(int values, Random& r) {
    Bytes b;
    std::uint32_t f0 = 1, f1 = 2;
    for (int v = 0; v < values; ++v) {
        b.insert(b.end(), f0, static_cast<std::uint8_t>(v * 7 + 3));
        f0 = std::exchange(f1, f0 + f1);
    }
    for (std::size_t i = b.size(); i > 1; --i) std::swap(b[i - 1], b[r.next() % i]);
    return b;
}

ByteHistogram histogramOf(const Bytes& b) {
    ByteHistogram h{};
    for (const std::uint8_t v : b) ++h[v];
    return h;
}

Bytes decompress(const Bytes& stream, std::size_t expected) {
    Bytes out(expected + 1);
    uLongf size = out.size();
    const int rc = uncompress(out.data(), &size, stream.data(), stream.size());
    EXPECT_EQ(rc, Z_OK) << "zlib's uncompress failed";
    out.resize(rc == Z_OK ? size : 0);
    return out;
}

enum class Block { Stored, Literals };

// A zlib stream of the planes, each as the given kind of block, with the writer's sizes
// checked against what it wrote.
Bytes zlibStream(const std::vector<Bytes>& planes, const std::vector<Block>& blocks) {
    Bytes out;
    DeflateWriter w(out);
    w.bits(0x78, 8);
    w.bits(0x01, 8);
    Bytes all;
    for (std::size_t i = 0; i < planes.size(); ++i) {
        const bool last = i + 1 == planes.size();
        const std::uint64_t before = w.bitCount();
        if (blocks[i] == Block::Stored) {
            const std::uint64_t bits = w.storedBits(planes[i].size());
            w.stored(planes[i].data(), planes[i].size(), last);
            EXPECT_EQ(w.bitCount() - before, bits) << "stored plane " << i;
        } else {
            const LiteralCode code(histogramOf(planes[i]));
            w.literals(planes[i].data(), planes[i].size(), code, last);
            EXPECT_EQ(w.bitCount() - before, code.blockBits()) << "literal plane " << i;
        }
        all.insert(all.end(), planes[i].begin(), planes[i].end());
    }
    w.finish();
    const uLong adler = adler32_z(adler32(0, nullptr, 0), all.data(), all.size());
    for (int shift = 24; shift >= 0; shift -= 8)
        out.push_back(static_cast<std::uint8_t>(adler >> shift));
    return out;
}

void expectRoundTrip(const std::vector<Bytes>& planes, const std::vector<Block>& blocks,
                     const std::string& what) {
    SCOPED_TRACE(what);
    Bytes all;
    for (const Bytes& p : planes) all.insert(all.end(), p.begin(), p.end());
    EXPECT_TRUE(decompress(zlibStream(planes, blocks), all.size()) == all);
}

double kraftSum(const std::vector<std::uint8_t>& lengths) {
    double sum = 0.0;
    for (const std::uint8_t l : lengths)
        if (l != 0) sum += std::ldexp(1.0, -l);
    return sum;
}

std::uint64_t costOf(const std::vector<std::uint32_t>& w,
                     const std::vector<std::uint8_t>& lengths) {
    std::uint64_t c = 0;
    for (std::size_t s = 0; s < w.size(); ++s) c += std::uint64_t(w[s]) * lengths[s];
    return c;
}

// An unlimited Huffman code's cost: the sum of the merged weights.
std::uint64_t huffmanCost(const std::vector<std::uint32_t>& w) {
    std::priority_queue<std::uint64_t, std::vector<std::uint64_t>, std::greater<>> q;
    for (const std::uint32_t x : w)
        if (x != 0) q.push(x);
    std::uint64_t cost = 0;
    while (q.size() > 1) {
        const std::uint64_t a = q.top();
        q.pop();
        const std::uint64_t b = q.top();
        q.pop();
        cost += a + b;
        q.push(a + b);
    }
    return cost;
}

std::vector<std::uint8_t> lengthsOf(const std::vector<std::uint32_t>& w, int maxLength) {
    std::vector<std::uint8_t> lengths(w.size());
    limitedCodeLengths(w.data(), static_cast<int>(w.size()), maxLength, lengths.data());
    return lengths;
}

}  // namespace

TEST(LimitedCodeLengths, AreCompleteWithinTheLimitAndOptimalWhereItDoesNotBind) {
    Random r;
    int bound = 0;
    for (int trial = 0; trial < 200; ++trial) {
        std::vector<std::uint32_t> w(257);
        for (auto& x : w) x = r.next() % 4 == 0 ? 0 : 1 + r.next() % (1u << (r.next() % 20));
        // Weights under 2^28 in all: no Huffman code of them is more than 41 bits deep.
        const auto free = lengthsOf(w, 48), limited = lengthsOf(w, 15);
        EXPECT_EQ(costOf(w, free), huffmanCost(w));
        EXPECT_LE(*std::max_element(limited.begin(), limited.end()), 15);
        for (std::size_t s = 0; s < w.size(); ++s) EXPECT_EQ(limited[s] == 0, w[s] == 0);
        EXPECT_DOUBLE_EQ(kraftSum(free), 1.0);
        EXPECT_DOUBLE_EQ(kraftSum(limited), 1.0);
        const int depth = *std::max_element(free.begin(), free.end());
        if (depth <= 15) EXPECT_EQ(costOf(w, limited), huffmanCost(w));
        bound += depth > 15;
    }
    EXPECT_GT(bound, 0) << "no trial needed the limit";
}

TEST(LimitedCodeLengths, ObeyTheLimitOnFibonacciWeightsAndAreOptimalThere) {
    // 30 Fibonacci weights: an unlimited code is 29 bits deep.
    std::vector<std::uint32_t> w;
    for (std::uint32_t a = 1, b = 1; w.size() < 30; a = std::exchange(b, a + b)) w.push_back(a);
    for (const int limit : {15, 7, 5}) {
        const auto lengths = lengthsOf(w, limit);
        EXPECT_EQ(*std::max_element(lengths.begin(), lengths.end()), limit);
        EXPECT_DOUBLE_EQ(kraftSum(lengths), 1.0);
        EXPECT_GT(costOf(w, lengths), huffmanCost(w));
    }
    // By hand: weights 1, 1, 2, 4, 8 within 3 bits; unlimited 4, 4, 3, 2, 1 (cost 30); the
    // optimum is 3, 3, 3, 3, 1 (cost 32; 3, 3, 2, 2, 2 costs 34).
    EXPECT_EQ(lengthsOf({1, 1, 2, 4, 8}, 3), (std::vector<std::uint8_t>{3, 3, 3, 3, 1}));
    EXPECT_EQ(lengthsOf({1, 1, 2, 4, 8}, 4), (std::vector<std::uint8_t>{4, 4, 3, 2, 1}));
}

// The cheapest lengths within the limit whose Kraft sum is at most 1, by trying them all.
std::uint64_t bruteForceCost(const std::vector<std::uint32_t>& w, int maxLength) {
    std::vector<std::uint8_t> lengths(w.size(), 1);
    std::uint64_t best = ~std::uint64_t(0);
    for (;;) {
        if (kraftSum(lengths) <= 1.0) best = std::min(best, costOf(w, lengths));
        std::size_t i = 0;
        while (i < lengths.size() && lengths[i] == maxLength) lengths[i++] = 1;
        if (i == lengths.size()) return best;
        ++lengths[i];
    }
}

TEST(LimitedCodeLengths, CostWhatTheBestCodeWithinTheLimitCosts) {
    Random r;
    for (int trial = 0; trial < 60; ++trial) {
        std::vector<std::uint32_t> w(5 + trial % 3);
        for (auto& x : w) x = 1 + r.next() % (1u << (r.next() % 10));
        for (const int limit : {3, 4, 5}) {
            const auto lengths = lengthsOf(w, limit);
            EXPECT_LE(*std::max_element(lengths.begin(), lengths.end()), limit);
            EXPECT_EQ(costOf(w, lengths), bruteForceCost(w, limit))
                << "trial " << trial << " limit " << limit;
        }
    }
}

TEST(LimitedCodeLengths, FewerThanTwoSymbolsStillGetTwoCodesOfOneBit) {
    EXPECT_EQ(lengthsOf({0, 0, 5, 0}, 15), (std::vector<std::uint8_t>{1, 0, 1, 0}));
    EXPECT_EQ(lengthsOf({5, 0, 0}, 15), (std::vector<std::uint8_t>{1, 1, 0}));
    EXPECT_EQ(lengthsOf({0, 0, 0}, 7), (std::vector<std::uint8_t>{1, 1, 0}));
    EXPECT_EQ(lengthsOf({3, 9}, 7), (std::vector<std::uint8_t>{1, 1}));
}

TEST(LiteralCode, SendsTheEndOfBlockAndNoLengthAbove15Bits) {
    Random r;
    const Bytes fib = fibonacciBytes(24, r);  // 196 416 bytes, 24 bits deep unlimited
    const LiteralCode code(histogramOf(fib));
    int longest = 0;
    for (int s = 0; s < 257; ++s) longest = std::max(longest, code.length(s));
    EXPECT_EQ(longest, 15);
    EXPECT_GT(code.length(256), 0);
}

TEST(DeflateWriter, RoundTripsEveryKindOfPlaneAsStoredAndAsLiterals) {
    Random r;
    const std::vector<std::pair<std::string, Bytes>> planes = {
        {"random", uniformBytes(100000, r)},
        {"constant", Bytes(5000, 42)},
        {"constant zeros", Bytes(70000, 0)},
        {"two symbols",
         [&] {
             Bytes b(30000);
             for (auto& v : b) v = r.next() % 5 == 0 ? 200 : 17;
             return b;
         }()},
        {"two symbols, 0 and 255",
         [&] {
             Bytes b(3000);
             for (auto& v : b) v = r.next() % 2 ? 255 : 0;
             return b;
         }()},
        {"skewed", skewedBytes(50000, r)},
        {"fibonacci", fibonacciBytes(24, r)},
        {"one byte", Bytes{7}},
        {"one byte 255", Bytes{255}},
    };
    for (const auto& [name, p] : planes)
        for (const Block b : {Block::Stored, Block::Literals})
            expectRoundTrip({p}, {b}, name + (b == Block::Stored ? " stored" : " as literals"));
}

TEST(DeflateWriter, StoredBlocksSplitAt65535Bytes) {
    Random r;
    for (const std::size_t n :
         {0u, 1u, 65534u, 65535u, 65536u, 65537u, 131070u, 131071u, 200000u}) {
        const Bytes p = uniformBytes(n, r);
        expectRoundTrip({p}, {Block::Stored}, "stored " + std::to_string(n));
        expectRoundTrip({p}, {Block::Literals}, "literals " + std::to_string(n));
        // After a block that ends inside a byte, so the padding varies.
        for (const std::size_t lead : {1u, 2u, 3u, 5u})
            expectRoundTrip({skewedBytes(lead, r), p}, {Block::Literals, Block::Stored},
                            "stored " + std::to_string(n) + " after " + std::to_string(lead));
    }
}

TEST(DeflateWriter, MixedBlocksInOneStream) {
    Random r;
    const std::vector<Bytes> planes = {
        uniformBytes(70000, r), skewedBytes(65537, r), Bytes(3, 9), fibonacciBytes(20, r), Bytes{1},
        uniformBytes(65535, r)};
    // Every assignment of the two kinds to the six planes.
    for (unsigned mask = 0; mask < 64; ++mask) {
        std::vector<Block> blocks;
        for (int i = 0; i < 6; ++i)
            blocks.push_back(mask >> i & 1 ? Block::Literals : Block::Stored);
        expectRoundTrip(planes, blocks, "mask " + std::to_string(mask));
    }
}

namespace {

// Elements of four bytes whose shuffled byte plane b is planes[b].
Bytes interleave(const std::vector<Bytes>& planes) {
    Bytes bytes(planes.size() * planes[0].size());
    for (std::size_t b = 0; b < planes.size(); ++b)
        for (std::size_t i = 0; i < planes[b].size(); ++i)
            bytes[i * planes.size() + b] = planes[b][i];
    return bytes;
}

}  // namespace

TEST(ChunkDeflater, EveryCombinationOfPlaneCodingsDecodes) {
    // Each plane of a float chunk stored (uniform bytes), literals (skewed) or LZ77
    // (repetitive): all 81 combinations, through zlib's uncompress.
    Random r;
    const std::size_t n = 24576;  // vertices x 3 components
    const std::vector<PlaneCoding> kinds = {PlaneCoding::Stored, PlaneCoding::Literals,
                                            PlaneCoding::Lz};
    ChunkDeflater deflater(1);
    for (int combo = 0; combo < 81; ++combo) {
        std::vector<Bytes> planes;
        std::vector<PlaneCoding> want;
        for (int b = 0, c = combo; b < 4; ++b, c /= 3) {
            want.push_back(kinds[c % 3]);
            planes.push_back(want.back() == PlaneCoding::Stored ? uniformBytes(n, r)
                             : want.back() == PlaneCoding::Lz   ? repetitiveBytes(n, r)
                                                                : skewedBytes(n, r));
        }
        const Bytes bytes = interleave(planes);
        Bytes out;
        const bool deflated = deflater.encode(bytes.data(), bytes.size(), 4, 3, out);
        SCOPED_TRACE("combination " + std::to_string(combo));
        EXPECT_EQ(deflater.planeCodings(), want);
        Bytes shuffled;
        for (const Bytes& p : planes) shuffled.insert(shuffled.end(), p.begin(), p.end());
        if (want == std::vector<PlaneCoding>(4, PlaneCoding::Stored)) {
            EXPECT_FALSE(deflated);
            EXPECT_TRUE(out == shuffled);
            continue;
        }
        ASSERT_TRUE(deflated);
        EXPECT_TRUE(decompress(out, shuffled.size()) == shuffled);
        // The same bytes encode the same way again.
        Bytes again;
        deflater.encode(bytes.data(), bytes.size(), 4, 3, again);
        EXPECT_TRUE(again == out);
    }
}

TEST(ChunkDeflater, AChunkOfLz77PlanesIsWhatCompress2Writes) {
    Random r;
    for (const int level : {1, 4, 6, 9}) {
        const std::vector<Bytes> planes = {repetitiveBytes(20000, r), repetitiveBytes(20000, r),
                                           Bytes(20000, 0), repetitiveBytes(20000, r)};
        const Bytes bytes = interleave(planes);
        Bytes shuffled;
        for (const Bytes& p : planes) shuffled.insert(shuffled.end(), p.begin(), p.end());
        Bytes expected(compressBound(shuffled.size()));
        uLongf size = expected.size();
        ASSERT_EQ(compress2(expected.data(), &size, shuffled.data(), shuffled.size(), level), Z_OK);
        expected.resize(size);
        ChunkDeflater deflater(level);
        Bytes out;
        ASSERT_TRUE(deflater.encode(bytes.data(), bytes.size(), 4, 3, out));
        EXPECT_EQ(deflater.planeCodings(), std::vector<PlaneCoding>(4, PlaneCoding::Lz));
        EXPECT_TRUE(out == expected) << "level " << level;
    }
}

TEST(ChunkDeflater, SingleBytePlanesAndTinyChunks) {
    Random r;
    ChunkDeflater deflater(1);
    // One plane of marks (elements of one byte): mostly zeros, LZ77; skewed, literals.
    for (const Bytes& marks : {Bytes(32768, 0), skewedBytes(32768, r), repetitiveBytes(1000, r)}) {
        Bytes out;
        ASSERT_TRUE(deflater.encode(marks.data(), marks.size(), 1, 1, out));
        EXPECT_TRUE(decompress(out, marks.size()) == marks);
    }
    // A chunk of one float: nothing shrinks, the bytes are kept (shuffled: one byte a plane).
    const Bytes one = {1, 2, 3, 4};
    Bytes out;
    EXPECT_FALSE(deflater.encode(one.data(), one.size(), 4, 3, out));
    EXPECT_TRUE(out == one);
}
