/// @file detail/bytes.hpp
/// @brief Byte-order helpers shared by the volume readers and writers (NRRD, raw, MetaImage)
///        and the PLY and STL outputs.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>

namespace sharpct::detail {

inline bool hostIsLittleEndian() {
    const std::uint16_t one = 1;
    unsigned char first = 0;
    std::memcpy(&first, &one, 1);
    return first == 1;
}

/// Reverse the bytes of each of `count` samples of `size` bytes, in place. The shift-based
/// forms compile to bswap instructions; memcpy keeps them free of alignment assumptions.
inline void swapBytes(std::byte* p, std::size_t count, std::size_t size) {
    switch (size) {
        case 1: return;
        case 2:
            for (std::size_t i = 0; i < count; ++i, p += 2) {
                std::uint16_t v;
                std::memcpy(&v, p, 2);
                v = static_cast<std::uint16_t>((v >> 8) | (v << 8));
                std::memcpy(p, &v, 2);
            }
            return;
        case 4:
            for (std::size_t i = 0; i < count; ++i, p += 4) {
                std::uint32_t v;
                std::memcpy(&v, p, 4);
                v = (v >> 24) | ((v >> 8) & 0x0000ff00u) | ((v << 8) & 0x00ff0000u) | (v << 24);
                std::memcpy(p, &v, 4);
            }
            return;
        case 8:
            for (std::size_t i = 0; i < count; ++i, p += 8) {
                std::uint64_t v;
                std::memcpy(&v, p, 8);
                v = ((v & 0x00000000000000ffull) << 56) | ((v & 0x000000000000ff00ull) << 40) |
                    ((v & 0x0000000000ff0000ull) << 24) | ((v & 0x00000000ff000000ull) << 8) |
                    ((v & 0x000000ff00000000ull) >> 8) | ((v & 0x0000ff0000000000ull) >> 24) |
                    ((v & 0x00ff000000000000ull) >> 40) | ((v & 0xff00000000000000ull) >> 56);
                std::memcpy(p, &v, 8);
            }
            return;
        default:
            for (std::size_t i = 0; i < count; ++i, p += size) std::reverse(p, p + size);
    }
}

/// Swap `count` samples of `size` bytes in place if the file's byte order is not the host's.
inline void toHostOrder(std::byte* p, std::size_t count, std::size_t size, bool fileBigEndian) {
    if (size > 1 && fileBigEndian == hostIsLittleEndian()) swapBytes(p, count, size);
}

/// Explicit little-endian stores for sharpct's binary outputs (PLY, STL, VTP), so a file is the
/// same on any host and no alignment or padding of a C++ struct can leak into it. Each returns
/// the position after what it stored.
inline unsigned char* putU8(unsigned char* p, std::uint8_t v) {
    *p = v;
    return p + 1;
}
inline unsigned char* putU16(unsigned char* p, std::uint16_t v) {
    p[0] = static_cast<unsigned char>(v);
    p[1] = static_cast<unsigned char>(v >> 8);
    return p + 2;
}
inline unsigned char* putU32(unsigned char* p, std::uint32_t v) {
    p[0] = static_cast<unsigned char>(v);
    p[1] = static_cast<unsigned char>(v >> 8);
    p[2] = static_cast<unsigned char>(v >> 16);
    p[3] = static_cast<unsigned char>(v >> 24);
    return p + 4;
}
inline unsigned char* putF32(unsigned char* p, float v) {
    std::uint32_t bits;
    std::memcpy(&bits, &v, sizeof bits);
    return putU32(p, bits);
}
inline unsigned char* putI32(unsigned char* p, std::int32_t v) {
    return putU32(p, static_cast<std::uint32_t>(v));
}
inline unsigned char* putU64(unsigned char* p, std::uint64_t v) {
    p = putU32(p, static_cast<std::uint32_t>(v));
    return putU32(p, static_cast<std::uint32_t>(v >> 32));
}

}  // namespace sharpct::detail
