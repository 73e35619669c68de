#include "deflate_writer.hpp"

#include "sharpct/detail/assert.hpp"

#include <algorithm>
#include <cstring>

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "DeflateWriter stores its bit buffer as 8 little-endian bytes"
#endif

namespace sharpct::io::detail {

namespace {

constexpr int kMaxCodeBits = 15;           // deflate's literal/length and distance codes
constexpr int kMaxLengthCodeBits = 7;      // its code-length code
constexpr std::size_t kMaxStored = 65535;  // bytes in one stored block (LEN is 16 bits)
constexpr int kEndOfBlock = 256;
// The order in which a dynamic block's header sends the code-length code's lengths.
constexpr std::array<std::uint8_t, 19> kLengthCodeOrder = {16, 17, 18, 0, 8,  7, 9,  6, 10, 5,
                                                           11, 4,  12, 3, 13, 2, 14, 1, 15};

// Codes in symbol order within each length (RFC 1951, 3.2.2), bit-reversed because deflate
// packs bits from the lowest up but sends Huffman codes from their highest bit.
template <std::size_t N>
std::array<std::uint16_t, N> canonicalCodes(const std::array<std::uint8_t, N>& lengths) {
    std::array<int, kMaxCodeBits + 1> count{};
    for (const std::uint8_t l : lengths) ++count[l];
    count[0] = 0;
    std::array<std::uint32_t, kMaxCodeBits + 1> next{};
    std::uint32_t code = 0;
    for (int bits = 1; bits <= kMaxCodeBits; ++bits) {
        code = (code + static_cast<std::uint32_t>(count[bits - 1])) << 1;
        next[bits] = code;
    }
    std::array<std::uint16_t, N> codes{};
    for (std::size_t s = 0; s < N; ++s) {
        const int l = lengths[s];
        if (l == 0) continue;
        std::uint32_t c = next[l]++, reversed = 0;
        for (int b = 0; b < l; ++b, c >>= 1) reversed = (reversed << 1) | (c & 1u);
        codes[s] = static_cast<std::uint16_t>(reversed);
    }
    return codes;
}

int extraBits(int lengthSymbol) {
    return lengthSymbol == 16 ? 2 : lengthSymbol == 17 ? 3 : lengthSymbol == 18 ? 7 : 0;
}

// Code lengths as the header sends them: runs of a nonzero length as the length and then
// repeats of it (16: 3 ... 6 more), runs of zeros as 17 (3 ... 10) and 18 (11 ... 138).
template <typename Symbol>
void runLengths(const std::uint8_t* lengths, int n, std::vector<Symbol>& out) {
    const auto put = [&](int symbol, int extra) {
        out.push_back({static_cast<std::uint8_t>(symbol), static_cast<std::uint8_t>(extra)});
    };
    for (int i = 0; i < n;) {
        const int value = lengths[i];
        int run = 1;
        while (i + run < n && lengths[i + run] == value) ++run;
        i += run;
        if (value == 0) {
            for (; run >= 11; run -= std::min(run, 138)) put(18, std::min(run, 138) - 11);
            if (run >= 3) {
                put(17, run - 3);
                run = 0;
            }
        } else {
            put(value, 0);
            for (--run; run >= 3; run -= std::min(run, 6)) put(16, std::min(run, 6) - 3);
        }
        for (; run > 0; --run) put(value, 0);
    }
}

// Huffman's construction on the sorted leaves with two queues (leaves, and the packages
// made so far, which come out in order of weight): O(m), the depths through parent links.
// Returns the deepest length.
int huffmanLengths(const std::uint32_t* weights, const std::vector<int>& leaves,
                   std::uint8_t* lengths) {
    const int m = static_cast<int>(leaves.size());
    std::vector<std::uint64_t> weight(static_cast<std::size_t>(2 * m - 1));
    std::vector<int> parent(weight.size()), depth(weight.size());
    for (int i = 0; i < m; ++i) weight[i] = weights[leaves[i]];
    int leaf = 0, package = m;
    const auto take = [&](int made) {  // the lighter of the queues' heads; a leaf on a tie
        const bool useLeaf = leaf < m && (package == made || weight[leaf] <= weight[package]);
        return useLeaf ? leaf++ : package++;
    };
    for (int k = m; k < 2 * m - 1; ++k) {
        const int a = take(k), b = take(k);
        weight[k] = weight[a] + weight[b];
        parent[a] = parent[b] = k;
    }
    int deepest = 0;
    for (int k = 2 * m - 3; k >= 0; --k) {
        depth[k] = depth[parent[k]] + 1;
        if (k < m) deepest = std::max(deepest, depth[k]);
    }
    for (int i = 0; i < m; ++i) lengths[leaves[i]] = static_cast<std::uint8_t>(depth[i]);
    return deepest;
}

// Package-merge (Larmore and Hirschberg): list 0 holds the leaves by weight; list l merges
// them with the pairs of list l - 1 (packages; a leaf first on a tie); the first 2m - 2 items
// of the last list contain each leaf as many times as its optimal code, limited to the lists'
// count, is long. Leaves enter a list in order, so the first t items of a list hold its
// first t - p leaves and p packages, which hold the first 2p items of the list before.
void packageMerge(const std::uint32_t* weights, const std::vector<int>& leaves, int maxLength,
                  std::uint8_t* lengths) {
    const std::size_t m = leaves.size(), width = 2 * m;
    std::vector<std::uint64_t> leafWeights(m), prev, list;
    for (std::size_t i = 0; i < m; ++i) leafWeights[i] = weights[leaves[i]];
    std::vector<std::uint8_t> isPackage(static_cast<std::size_t>(maxLength) * width, 0);
    prev = leafWeights;
    for (int l = 1; l < maxLength; ++l) {
        std::uint8_t* types = isPackage.data() + static_cast<std::size_t>(l) * width;
        list.clear();
        std::size_t leaf = 0, pair = 0;
        while (leaf < m || pair + 1 < prev.size()) {
            const bool package = pair + 1 < prev.size() &&
                                 (leaf == m || prev[pair] + prev[pair + 1] < leafWeights[leaf]);
            types[list.size()] = package;
            if (package) {
                list.push_back(prev[pair] + prev[pair + 1]);
                pair += 2;
            } else {
                list.push_back(leafWeights[leaf++]);
            }
        }
        std::swap(prev, list);
    }
    for (const int s : leaves) lengths[s] = 0;
    std::size_t taken = 2 * m - 2;
    for (int l = maxLength - 1; l >= 0; --l) {
        const std::uint8_t* types = isPackage.data() + static_cast<std::size_t>(l) * width;
        const auto packages = static_cast<std::size_t>(std::count(types, types + taken, 1));
        for (std::size_t i = 0; i < taken - packages; ++i) ++lengths[leaves[i]];
        taken = 2 * packages;
    }
}

}  // namespace

// Huffman's code where it is no deeper than the limit (a sort of the symbols and a linear
// pass), package-merge where it is deeper (planes with a tail of rare bytes, as most skewed
// planes of CT gradients). Package-merge gives the optimal limited code, where halving the
// counts and rebuilding (or zlib's moving of overflowing leaves) gives one only close to it;
// for 257 symbols a code takes 3-6 microseconds, 10-16 with package-merge, against some 60
// to code the 96 KiB plane.
void limitedCodeLengths(const std::uint32_t* weights, int n, int maxLength, std::uint8_t* lengths) {
    std::fill(lengths, lengths + n, std::uint8_t(0));
    std::vector<int> leaves;
    for (int s = 0; s < n; ++s)
        if (weights[s] != 0) leaves.push_back(s);
    for (int s = 0; leaves.size() < 2 && s < n; ++s)
        if (weights[s] == 0) leaves.push_back(s);
    if (leaves.size() <= 2) {
        for (const int s : leaves) lengths[s] = 1;
        return;
    }
    std::stable_sort(leaves.begin(), leaves.end(),
                     [&](int a, int b) { return weights[a] < weights[b]; });
    if (huffmanLengths(weights, leaves, lengths) > maxLength)
        packageMerge(weights, leaves, maxLength, lengths);
}

LiteralCode::LiteralCode(const ByteHistogram& histogram) {
    std::array<std::uint32_t, kSymbols> weights{};
    std::copy(histogram.begin(), histogram.end(), weights.begin());
    weights[kEndOfBlock] = 1;
    limitedCodeLengths(weights.data(), kSymbols, kMaxCodeBits, mLengths.data());
    const std::array<std::uint16_t, kSymbols> codes = canonicalCodes(mLengths);
    for (int s = 0; s < kSymbols; ++s) {
        mEntries[s] = codes[s] | std::uint32_t(mLengths[s]) << 16;
        mDataBits += std::uint64_t(weights[s]) * mLengths[s];
    }
    for (const std::uint32_t count : histogram) mBytes += count;

    // The header: the literal lengths, then two distance codes of length 1 (no distance is
    // ever sent, but inflaters expect a complete distance code, as zlib writes one).
    mLengthSymbols.clear();
    runLengths(mLengths.data(), kSymbols, mLengthSymbols);
    const std::uint8_t distanceLengths[2] = {1, 1};
    runLengths(distanceLengths, 2, mLengthSymbols);
    std::array<std::uint32_t, 19> frequencies{};
    for (const LengthSymbol& s : mLengthSymbols) ++frequencies[s.symbol];
    limitedCodeLengths(frequencies.data(), 19, kMaxLengthCodeBits, mLengthCodeLengths.data());
    mLengthCodes = canonicalCodes(mLengthCodeLengths);
    mLengthCodesSent = 19;
    while (mLengthCodesSent > 4 && mLengthCodeLengths[kLengthCodeOrder[mLengthCodesSent - 1]] == 0)
        --mLengthCodesSent;
    mHeaderBits = 3 + 5 + 5 + 4 + 3 * std::uint64_t(mLengthCodesSent);
    for (const LengthSymbol& s : mLengthSymbols)
        mHeaderBits += std::uint64_t(mLengthCodeLengths[s.symbol] + extraBits(s.symbol));
}

DeflateWriter::DeflateWriter(std::vector<std::uint8_t>& out) : mOut(out), mPos(out.size()) {}

std::uint64_t DeflateWriter::storedBits(std::size_t n) const {
    const std::uint64_t blocks = std::max<std::uint64_t>(1, (n + kMaxStored - 1) / kMaxStored);
    // The first block's 3 header bits and padding end at the next byte boundary; the others
    // start at one (3 bits and 5 of padding).
    const std::uint64_t first = 3 + (8 - (bitCount() + 3) % 8) % 8;
    return first + 8 * (blocks - 1) + 32 * blocks + 8 * std::uint64_t(n);
}

std::uint8_t* DeflateWriter::reserve(std::size_t n) {
    if (mOut.size() < mPos + n) mOut.resize(std::max(mPos + n, mOut.size() + mOut.size() / 2));
    return mOut.data() + mPos;
}

void DeflateWriter::flushBytes() {
    std::uint8_t* o = reserve(8);
    for (; mCount >= 8; mCount -= 8, mBuffer >>= 8) *o++ = static_cast<std::uint8_t>(mBuffer);
    mPos = static_cast<std::size_t>(o - mOut.data());
}

void DeflateWriter::bits(std::uint32_t value, int count) {
    mBuffer |= std::uint64_t(value) << mCount;
    mCount += count;
    if (mCount >= 32) flushBytes();
}

void DeflateWriter::header(int type, bool last) {
    bits(static_cast<std::uint32_t>(last) | static_cast<std::uint32_t>(type) << 1, 3);
}

void DeflateWriter::stored(const std::uint8_t* p, std::size_t n, bool last) {
    std::size_t done = 0;
    do {
        const std::size_t size = std::min(kMaxStored, n - done);
        header(0, last && done + size == n);
        mCount = (mCount + 7) & ~7;  // the padding: bits above mCount are zero
        flushBytes();
        std::uint8_t* o = reserve(4 + size);
        const auto len = static_cast<std::uint16_t>(size), nlen = static_cast<std::uint16_t>(~len);
        o[0] = static_cast<std::uint8_t>(len), o[1] = static_cast<std::uint8_t>(len >> 8);
        o[2] = static_cast<std::uint8_t>(nlen), o[3] = static_cast<std::uint8_t>(nlen >> 8);
        if (size != 0) std::memcpy(o + 4, p + done, size);
        mPos += 4 + size;
        done += size;
    } while (done < n);
}

void DeflateWriter::blockHeader(const LiteralCode& code, bool last) {
    reserve(code.mHeaderBits / 8 + 16);
    header(2, last);
    bits(0, 5);  // HLIT: 257 literal/length codes, the bytes and end-of-block
    bits(1, 5);  // HDIST: 2 distance codes
    bits(static_cast<std::uint32_t>(code.mLengthCodesSent - 4), 4);
    for (int i = 0; i < code.mLengthCodesSent; ++i)
        bits(code.mLengthCodeLengths[kLengthCodeOrder[i]], 3);
    for (const LiteralCode::LengthSymbol& s : code.mLengthSymbols) {
        bits(code.mLengthCodes[s.symbol], code.mLengthCodeLengths[s.symbol]);
        if (s.symbol >= 16) bits(s.extra, extraBits(s.symbol));
    }
}

// The hot loop: one table lookup per byte. Three codes of at most 15 bits fit beside the
// fewer than 8 bits left over, so the buffer goes out as one unaligned 8-byte store every
// three bytes with no branch; reserve() leaves room for the store beyond the block's end.
void DeflateWriter::literals(const std::uint8_t* p, std::size_t n, const LiteralCode& code,
                             bool last) {
    SHARPCT_ASSERT(n == code.mBytes);
    blockHeader(code, last);
    flushBytes();
    std::uint8_t* o = reserve(code.mDataBits / 8 + 16);
    const std::uint32_t* table = code.mEntries.data();
    std::uint64_t buffer = mBuffer;
    int count = mCount;
    std::size_t i = 0;
    for (; i + 3 <= n; i += 3) {
        const std::uint32_t a = table[p[i]], b = table[p[i + 1]], c = table[p[i + 2]];
        buffer |= std::uint64_t(a & 0xFFFF) << count;
        count += static_cast<int>(a >> 16);
        buffer |= std::uint64_t(b & 0xFFFF) << count;
        count += static_cast<int>(b >> 16);
        buffer |= std::uint64_t(c & 0xFFFF) << count;
        count += static_cast<int>(c >> 16);
        std::memcpy(o, &buffer, sizeof buffer);
        o += count >> 3;
        buffer >>= count & ~7;
        count &= 7;
    }
    mPos = static_cast<std::size_t>(o - mOut.data());
    mBuffer = buffer;
    mCount = count;
    for (; i < n; ++i) bits(table[p[i]] & 0xFFFF, static_cast<int>(table[p[i]] >> 16));
    bits(table[kEndOfBlock] & 0xFFFF, static_cast<int>(table[kEndOfBlock] >> 16));
}

PendingBits DeflateWriter::takePending() {
    flushBytes();
    const PendingBits pending{static_cast<std::uint32_t>(mBuffer), mCount};
    mBuffer = 0;
    mCount = 0;
    return pending;
}

void DeflateWriter::finish() {
    mCount = (mCount + 7) & ~7;
    flushBytes();
    mOut.resize(mPos);
}

}  // namespace sharpct::io::detail
