// Single-thread speed and ratio of gradients.h5's chunk codec against zlib on real gradients
// (bench/README.md, "gradients.h5 chunked and compressed"):
//   build/bench/chunk_codec_bench GRADIENTS.h5 [PLANES=32] [REPEATS=5]
// Takes PLANES planes from the middle of the file's /gradient, cuts them into chunks of
// 32 Ki vertices (384 KiB, the writer's chunk size) and encodes every chunk, REPEATS times,
// with each codec; prints the median MB/s (input bytes) and the ratio, and how many byte
// planes the codec stored, coded as literals or passed to LZ77. Every output is checked with
// zlib's uncompress.
#include "sharpct/io/gradients_h5.hpp"

#include "../src/io/chunk_codec.hpp"

#include <zlib.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <string>
#include <vector>

namespace {

using Bytes = std::vector<std::uint8_t>;
using sharpct::io::detail::ChunkDeflater;
using sharpct::io::detail::PlaneCoding;

constexpr std::size_t kChunkVertices = 32768;

void shuffle(const Bytes& in, Bytes& out) {
    out.resize(in.size());
    const std::size_t count = in.size() / 4;
    for (std::size_t b = 0; b < 4; ++b)
        for (std::size_t i = 0; i < count; ++i) out[b * count + i] = in[4 * i + b];
}

// The codec before the block writer: the same per-plane choice (stored when the entropy is
// 7.8 bits or more), every plane through one zlib stream with deflateParams.
class ZlibPerPlane {
public:
    ZlibPerPlane() { deflateInit(&mStream, 1); }
    ~ZlibPerPlane() { deflateEnd(&mStream); }
    ZlibPerPlane(const ZlibPerPlane&) = delete;
    ZlibPerPlane& operator=(const ZlibPerPlane&) = delete;

    void encode(const Bytes& planes, Bytes& out) {
        const std::size_t n = planes.size(), planeBytes = n / 4;
        out.resize(compressBound(static_cast<uLong>(n)) + 256);
        deflateReset(&mStream);
        mStream.next_out = out.data();
        mStream.avail_out = static_cast<uInt>(out.size());
        for (std::size_t b = 0; b < 4; ++b) {
            const std::uint8_t* p = planes.data() + b * planeBytes;
            const int coding = choose(p, planeBytes);
            deflateParams(&mStream, coding == 0 ? 0 : 1,
                          coding == 1 ? Z_HUFFMAN_ONLY : Z_DEFAULT_STRATEGY);
            mStream.next_in = const_cast<Bytef*>(p);
            mStream.avail_in = static_cast<uInt>(planeBytes);
            deflate(&mStream, b == 3 ? Z_FINISH : Z_NO_FLUSH);
        }
        out.resize(out.size() - mStream.avail_out);
    }

private:
    // 0 stored, 1 Huffman only, 2 LZ77.
    static int choose(const std::uint8_t* p, std::size_t n) {
        std::array<std::uint32_t, 256> histogram{};
        std::size_t repeats = 0;
        for (std::size_t i = 0; i < n; ++i) ++histogram[p[i]];
        for (std::size_t i = 3; i < n; ++i) repeats += (p[i] == p[i - 1]) | (p[i] == p[i - 3]);
        double entropy = 0.0, collision = 0.0;
        for (const std::uint32_t c : histogram) {
            if (c == 0) continue;
            const double q = static_cast<double>(c) / static_cast<double>(n);
            entropy -= q * std::log2(q);
            collision += q * q;
        }
        if (entropy >= 7.8) return 0;
        const double rate = static_cast<double>(repeats) / static_cast<double>(n);
        return entropy < 1.5 || rate > 2.0 * collision + 0.05 ? 2 : 1;
    }
    z_stream mStream{};
};

struct Result {
    double mbPerS;
    double ratio;
};

Result timeCodec(const std::vector<Bytes>& chunks, int repeats,
                 const std::function<void(std::size_t, Bytes&)>& encode,
                 const std::function<Bytes(const Bytes&)>& expected) {
    std::size_t in = 0, out = 0;
    std::vector<double> seconds;
    std::vector<Bytes> outputs(chunks.size());
    for (int r = 0; r < repeats; ++r) {
        const auto t0 = std::chrono::steady_clock::now();
        for (std::size_t c = 0; c < chunks.size(); ++c) encode(c, outputs[c]);
        seconds.push_back(
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    for (std::size_t c = 0; c < chunks.size(); ++c) {
        const Bytes want = expected(chunks[c]);
        Bytes got(want.size());
        uLongf size = got.size();
        if (uncompress(got.data(), &size, outputs[c].data(), outputs[c].size()) != Z_OK ||
            got != want) {
            std::fprintf(stderr, "chunk %zu does not decode\n", c);
            std::exit(1);
        }
        in += chunks[c].size();
        out += outputs[c].size();
    }
    std::sort(seconds.begin(), seconds.end());
    return {static_cast<double>(in) / seconds[seconds.size() / 2] / 1e6,
            static_cast<double>(in) / static_cast<double>(out)};
}

}  // namespace

int main(int argc, char** argv) {
    if (argc < 2) {
        std::fprintf(stderr, "usage: %s GRADIENTS.h5 [PLANES=32] [REPEATS=5]\n", argv[0]);
        return 2;
    }
    const long planes = argc > 2 ? std::atol(argv[2]) : 32;
    const int repeats = argc > 3 ? std::atoi(argv[3]) : 5;
    sharpct::io::GradientH5Reader reader(argv[1]);
    const sharpct::Index3 d = reader.geometry().dims;
    const sharpct::Index z0 = std::max<sharpct::Index>(0, d.z / 2 - planes / 2),
                         z1 = std::min<sharpct::Index>(d.z, z0 + planes);
    const auto vertices = static_cast<std::size_t>((z1 - z0) * d.y * d.x);
    std::vector<float> gradient(3 * vertices);
    std::vector<std::uint8_t> reliable(vertices);
    reader.readPlanes(z0, z1, gradient.data(), reliable.data());

    std::vector<Bytes> chunks;
    const auto* bytes = reinterpret_cast<const std::uint8_t*>(gradient.data());
    const std::size_t chunkBytes = 12 * kChunkVertices;
    for (std::size_t at = 0; at + chunkBytes <= 12 * vertices; at += chunkBytes)
        chunks.emplace_back(bytes + at, bytes + at + chunkBytes);
    std::printf("%s: planes %ld ... %ld, %zu chunks of %zu KiB\n", argv[1], long(z0), long(z1),
                chunks.size(), chunkBytes / 1024);

    const auto asShuffled = [](const Bytes& c) {
        Bytes s;
        shuffle(c, s);
        return s;
    };
    Bytes s;  // the zlib codecs' shuffled chunk, reused as ChunkDeflater reuses its own
    const Result plain = timeCodec(
        chunks, repeats,
        [&](std::size_t c, Bytes& out) {
            shuffle(chunks[c], s);
            out.resize(compressBound(static_cast<uLong>(s.size())));
            uLongf size = out.size();
            compress2(out.data(), &size, s.data(), s.size(), 1);
            out.resize(size);
        },
        asShuffled);
    ZlibPerPlane perPlane;
    const Result zlibPlanes = timeCodec(
        chunks, repeats,
        [&](std::size_t c, Bytes& out) {
            shuffle(chunks[c], s);
            perPlane.encode(s, out);
        },
        asShuffled);
    ChunkDeflater deflater(1);
    std::array<std::size_t, 3> codings{};
    const Result writer = timeCodec(
        chunks, repeats,
        [&](std::size_t c, Bytes& out) {
            if (!deflater.encode(chunks[c].data(), chunks[c].size(), 4, 3, out)) {
                std::fprintf(stderr, "chunk %zu did not shrink\n", c);
                std::exit(1);
            }
            for (const PlaneCoding p : deflater.planeCodings()) ++codings[static_cast<int>(p)];
        },
        asShuffled);
    // The byte planes the codec coded as literals, each on its own: zlib's Huffman-only
    // strategy against the block writer (both with the census, header and Adler-32).
    std::vector<Bytes> literalPlanes;
    for (const Bytes& chunk : chunks) {
        Bytes out;
        deflater.encode(chunk.data(), chunk.size(), 4, 3, out);
        shuffle(chunk, s);
        const std::size_t planeBytes = s.size() / 4;
        for (std::size_t b = 0; b < 4; ++b)
            if (deflater.planeCodings()[b] == PlaneCoding::Literals)
                literalPlanes.emplace_back(s.begin() + b * planeBytes,
                                           s.begin() + (b + 1) * planeBytes);
    }
    const auto same = [](const Bytes& p) { return p; };
    z_stream huffman{};
    deflateInit2(&huffman, 1, Z_DEFLATED, 15, 8, Z_HUFFMAN_ONLY);
    Result zlibLiterals{0, 0}, writerLiterals{0, 0};
    if (!literalPlanes.empty()) {
        zlibLiterals = timeCodec(
            literalPlanes, repeats,
            [&](std::size_t c, Bytes& out) {
                out.resize(compressBound(static_cast<uLong>(literalPlanes[c].size())));
                deflateReset(&huffman);
                huffman.next_in = literalPlanes[c].data();
                huffman.avail_in = static_cast<uInt>(literalPlanes[c].size());
                huffman.next_out = out.data();
                huffman.avail_out = static_cast<uInt>(out.size());
                deflate(&huffman, Z_FINISH);
                out.resize(out.size() - huffman.avail_out);
            },
            same);
        writerLiterals = timeCodec(
            literalPlanes, repeats,
            [&](std::size_t c, Bytes& out) {
                deflater.encode(literalPlanes[c].data(), literalPlanes[c].size(), 1, 3, out);
            },
            same);
    }
    deflateEnd(&huffman);

    const auto row = [](const char* what, const Result& r) {
        std::printf("%-54s ratio %6.3f  %7.1f MB/s\n", what, r.ratio, r.mbPerS);
    };
    row("chunks: zlib compress2 level 1 (shuffled)", plain);
    row("chunks: per plane, all zlib (deflateParams)", zlibPlanes);
    row("chunks: per plane, block writer + zlib LZ77", writer);
    const double total = static_cast<double>(codings[0] + codings[1] + codings[2]);
    std::printf("byte planes: %.1f %% stored, %.1f %% literals, %.1f %% LZ77\n",
                100.0 * static_cast<double>(codings[0]) / total,
                100.0 * static_cast<double>(codings[1]) / total,
                100.0 * static_cast<double>(codings[2]) / total);
    if (!literalPlanes.empty()) {
        std::printf("the %zu planes coded as literals, alone:\n", literalPlanes.size());
        row("  zlib, Huffman only (Z_HUFFMAN_ONLY)", zlibLiterals);
        row("  block writer (census, code, literals, Adler-32)", writerLiterals);
    }
}
