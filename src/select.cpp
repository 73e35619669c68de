#include "sharpct/select.hpp"

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>

static_assert(sharpct::kNearIsosurface == 2, "bit 1 read in markBitsInto");

namespace sharpct {

bool isActiveCube(const GradientField& g, const Index3& cube) {
    int below = 0;
    for (Index dz = 0; dz < 2; ++dz)
        for (Index dy = 0; dy < 2; ++dy)
            for (Index dx = 0; dx < 2; ++dx)
                below += (g.flags({cube.x + dx, cube.y + dy, cube.z + dz}) & kBelowIsovalue) ? 1 : 0;
    return below != 0 && below != 8;
}

MarkBits::MarkBits(const GridGeometry& geom, Index ringPlanes) {
    const Box rows{{0, 0, 0}, {words(geom.dims.x), geom.dims.y, geom.dims.z}};
    const Box flags{{0, 0, 0}, {1, geom.dims.y, geom.dims.z}};
    if (ringPlanes > 0) {
        blocked = BoxArray<std::uint64_t>(rows, ringPlanes, 0);
        candidate = BoxArray<std::uint64_t>(rows, ringPlanes, 0);
        below = BoxArray<std::uint64_t>(rows, ringPlanes, 0);
        anyCandidate = BoxArray<std::uint8_t>(flags, ringPlanes, 0);
    } else {
        blocked = BoxArray<std::uint64_t>(rows, 0);
        candidate = BoxArray<std::uint64_t>(rows, 0);
        below = BoxArray<std::uint64_t>(rows, 0);
        anyCandidate = BoxArray<std::uint8_t>(flags, 0);
    }
}

namespace {

/// Bits of 64 bytes: bit i of `rel` set iff marks[i] != 0, of `near` iff also flags[i] has
/// kNearIsosurface, of `below` iff flags[i] has kBelowIsovalue.
inline void packWord(const std::uint8_t* marks, const std::uint8_t* flags, std::uint64_t& rel,
                     std::uint64_t& near, std::uint64_t& below) {
    rel = near = below = 0;
#if defined(__SSE2__)
    const __m128i zero = _mm_setzero_si128(), nearBit = _mm_set1_epi8(kNearIsosurface);
    const __m128i belowBit = _mm_set1_epi8(kBelowIsovalue);
    for (int k = 0; k < 4; ++k) {
        const __m128i m = _mm_loadu_si128(reinterpret_cast<const __m128i*>(marks + 16 * k));
        const __m128i f = _mm_loadu_si128(reinterpret_cast<const __m128i*>(flags + 16 * k));
        const __m128i isRel = _mm_xor_si128(_mm_cmpeq_epi8(m, zero), _mm_set1_epi8(-1));
        const __m128i isNear = _mm_cmpeq_epi8(_mm_and_si128(f, nearBit), nearBit);
        const __m128i isBelow = _mm_cmpeq_epi8(_mm_and_si128(f, belowBit), belowBit);
        rel |= static_cast<std::uint64_t>(_mm_movemask_epi8(isRel)) << (16 * k);
        near |= static_cast<std::uint64_t>(_mm_movemask_epi8(_mm_and_si128(isRel, isNear)))
                << (16 * k);
        below |= static_cast<std::uint64_t>(_mm_movemask_epi8(isBelow)) << (16 * k);
    }
#else
    for (int i = 0; i < 64; ++i) {
        rel |= static_cast<std::uint64_t>(marks[i] != 0) << i;
        near |= static_cast<std::uint64_t>(marks[i] != 0 && (flags[i] & kNearIsosurface)) << i;
        below |= static_cast<std::uint64_t>((flags[i] & kBelowIsovalue) != 0) << i;
    }
#endif
}

/// Bit i set iff f[i] has kNearIsosurface, for 64 bytes.
inline std::uint64_t nearWord(const std::uint8_t* f) {
    std::uint64_t near = 0;
#if defined(__SSE2__)
    const __m128i nearBit = _mm_set1_epi8(kNearIsosurface);
    for (int k = 0; k < 4; ++k) {
        const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(f + 16 * k));
        const __m128i isNear = _mm_cmpeq_epi8(_mm_and_si128(v, nearBit), nearBit);
        near |= static_cast<std::uint64_t>(_mm_movemask_epi8(isNear)) << (16 * k);
    }
#else
    for (int i = 0; i < 64; ++i) near |= static_cast<std::uint64_t>((f[i] & kNearIsosurface) != 0) << i;
#endif
    return near;
}

/// The kNearIsosurface bits of row (y, z) in MarkBits layout (zeros outside the grid).
void nearWords(const BoxArray<std::uint8_t>& flags, Index y, Index z, Index3 dims, std::uint64_t* out) {
    const Index words = MarkBits::words(dims.x);
    std::fill_n(out, words, 0);
    if (y < 0 || y >= dims.y || z < 0 || z >= dims.z) return;
    const std::uint8_t* f = flags.data() + flags.offset({0, y, z});
    std::uint8_t tail[64];
    for (Index x0 = 0; x0 < dims.x; x0 += 64) {
        const Index n = std::min<Index>(64, dims.x - x0);
        const std::uint8_t* p = f + x0;
        if (n < 64) {  // the row's tail, through a zero-padded copy
            std::fill_n(tail, 64, 0);
            std::copy_n(f + x0, n, tail);
            p = tail;
        }
        out[1 + x0 / 64] = nearWord(p);
    }
}

/// blocked |= ~(near dilated by one grid step) over row (y, z): G' stays within a step of the
/// bipolar edges' endpoints.
void blockOffSurface(const BoxArray<std::uint8_t>& flags, Index y, Index z, Index3 dims,
                     std::uint64_t* blocked, std::vector<std::uint64_t>& scratch) {
    const Index words = MarkBits::words(dims.x);
    scratch.assign(static_cast<std::size_t>(5 * words), 0);
    std::uint64_t* rows[5];
    const Index dy[5] = {0, -1, 1, 0, 0}, dz[5] = {0, 0, 0, -1, 1};
    for (int k = 0; k < 5; ++k) {
        rows[k] = scratch.data() + k * words;
        nearWords(flags, y + dy[k], z + dz[k], dims, rows[k]);
    }
    for (Index w = 0; w < words; ++w) {
        const std::uint64_t self = rows[0][w];
        const std::uint64_t left = w > 0 ? rows[0][w - 1] >> 63 : 0;      // x - 1 of bit 0
        const std::uint64_t right = w + 1 < words ? rows[0][w + 1] << 63 : 0;  // x + 1 of bit 63
        const std::uint64_t band = self | (self << 1) | left | (self >> 1) | right | rows[1][w] |
                                   rows[2][w] | rows[3][w] | rows[4][w];
        blocked[w] |= ~band;
    }
}

}  // namespace

void markBitsInto(const BoxArray<std::uint8_t>& flags, const BoxArray<std::uint8_t>& marks,
                  const Box& box, MarkBits& bits, bool componentNearSurface) {
    std::vector<std::uint64_t> scratch;
    const Index3 dims{box.hi.x, flags.box().hi.y, flags.box().hi.z};
    const Index nx = box.hi.x;
    const Index words = MarkBits::words(nx);
    SHARPCT_ASSERT(box.lo.x == 0 && bits.blocked.box().hi.x == words);
    // kPad is a whole word, so vertex x lands in word 1 + x / 64, bit x % 64.
    static_assert(MarkBits::kPad == 64, "one pad word");
    std::uint8_t m[64], f[64];
    for (Index z = box.lo.z; z < box.hi.z; ++z)
        for (Index y = box.lo.y; y < box.hi.y; ++y) {
            const std::uint8_t* mr = marks.data() + marks.offset({0, y, z});
            const std::uint8_t* fr = flags.data() + flags.offset({0, y, z});
            std::uint64_t* rel = bits.blocked.data() + bits.blocked.offset({0, y, z});
            std::uint64_t* cand = bits.candidate.data() + bits.candidate.offset({0, y, z});
            std::uint64_t* below = bits.below.data() + bits.below.offset({0, y, z});
            std::fill_n(rel, words, 0);
            std::fill_n(cand, words, 0);
            std::fill_n(below, words, 0);
            std::uint64_t any = 0;
            for (Index x0 = 0; x0 < nx; x0 += 64) {
                const Index n = std::min<Index>(64, nx - x0);
                const std::uint8_t *mp = mr + x0, *fp = fr + x0;
                if (n < 64) {  // the row's tail: through a zero-padded copy
                    std::fill_n(m, 64, 0);
                    std::fill_n(f, 64, 0);
                    std::copy_n(mr + x0, n, m);
                    std::copy_n(fr + x0, n, f);
                    mp = m;
                    fp = f;
                }
                const std::size_t w = static_cast<std::size_t>(1 + x0 / 64);
                packWord(mp, fp, rel[w], cand[w], below[w]);
                any |= cand[w];
            }
            bits.anyCandidate({0, y, z}) = any != 0;
            if (componentNearSurface) blockOffSurface(flags, y, z, dims, rel, scratch);
        }
}

GradientSelector::GradientSelector(const MarkBits& bits, const GridGeometry& geom,
                                   const SelectParams& params)
    : mBits(bits), mGeom(geom), mParams(params), mSide(2 * params.regionRadius + 2) {
    SHARPCT_ASSERT(params.regionRadius >= 1 && mSide <= 63);
    const std::size_t rows = static_cast<std::size_t>(mSide * mSide);
    mUnreliable.assign(rows, 0);
    mCandidate.assign(rows, 0);
    mComponent.assign(rows, 0);
    mFound.assign(rows, 0);
    mLoaded.assign(rows, 0);
    mQueued.assign(rows, 0);
    mRowPointers.assign(rows, RowPointers{});
    mRegionRows.assign(rows, RegionRow{});
    mColumns.assign(static_cast<std::size_t>(MarkBits::words(geom.dims.x)), 0);
    mColumnStamp.assign(mColumns.size(), 0);
}

std::uint64_t GradientSelector::window(const std::uint64_t* row) const {
    const Index w = mBit0 >> 6;
    const unsigned s = static_cast<unsigned>(mBit0 & 63);
    const std::uint64_t lo = row[w] >> s;
    const std::uint64_t hi = s ? row[w + 1] << (64 - s) : 0;
    return (lo | hi) & mInGridX;
}

const GradientSelector::RowPointers& GradientSelector::rowPointers(int i) {
    const RegionRow& row = mRegionRows[static_cast<std::size_t>(i)];
    RowPointers& p = mRowPointers[static_cast<std::size_t>(row.slot)];
    if (p.y == row.y && p.z == row.z) return p;
    p.y = row.y;
    p.z = row.z;
    p.inGrid = row.y >= 0 && row.y < mGeom.dims.y && row.z >= 0 && row.z < mGeom.dims.z;
    if (p.inGrid) {
        p.blocked = rowOf(mBits.blocked, row.y, row.z);
        p.candidate = rowOf(mBits.candidate, row.y, row.z);
        p.anyCandidate = mBits.anyCandidate({0, row.y, row.z}) != 0;
    }
    return p;
}

void GradientSelector::beginCube(const Index3& cube) {
    const Index r = mParams.regionRadius;
    mOrigin = {cube.x - r, cube.y - r, cube.z - r};
    mBit0 = MarkBits::kPad + mOrigin.x;
    const Index lo = std::max<Index>(0, -mOrigin.x);
    const Index hi = std::min<Index>(mSide, mGeom.dims.x - mOrigin.x);
    mInGridX = ((hi >= 64 ? ~0ull : (1ull << hi) - 1)) & ~((1ull << lo) - 1);
    // Cubes along a row share their region's rows: which grid row each region row is, and its
    // slot, are set once per row of cubes (without divisions: the slots wrap by subtraction).
    if (mOrigin.y != mPointerY || mOrigin.z != mPointerZ || mPointerEpoch == 0) {
        if (++mPointerEpoch == 0) {  // wrapped: clear once every 2^32 rows of cubes
            std::fill(mColumnStamp.begin(), mColumnStamp.end(), 0);
            mPointerEpoch = 1;
        }
        mPointerY = mOrigin.y;
        mPointerZ = mOrigin.z;
        const Index side = mSide;
        auto slotOf = [side](Index v) { return static_cast<int>(((v % side) + side) % side); };
        const int sy0 = slotOf(mOrigin.y), sz0 = slotOf(mOrigin.z);
        for (int pz = 0, sz = sz0; pz < mSide; ++pz, sz = sz + 1 == mSide ? 0 : sz + 1)
            for (int py = 0, sy = sy0; py < mSide; ++py, sy = sy + 1 == mSide ? 0 : sy + 1) {
                RegionRow& row = mRegionRows[static_cast<std::size_t>(py + mSide * pz)];
                row.y = mOrigin.y + py;
                row.z = mOrigin.z + pz;
                row.slot = sy + mSide * sz;
            }
    }
}

void GradientSelector::nextStamp() {
    if (++mStamp == 0) {  // wrapped: clear the stamps once every 2^32 cubes
        std::fill(mLoaded.begin(), mLoaded.end(), 0);
        std::fill(mQueued.begin(), mQueued.end(), 0);
        mStamp = 1;
    }
}

bool GradientSelector::reliableNeighbourhood() {
    const int r = mParams.regionRadius, side = mSide;
    nextStamp();
    // Rows (py, pz) around the cube: its own four rows hold its vertices (bits r, r+1) and
    // their x neighbours (bits r-1, r+2); the eight rows beside them hold the y and z
    // neighbours (bits r, r+1). The cube's vertices are in G' whatever their marks; G' grows
    // no further iff none of the neighbours is an unreliable grid vertex.
    const std::uint64_t cubeBits = 3ull << r, xNeighbours = 9ull << (r - 1);
    auto take = [&](int py, int pz, std::uint64_t neighbours, std::uint64_t reach) {
        const int i = py + side * pz;
        const std::size_t k = static_cast<std::size_t>(i);
        const RowPointers& p = rowPointers(i);
        mLoaded[k] = mStamp;
        if (!p.inGrid) {  // outside the grid: not in the graph
            mFound[k] = 0;
            return true;
        }
        if (mInGridX & ~window(p.blocked) & neighbours) return false;
        mFound[k] = p.anyCandidate ? window(p.candidate) & reach : 0;
        return true;
    };
    for (int pz = r; pz <= r + 1; ++pz)
        for (int py = r; py <= r + 1; ++py)
            if (!take(py, pz, xNeighbours, cubeBits | xNeighbours)) return false;
    for (int d = 0; d <= 1; ++d) {
        if (!take(r - 1, r + d, cubeBits, cubeBits) || !take(r + 2, r + d, cubeBits, cubeBits) ||
            !take(r + d, r - 1, cubeBits, cubeBits) || !take(r + d, r + 2, cubeBits, cubeBits))
            return false;
    }
    mRowBox[0] = mRowBox[2] = r - 1;
    mRowBox[1] = mRowBox[3] = r + 2;
    return true;
}

bool GradientSelector::regionHasCandidate() {
    auto rowHasCandidate = [&](int i) {
        const RowPointers& p = rowPointers(i);
        return p.inGrid && p.anyCandidate && window(p.candidate) != 0;
    };
    // The cube's own four rows first: an active cube's vertices are near the isosurface, so
    // in reliable regions the answer is found there; the whole region only otherwise.
    const int r = mParams.regionRadius, side = mSide;
    for (int pz = r; pz <= r + 1; ++pz)
        for (int py = r; py <= r + 1; ++py)
            if (rowHasCandidate(py + side * pz)) return true;
    // The whole region: the or of its rows, kept for the row of cubes (most cubes of a noisy
    // row of cubes ask, over the same words).
    const Index w = mBit0 >> 6;  // the two words window() reads
    refreshColumn(w);
    refreshColumn(w + 1);
    return window(mColumns.data()) != 0;
}

void GradientSelector::refreshColumn(Index w) {
    const std::size_t k = static_cast<std::size_t>(w);
    if (mColumnStamp[k] == mPointerEpoch) return;
    std::uint64_t any = 0;
    for (int i = 0; i < mSide * mSide; ++i) {
        const RowPointers& p = rowPointers(i);
        if (p.inGrid && p.anyCandidate) any |= p.candidate[w];
    }
    mColumnStamp[k] = mPointerEpoch;
    mColumns[k] = any;
}

void GradientSelector::load(int i) {
    const std::size_t k = static_cast<std::size_t>(i);
    mLoaded[k] = mStamp;
    mComponent[k] = 0;
    const RowPointers& p = rowPointers(i);
    if (!p.inGrid) {
        mUnreliable[k] = mCandidate[k] = 0;  // outside the grid: not in the graph
    } else {
        mUnreliable[k] = mInGridX & ~window(p.blocked);
        mCandidate[k] = p.anyCandidate ? window(p.candidate) : 0;
    }
    mRows.push_back(i);
    const int py = i % mSide, pz = i / mSide;
    mRowBox[0] = std::min(mRowBox[0], py);
    mRowBox[1] = std::max(mRowBox[1], py);
    mRowBox[2] = std::min(mRowBox[2], pz);
    mRowBox[3] = std::max(mRowBox[3], pz);
}

namespace {

// A region plane (pz fixed) as one 128-bit word: bit py * side + px. Fits for side <= 11
// (regionRadius <= 4, the paper's 9x9x9 region).
__extension__ using PlaneBits = unsigned __int128;
constexpr int kMaxPlaneSide = 11;

/// The in-plane grid neighbours of g's vertices (x +- 1 inside their row, y +- 1), within
/// `inPlane` (the side x side bits).
inline PlaneBits planeNeighbours(PlaneBits g, int side, PlaneBits firstColumn, PlaneBits lastColumn,
                                 PlaneBits inPlane) {
    return (((g << 1) & ~firstColumn) | ((g >> 1) & ~lastColumn) | (g << side) | (g >> side)) &
           inPlane;
}

}  // namespace

bool GradientSelector::growComponentInPlanes() {
    const int side = mSide, r = mParams.regionRadius;
    if (side > kMaxPlaneSide) return false;
    nextStamp();
    // The whole region, a plane at a time: its unreliable vertices U and candidates C.
    PlaneBits u[kMaxPlaneSide] = {}, c[kMaxPlaneSide] = {}, g[kMaxPlaneSide] = {};
    PlaneBits firstColumn = 0, lastColumn = 0;
    for (int py = 0; py < side; ++py) {
        firstColumn |= PlaneBits(1) << (py * side);
        lastColumn |= PlaneBits(1) << (py * side + side - 1);
    }
    const PlaneBits inPlane = (PlaneBits(1) << (side * side)) - 1;
    for (int pz = 0; pz < side; ++pz)
        for (int py = 0; py < side; ++py) {
            const RowPointers& p = rowPointers(py + side * pz);
            if (!p.inGrid) continue;  // outside the grid: not in the graph
            u[pz] |= PlaneBits(mInGridX & ~window(p.blocked)) << (py * side);
            if (p.anyCandidate) c[pz] |= PlaneBits(window(p.candidate)) << (py * side);
        }
    // Seeds: the cube's 8 vertices, bits r and r+1 of rows (r|r+1, r|r+1), whatever their marks.
    const PlaneBits seed = (PlaneBits(3) << (r + r * side)) | (PlaneBits(3) << (r + (r + 1) * side));
    g[r] = g[r + 1] = seed;
    // G' grows through U: each plane to its own fixed point (in-plane steps are a few word
    // operations), sweeping up and down the planes until none changes.
    for (bool changed = true; changed;) {
        changed = false;
        for (int pass = 0; pass < 2; ++pass)
            for (int k = 0; k < side; ++k) {
                const int pz = pass == 0 ? k : side - 1 - k;
                PlaneBits from = (pz > 0 ? g[pz - 1] : 0) | (pz + 1 < side ? g[pz + 1] : 0);
                PlaneBits next = g[pz] | (from & u[pz]);
                for (PlaneBits last = 0; next != last;) {
                    last = next;
                    next |= planeNeighbours(next, side, firstColumn, lastColumn, inPlane) & u[pz];
                }
                if (next != g[pz]) {
                    g[pz] = next;
                    changed = true;
                }
            }
    }
    // Candidates: reliable near vertices in G' or one grid step from it.
    const std::uint64_t rowMask = (std::uint64_t(1) << side) - 1;
    for (int pz = 0; pz < side; ++pz) {
        const PlaneBits reach = g[pz] | planeNeighbours(g[pz], side, firstColumn, lastColumn, inPlane) |
                                (pz > 0 ? g[pz - 1] : 0) | (pz + 1 < side ? g[pz + 1] : 0);
        const PlaneBits found = reach & c[pz];
        for (int py = 0; py < side; ++py) {
            const std::size_t k = static_cast<std::size_t>(py + side * pz);
            mLoaded[k] = mStamp;
            mFound[k] = static_cast<std::uint64_t>(found >> (py * side)) & rowMask;
        }
    }
    mRowBox[0] = mRowBox[2] = 0;
    mRowBox[1] = mRowBox[3] = side - 1;
    return true;
}

void GradientSelector::growComponent() {
    if (growComponentInPlanes()) return;
    nextStamp();
    const int side = mSide, r = mParams.regionRadius;
    mRows.clear();
    mQueue.clear();
    mRowBox[0] = mRowBox[2] = side;
    mRowBox[1] = mRowBox[3] = -1;
    // Seeds: the cube's 8 vertices, bits r and r+1 of rows (r|r+1, r|r+1), whatever their marks.
    for (int dz = 0; dz < 2; ++dz)
        for (int dy = 0; dy < 2; ++dy) {
            const int i = (r + dy) + side * (r + dz);
            load(i);
            mComponent[static_cast<std::size_t>(i)] = 3ull << r;
            mQueued[static_cast<std::size_t>(i)] = mStamp;
            mQueue.push_back(i);
        }
    // G' grows through unreliable vertices only: fill a row along x, then hand its bits to the
    // rows beside it (y +- 1, z +- 1), which go back on the list when they gain any.
    for (std::size_t head = 0; head < mQueue.size(); ++head) {
        const int i = mQueue[head];
        const std::size_t k = static_cast<std::size_t>(i);
        mQueued[k] = 0;
        std::uint64_t g = mComponent[k];
        const std::uint64_t u = mUnreliable[k];
        for (;;) {
            const std::uint64_t grow = ((g << 1) | (g >> 1)) & u & ~g;
            if (!grow) break;
            g |= grow;
        }
        mComponent[k] = g;
        const int py = i % side, pz = i / side;
        const int next[4] = {py > 0 ? i - 1 : -1, py + 1 < side ? i + 1 : -1,
                             pz > 0 ? i - side : -1, pz + 1 < side ? i + side : -1};
        for (const int j : next) {
            if (j < 0) continue;
            const std::size_t kj = static_cast<std::size_t>(j);
            if (mLoaded[kj] != mStamp) load(j);
            const std::uint64_t grow = g & mUnreliable[kj] & ~mComponent[kj];
            if (!grow) continue;
            mComponent[kj] |= grow;
            if (mQueued[kj] != mStamp) {
                mQueued[kj] = mStamp;
                mQueue.push_back(j);
            }
        }
    }
    // Candidates: reliable near vertices one grid step from G' (its boundary) or in it (the
    // cube's own vertices). Every row next to a row of G' was loaded above.
    const std::size_t s = static_cast<std::size_t>(side);
    for (const int i : mRows) {
        const std::size_t k = static_cast<std::size_t>(i);
        const std::uint64_t g = mComponent[k];
        std::uint64_t reach = g | (g << 1) | (g >> 1);
        const int py = i % side, pz = i / side;
        if (py > 0 && mLoaded[k - 1] == mStamp) reach |= mComponent[k - 1];
        if (py + 1 < side && mLoaded[k + 1] == mStamp) reach |= mComponent[k + 1];
        if (pz > 0 && mLoaded[k - s] == mStamp) reach |= mComponent[k - s];
        if (pz + 1 < side && mLoaded[k + s] == mStamp) reach |= mComponent[k + s];
        mFound[k] = reach & mCandidate[k];
    }
}

}  // namespace sharpct
