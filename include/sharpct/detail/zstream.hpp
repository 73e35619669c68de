/// @file detail/zstream.hpp
/// @brief Streaming zlib inflate/deflate over iostreams, shared by the NRRD (gzip) and MetaImage
///        (zlib) readers and writers: data are (de)compressed chunk by chunk into the caller's
///        buffers, never as a whole volume.
#pragma once

#include "sharpct/error.hpp"

#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <istream>
#include <new>
#include <ostream>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

namespace sharpct::detail {

/// The two wrappers zlib knows: gzip (NRRD's "gzip" encoding; header, CRC-32 and length
/// trailer) and zlib (MetaImage's CompressedData; Adler-32 trailer).
enum class ZFormat { Gzip, Zlib };

inline const char* zFormatName(ZFormat f) { return f == ZFormat::Gzip ? "gzip" : "zlib"; }

/// Deflate expands at most 1032:1 (zlib's documented bound); a stream of `storedBytes` (its
/// framing aside, allowed for by 64 KiB) cannot hold more. Throws FormatError naming `source`
/// when `wantedBytes` exceed that: a header's sizes are checked before anything is allocated
/// or inflated.
inline void checkInflatedSize(const std::string& source, std::uint64_t storedBytes,
                              std::uint64_t wantedBytes) {
    const long double most = 1032.0L * static_cast<long double>(storedBytes) + 65536.0L;
    if (static_cast<long double>(wantedBytes) > most)
        throw FormatError(source + ": header says " + std::to_string(wantedBytes) +
                          " bytes of data, but a compressed stream of " +
                          std::to_string(storedBytes) + " bytes holds at most " +
                          std::to_string(static_cast<std::uint64_t>(most)));
}

/// Inflates a gzip stream (several concatenated members count as one stream, as in `cat a.gz
/// b.gz`) or a zlib stream from `in`, straight into the caller's buffers. A short read means
/// the stream ended (ended(): its checksum verified) or the input ran out first (truncated());
/// callers word those messages, since only they know what was being read. Corrupt data throw
/// FormatError naming `file`. Bytes after the end of the stream are ignored, as teem does.
class Inflater {
public:
    /// `expected`: the decompressed bytes the caller expects, for messages only.
    Inflater(std::string file, std::istream& in, ZFormat format, std::uint64_t expected)
        : mFile(std::move(file)), mIn(in), mFormat(format), mExpected(expected),
          mInBuf(kChunkBytes) {
        std::memset(&mZs, 0, sizeof mZs);
        // 16 + MAX_WBITS: expect a gzip wrapper; MAX_WBITS alone: a zlib wrapper.
        const int bits = format == ZFormat::Gzip ? 16 + MAX_WBITS : MAX_WBITS;
        if (inflateInit2(&mZs, bits) != Z_OK) throw std::bad_alloc();
    }
    ~Inflater() { inflateEnd(&mZs); }
    Inflater(const Inflater&) = delete;
    Inflater& operator=(const Inflater&) = delete;

    /// Fill dst with n bytes; returns fewer only where ended() or truncated().
    std::uint64_t read(std::byte* dst, std::uint64_t n) {
        std::uint64_t produced = 0;
        while (produced < n && !mEnded && !mTruncated) {
            if (mZs.avail_in == 0 && !refill()) {
                mTruncated = true;
                break;
            }
            const std::uint64_t chunk = std::min<std::uint64_t>(n - produced, kMaxChunk);
            mZs.next_out = reinterpret_cast<Bytef*>(dst + produced);
            mZs.avail_out = static_cast<uInt>(chunk);
            const int ret = inflate(&mZs, Z_NO_FLUSH);
            produced += chunk - mZs.avail_out;
            if (ret == Z_STREAM_END) {
                // A member ended, its checksum and length verified. For gzip another member
                // may follow; anything else after the stream is ignored.
                if (mFormat == ZFormat::Zlib || (mZs.avail_in == 0 && !refill()) ||
                    mZs.next_in[0] != 0x1f) {
                    mEnded = true;
                } else if (inflateReset(&mZs) != Z_OK) {
                    corrupt(produced);
                }
            } else if (ret == Z_BUF_ERROR) {
                if (mZs.avail_in != 0) corrupt(produced);  // no progress with input and output
            } else if (ret != Z_OK) {
                if (ret == Z_MEM_ERROR) throw std::bad_alloc();
                corrupt(produced);
            }
        }
        mTotalOut += produced;
        return produced;
    }

    bool ended() const { return mEnded; }
    bool truncated() const { return mTruncated; }
    /// Decompressed bytes delivered so far.
    std::uint64_t totalOut() const { return mTotalOut; }
    /// Compressed bytes read from the input so far (in chunks, so a little ahead of inflate).
    std::uint64_t bytesIn() const { return mBytesIn; }

private:
    static constexpr std::size_t kChunkBytes = std::size_t{1} << 18;
    static constexpr std::uint64_t kMaxChunk = std::uint64_t{1} << 30;  // zlib counts in uInt

    bool refill() {
        if (mInputEof) return false;
        mIn.read(reinterpret_cast<char*>(mInBuf.data()),
                 static_cast<std::streamsize>(mInBuf.size()));
        const auto got = static_cast<std::size_t>(mIn.gcount());
        if (mIn.bad())
            throw IoError(mFile + ": read failed: " + std::generic_category().message(errno));
        if (got == 0) {
            mInputEof = true;
            return false;
        }
        mBytesIn += got;
        mZs.next_in = mInBuf.data();
        mZs.avail_in = static_cast<uInt>(got);
        return true;
    }

    [[noreturn]] void corrupt(std::uint64_t produced) const {
        throw FormatError(mFile + ": corrupt " + zFormatName(mFormat) +
                          " data: " + (mZs.msg ? mZs.msg : "invalid stream") + " (after " +
                          std::to_string(mTotalOut + produced) + " bytes of " +
                          std::to_string(mExpected) + " bytes decompressed)");
    }

    std::string mFile;
    std::istream& mIn;
    ZFormat mFormat;
    std::uint64_t mExpected;
    std::vector<Bytef> mInBuf;
    z_stream mZs;
    std::uint64_t mTotalOut = 0;
    std::uint64_t mBytesIn = 0;
    bool mEnded = false;
    bool mTruncated = false;
    bool mInputEof = false;
};

/// Deflates into `out` as data arrive (one call per slab is fine: nothing is flushed until
/// finish(), so slab boundaries cost no compression). Throws IoError naming `file`.
class Deflater {
public:
    /// `level`: zlib level 0 (store) ... 9 (small); 6 is zlib's default.
    Deflater(std::string file, std::ostream& out, ZFormat format, int level)
        : mFile(std::move(file)), mOut(out), mFormat(format), mOutBuf(kChunkBytes) {
        std::memset(&mZs, 0, sizeof mZs);
        const int bits = format == ZFormat::Gzip ? 16 + MAX_WBITS : MAX_WBITS;
        if (deflateInit2(&mZs, level, Z_DEFLATED, bits, 8, Z_DEFAULT_STRATEGY) != Z_OK)
            throw std::bad_alloc();
    }
    ~Deflater() { deflateEnd(&mZs); }
    Deflater(const Deflater&) = delete;
    Deflater& operator=(const Deflater&) = delete;

    void write(const std::byte* p, std::size_t n) {
        while (n > 0) {
            const std::size_t chunk = static_cast<std::size_t>(
                std::min<std::uint64_t>(n, std::uint64_t{1} << 30));
            // zlib's next_in is not const in older headers; deflate never writes through it.
            mZs.next_in = reinterpret_cast<Bytef*>(const_cast<std::byte*>(p));
            mZs.avail_in = static_cast<uInt>(chunk);
            deflateLoop(Z_NO_FLUSH);
            p += chunk;
            n -= chunk;
        }
    }

    /// Write the end of the stream (checksum trailer). Call once, after the last write().
    void finish() {
        mZs.next_in = nullptr;
        mZs.avail_in = 0;
        deflateLoop(Z_FINISH);
    }

private:
    static constexpr std::size_t kChunkBytes = std::size_t{1} << 18;

    void deflateLoop(int flush) {
        for (;;) {
            mZs.next_out = mOutBuf.data();
            mZs.avail_out = static_cast<uInt>(mOutBuf.size());
            const int ret = deflate(&mZs, flush);
            if (ret == Z_STREAM_ERROR)
                throw IoError(mFile + ": " + zFormatName(mFormat) + " compression failed");
            const std::size_t have = mOutBuf.size() - mZs.avail_out;
            mOut.write(reinterpret_cast<const char*>(mOutBuf.data()),
                       static_cast<std::streamsize>(have));
            if (!mOut)
                throw IoError(mFile + ": write failed: " + std::generic_category().message(errno));
            if (flush == Z_FINISH ? ret == Z_STREAM_END : mZs.avail_out != 0) break;
        }
    }

    std::string mFile;
    std::ostream& mOut;
    ZFormat mFormat;
    std::vector<Bytef> mOutBuf;
    z_stream mZs;
};

}  // namespace sharpct::detail
