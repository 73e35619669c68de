/// @file support/reader_patterns.hpp
/// @brief Checks of a VolumeReader against a known analytic volume, read in the engine's access
///        patterns (whole grid, overlapping z-slabs in increasing z, random sub-boxes).
#pragma once

#include "sharpct/io/reader.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <random>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace sharpct_test {

using sharpct::Box;
using sharpct::Index;
using sharpct::Index3;

// A distinct, exactly representable value per voxel, so a misplaced box, axis, plane or slice shows.
template <class T>
T sampleValue(const Index3& p) {
    if constexpr (std::is_same_v<T, std::uint8_t>)
        return T((p.x + 3 * p.y + 7 * p.z) % 251);
    else if constexpr (std::is_same_v<T, std::int8_t>)
        return T((p.x + 3 * p.y + 7 * p.z) % 251 - 125);
    else if constexpr (std::is_same_v<T, std::uint16_t>)
        return T((p.x + 37 * p.y + 1009 * p.z) % 65521);
    else if constexpr (std::is_same_v<T, std::int16_t>)
        return T((p.x + 37 * p.y + 1009 * p.z) % 65521 - 32000);
    else if constexpr (std::is_same_v<T, std::uint32_t>)
        return T(p.x + 1000 * p.y + 1000000 * p.z + 7);
    else if constexpr (std::is_same_v<T, std::int32_t>)
        return T(-(p.x + 1000 * p.y + 1000000 * p.z) - 7);
    else if constexpr (std::is_same_v<T, float>)
        return 0.5f * float(p.x) - 0.25f * float(p.y) + 1.5f * float(p.z) + 0.125f;
    else
        return double(p.x) + 1e-3 * double(p.y) + 1e3 * double(p.z) + 1.0 / 3.0;
}

template <class T>
std::vector<T> field(const Box& b) {
    std::vector<T> v;
    v.reserve(static_cast<std::size_t>(b.count()));
    sharpct::forEach(b, [&](const Index3& p) { v.push_back(sampleValue<T>(p)); });
    return v;
}

/// Every sample type, for typed suites.
using AllSampleTypes = ::testing::Types<std::uint8_t, std::int8_t, std::uint16_t, std::int16_t,
                                        std::uint32_t, std::int32_t, float, double>;

/// Writes field<T> over the writer's grid `dims` in slabs of uneven thickness (cycling
/// through `slabs`), then closes the writer.
template <class T, class Writer>
void writeFieldInSlabs(Writer& w, const Index3& dims, const std::vector<Index>& slabs = {1, 5, 13, 2}) {
    for (Index z0 = 0, i = 0; z0 < dims.z; ++i) {
        const Index z1 =
            std::min<Index>(dims.z, z0 + slabs[static_cast<std::size_t>(i) % slabs.size()]);
        const std::vector<T> v = field<T>(Box{{0, 0, z0}, {dims.x, dims.y, z1}});
        w.writeSlab(z0, z1, v.data());
        z0 = z1;
    }
    w.close();
}

std::string boxText(const Box& b) {
    return "[(" + std::to_string(b.lo.x) + "," + std::to_string(b.lo.y) + "," +
           std::to_string(b.lo.z) + "), (" + std::to_string(b.hi.x) + "," + std::to_string(b.hi.y) +
           "," + std::to_string(b.hi.z) + "))";
}

template <class T>
void expectBox(sharpct::io::VolumeReader& r, const Box& b) {
    std::vector<T> got(static_cast<std::size_t>(b.count()));
    r.readBox(b, got.data());
    const std::vector<T> want = field<T>(b);
    EXPECT_EQ(0, std::memcmp(got.data(), want.data(), want.size() * sizeof(T)))
        << "box " << boxText(b);
}

// The access patterns of the engine: (a) the whole grid, (b) z-slabs of 7 planes overlapping
// the previous by 4, in increasing z, (c) arbitrary sub-boxes.
template <class T>
void expectAllPatterns(sharpct::io::VolumeReader& r, unsigned seed) {
    const Index3 d = r.info().geometry.dims;
    expectBox<T>(r, r.info().geometry.vertexBox());
    for (Index z0 = 0;; z0 += 3) {
        const Index z1 = std::min<Index>(z0 + 7, d.z);
        expectBox<T>(r, Box{{0, 0, z0}, {d.x, d.y, z1}});
        if (z1 == d.z) break;
    }
    std::mt19937 rng(seed);
    const auto pick = [&](Index n) {
        std::uniform_int_distribution<Index> lo(0, n - 1);
        const Index a = lo(rng);
        std::uniform_int_distribution<Index> hi(a + 1, n);
        return std::pair<Index, Index>(a, hi(rng));
    };
    for (int i = 0; i < 25; ++i) {
        const auto [x0, x1] = pick(d.x);
        const auto [y0, y1] = pick(d.y);
        const auto [z0, z1] = pick(d.z);
        expectBox<T>(r, Box{{x0, y0, z0}, {x1, y1, z1}});
    }
    expectBox<T>(r, Box{{d.x - 1, d.y - 1, d.z - 1}, d});  // the last voxel alone
}

}  // namespace sharpct_test
