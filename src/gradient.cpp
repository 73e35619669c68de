#include "sharpct/gradient.hpp"

#include "sharpct/band.hpp"
#include "sharpct/detail/assert.hpp"
#include "sharpct/detail/vector_clones.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace sharpct {

GradientField makeGradientField(const Box& box) {
    return {BoxArray<Vec3f>(box), NormalArray(box), BoxArray<std::uint8_t>(box)};
}

template <class T>
GradientField computeGradients(const BoxView<T>& s, const GridGeometry& geom, const Box& outBox,
                               double isovalue, double minMagnitude) {
    GradientField out = makeGradientField(outBox);
    computeGradientsInto(s, geom, outBox, isovalue, minMagnitude, out);
    return out;
}

template <class T>
void computeGradientsInto(const BoxView<T>& s, const GridGeometry& geom, const Box& outBox,
                          double isovalue, double minMagnitude, GradientField& out) {
    classifyInto(s, geom, outBox, isovalue, out.flags);
    computeNormalsInto(s, geom, outBox, minMagnitude, nullptr, 0, out);
}

namespace {

constexpr Index roundUp16(Index n) { return (n + 15) / 16 * 16; }

}  // namespace

// Band ring layout: each plane's rows packed into blocks of at least 16 rows of the widest
// kind (3 components, each padded to 16 floats), a plane's rows never sharing a block with
// another plane's. So a plane needs at most ceil(ny / 16) blocks and the ring at most
// ringPlanes times that, and blocks freed by the plane leaving the ring are the next taken.
std::uint64_t NormalArray::bandRingBytes(Index nx, Index ny, Index ringPlanes) {
    const auto rowMax = static_cast<std::uint64_t>(3 * roundUp16(nx));
    const auto blocksPerPlane = static_cast<std::uint64_t>((ny + 15) / 16);
    return (static_cast<std::uint64_t>(ringPlanes) * blocksPerPlane * 16 * rowMax +
            2 * static_cast<std::uint64_t>(roundUp16(nx))) *
           sizeof(float);
}

NormalArray NormalArray::bandRing(const Box& box, Index ringPlanes) {
    SHARPCT_ASSERT(box.lo.x == 0 && box.lo.y == 0 && ringPlanes > 0);
    NormalArray a;
    BandRingState& r = a.mRing;
    r.banded = true;
    r.nx = box.hi.x;
    r.ny = box.hi.y;
    r.planes = ringPlanes;
    r.blockFloats = static_cast<std::size_t>(16 * 3 * roundUp16(r.nx));
    r.blockCount = static_cast<std::size_t>(ringPlanes * ((r.ny + 15) / 16));
    // Slack of a row either side: row pointers are formed for any x of the row.
    r.storage =
        detail::PageBuffer<float>(bandRingBytes(r.nx, r.ny, ringPlanes) / sizeof(float), 0.0f);
    BandRow empty;
    empty.start = static_cast<std::size_t>(roundUp16(r.nx));
    r.rows.assign(static_cast<std::size_t>(ringPlanes * r.ny), empty);
    r.blocksOfSlot.assign(static_cast<std::size_t>(ringPlanes), {});
    return a;
}

void NormalArray::beginPlane(Index z) {
    BandRingState& r = mRing;
    SHARPCT_ASSERT(r.banded && z >= 0);
    std::vector<std::size_t>& mine = r.blocksOfSlot[static_cast<std::size_t>(z % r.planes)];
    // Plane z - planes leaves: its blocks, last one first, are taken again before fresh ones.
    r.freeBlocks.insert(r.freeBlocks.end(), mine.begin(), mine.end());
    mine.clear();
    r.cursor = r.blockEnd = 0;
}

void NormalArray::placeRow(Index z, Index y, Index lo, Index hi) {
    BandRingState& r = mRing;
    lo = std::max<Index>(lo, 0);
    hi = std::min(hi, r.nx);
    BandRow& row = r.rows[bandRow({0, y, z})];
    if (hi <= lo) {
        row = BandRow{static_cast<std::size_t>(roundUp16(r.nx)), 0, 0};
        return;
    }
    const Index stride = roundUp16(hi - lo);
    const auto need = static_cast<std::size_t>(3 * stride);
    if (r.cursor + need > r.blockEnd) {  // a new block
        std::size_t block;
        if (!r.freeBlocks.empty()) {
            block = r.freeBlocks.back();
            r.freeBlocks.pop_back();
        } else {
            // A hard check: past the bound the storage would overflow.
            if (r.freshBlock >= r.blockCount)
                throw std::logic_error("NormalArray: band ring needs more blocks than its bound");
            block = r.freshBlock++;
        }
        r.blocksOfSlot[static_cast<std::size_t>(z % r.planes)].push_back(block);
        r.cursor = static_cast<std::size_t>(roundUp16(r.nx)) + block * r.blockFloats;
        r.blockEnd = r.cursor + r.blockFloats;
    }
    row = BandRow{r.cursor, lo, stride};
    r.cursor += need;
}

namespace {

/// The five scalar rows a row (y, z) of central differences reads (y and z interior), and
/// the range [i0, i1) of the row's vertices with both x neighbours in the grid.
template <class T>
struct StencilRows {
    const T *c, *ym, *yp, *zm, *zp;
    Index i0, i1;
    StencilRows(const BoxView<T>& s, const GridGeometry& geom, const Box& box, Index y, Index z)
        : c(s.data() + s.offset({box.lo.x, y, z})),
          ym(s.data() + s.offset({box.lo.x, y - 1, z})),
          yp(s.data() + s.offset({box.lo.x, y + 1, z})),
          zm(s.data() + s.offset({box.lo.x, y, z - 1})),
          zp(s.data() + s.offset({box.lo.x, y, z + 1})),
          i0(std::max<Index>(0, 1 - box.lo.x)),
          i1(std::min<Index>(box.hi.x - box.lo.x, geom.dims.x - 1 - box.lo.x)) {}
    /// The same expressions as centralDifference(), so stored and recomputed gradients agree.
    void at(Index i, const double den[3], double& g0, double& g1, double& g2) const {
        g0 = (static_cast<double>(c[i + 1]) - static_cast<double>(c[i - 1])) / den[0];
        g1 = (static_cast<double>(yp[i]) - static_cast<double>(ym[i])) / den[1];
        g2 = (static_cast<double>(zp[i]) - static_cast<double>(zm[i])) / den[2];
    }
};

/// Normals of a run of n vertices of a row (each with both x neighbours in the grid),
/// branch-free so that it vectorises: StencilRows::at's expressions, then the same double
/// operations as the scalar loop (IEEE division and square root, no contraction), so the bits
/// are the same. Vertices below the minimum magnitude get a zero normal and no
/// kGradientDefined.
template <class T>
SHARPCT_VECTOR_CLONES void normalsRun(
    Index n, const T* __restrict c, const T* __restrict ym, const T* __restrict yp,
    const T* __restrict zm, const T* __restrict zp, double den0, double den1, double den2,
    double minMag2, float* __restrict nx, float* __restrict ny, float* __restrict nz,
    std::uint8_t* __restrict flags) {
    for (Index i = 0; i < n; ++i) {
        const double g0 = (static_cast<double>(c[i + 1]) - static_cast<double>(c[i - 1])) / den0;
        const double g1 = (static_cast<double>(yp[i]) - static_cast<double>(ym[i])) / den1;
        const double g2 = (static_cast<double>(zp[i]) - static_cast<double>(zm[i])) / den2;
        const double mag2 = g0 * g0 + g1 * g1 + g2 * g2;
        const int ok = (mag2 > 0.0) & (mag2 >= minMag2);
        // Arithmetic selects (no branches): inv is finite either way, x * 1.0f is exact.
        const double inv = 1.0 / std::sqrt(mag2 + static_cast<double>(1 - ok));
        const float keep = static_cast<float>(ok);
        nx[i] = static_cast<float>(g0 * inv) * keep;
        ny[i] = static_cast<float>(g1 * inv) * keep;
        nz[i] = static_cast<float>(g2 * inv) * keep;
        flags[i] = static_cast<std::uint8_t>(flags[i] | ok);
    }
}

}  // namespace

template <class T>
void computeNormalsInto(const BoxView<T>& s, const GridGeometry& geom, const Box& box,
                        double minMagnitude, const BandSpans* band, int radius,
                        GradientField& out) {
    const Index3 n = geom.dims;
    const double minMag2 = minMagnitude * minMagnitude;
    const double den[3] = {2.0 * geom.spacingMm[0], 2.0 * geom.spacingMm[1],
                           2.0 * geom.spacingMm[2]};
    const bool storeGradient = out.gradient.size() != 0;
    const int level = band ? band->level(radius) : 0;
    const Index w = box.hi.x - box.lo.x;
    for (Index z = box.lo.z; z < box.hi.z; ++z) {
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            float* nx = out.normal.rowPointer(0, {box.lo.x, y, z});
            float* ny = out.normal.rowPointer(1, {box.lo.x, y, z});
            float* nz = out.normal.rowPointer(2, {box.lo.x, y, z});
            Vec3f* gradient =
                storeGradient ? out.gradient.data() + out.gradient.offset({box.lo.x, y, z}) : nullptr;
            std::uint8_t* flags = out.flags.data() + out.flags.offset({box.lo.x, y, z});
            // Ring slots are reused: every stored gradient is written; a normal is read only
            // where kGradientDefined is set, so an undefined one may keep a stale value.
            if (gradient) std::fill_n(gradient, w, Vec3f{});
            if (z <= 0 || z >= n.z - 1 || y <= 0 || y >= n.y - 1) continue;
            const StencilRows<T> r(s, geom, box, y, z);
            // Normals on [b0, b1): the row's interior, within the band's span.
            Index b0 = r.i0, b1 = r.i1;
            if (band) {
                const RowSpan& span = band->span(level, y, z);
                b0 = std::max<Index>(b0, span.lo - box.lo.x);
                b1 = std::min<Index>(b1, span.hi - box.lo.x);
            }
            if (!gradient) {  // the streaming case: the vector kernel
                if (b1 > b0)
                    normalsRun<T>(b1 - b0, r.c + b0, r.ym + b0, r.yp + b0, r.zm + b0, r.zp + b0,
                                  den[0], den[1], den[2], minMag2, nx + b0, ny + b0, nz + b0,
                                  flags + b0);
                continue;
            }
            for (Index i = r.i0; i < r.i1; ++i) {
                // Stored gradients (the in-memory path) cover every vertex; normals the band.
                double g0, g1, g2;
                r.at(i, den, g0, g1, g2);
                gradient[i] = {static_cast<float>(g0), static_cast<float>(g1), static_cast<float>(g2)};
                if (i < b0 || i >= b1) continue;
                const double mag2 = g0 * g0 + g1 * g1 + g2 * g2;
                if (mag2 > 0.0 && mag2 >= minMag2) {
                    const double inv = 1.0 / std::sqrt(mag2);
                    nx[i] = static_cast<float>(g0 * inv);
                    ny[i] = static_cast<float>(g1 * inv);
                    nz[i] = static_cast<float>(g2 * inv);
                    flags[i] |= kGradientDefined;
                }
            }
        }
    }
}

template <class T>
void centralDifferencesInto(const BoxView<T>& s, const GridGeometry& geom, const Box& box,
                            BoxArray<Vec3f>& out) {
    const Index3 n = geom.dims;
    const double den[3] = {2.0 * geom.spacingMm[0], 2.0 * geom.spacingMm[1],
                           2.0 * geom.spacingMm[2]};
    const Index w = box.hi.x - box.lo.x;
    for (Index z = box.lo.z; z < box.hi.z; ++z) {
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            Vec3f* g = out.data() + out.offset({box.lo.x, y, z});
            std::fill_n(g, w, Vec3f{});
            if (z <= 0 || z >= n.z - 1 || y <= 0 || y >= n.y - 1) continue;
            const StencilRows<T> r(s, geom, box, y, z);
            for (Index i = r.i0; i < r.i1; ++i) {
                double g0, g1, g2;
                r.at(i, den, g0, g1, g2);
                g[i] = {static_cast<float>(g0), static_cast<float>(g1), static_cast<float>(g2)};
            }
        }
    }
}

#define SHARPCT_INSTANTIATE(T)                                                              \
    template GradientField computeGradients<T>(const BoxView<T>&, const GridGeometry&,      \
                                               const Box&, double, double);                 \
    template void computeGradientsInto<T>(const BoxView<T>&, const GridGeometry&, const Box&, \
                                          double, double, GradientField&);                  \
    template void computeNormalsInto<T>(const BoxView<T>&, const GridGeometry&, const Box&,   \
                                        double, const BandSpans*, int,                        \
                                        GradientField&);                                     \
    template void centralDifferencesInto<T>(const BoxView<T>&, const GridGeometry&, const Box&, \
                                            BoxArray<Vec3f>&);
SHARPCT_FOR_EACH_SCALAR_TYPE(SHARPCT_INSTANTIATE)
#undef SHARPCT_INSTANTIATE

GradientField computeGradients(const Volume& volume, const Box& outBox, double isovalue,
                               double minMagnitude) {
    if (volume.components() != 1) throw ValueError("gradients need a scalar volume");
    return visitScalarType(volume.scalarType(), [&](auto tag) {
        using T = decltype(tag);
        const BoxView<T> view(volume.data<T>(), volume.geometry().vertexBox());
        return computeGradients(view, volume.geometry(), outBox, isovalue, minMagnitude);
    });
}

double defaultMinGradient(double minValue, double maxValue, const GridGeometry& geom) {
    const double maxSpacing =
        std::max({geom.spacingMm[0], geom.spacingMm[1], geom.spacingMm[2]});
    return 1e-3 * (maxValue - minValue) / maxSpacing;
}

}  // namespace sharpct
