/// @file stats.hpp
/// @brief Volume statistics: value range, histogram and the ISO-50 threshold that CT metrology
///        software uses as the default isovalue (halfway between background and material).
///
/// ISO-50 rule, as implemented by computeStats:
/// 1. Histogram the samples over [min, max] (see VolumeStats for the binning).
/// 2. Smooth it with a centred moving average of 2r+1 bins, r = max(1, bins/128), so that
///    noise wiggles are not mistaken for peaks (r = 2 for the default 256 bins).
/// 3. The first peak is the global maximum of the smoothed histogram.
/// 4. The second peak is the highest local maximum P of the smoothed histogram that
///    - lies at least max(2r+1, bins/32) bins away from the first peak,
///    - is separated from the first peak by a clear valley: the lowest smoothed count between
///      the two is at most half of the lower peak, and P stands at least 4 Poisson sigmas
///      (sqrt(height / (2r+1))) above that valley,
///    - holds at least max(0.2% of the samples, 64 samples), counted as the raw counts of the
///      contiguous bins around P whose smoothed count lies between half P's height and P's
///      height, not past the valley.
///    The last two tests keep a handful of stray voxels in a sparse tail (or the noise of a
///    small volume) from being taken for material.
/// 5. iso50 = (low peak + high peak) / 2, peaks taken at their bin centres; bimodal = true.
///    Without a second peak: iso50 = (min + max) / 2, bimodal = false.
///
/// Peaks are modes at bin resolution: on large CT volumes they sit within half a bin of the
/// true mode; on small volumes (a few 10^4 voxels) histogram noise moves them by a few bins.
#pragma once

#include "sharpct/io/reader.hpp"
#include "sharpct/volume.hpp"

#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <utility>
#include <vector>

namespace sharpct {

struct VolumeStats {
    double minValue = 0.0;
    double maxValue = 0.0;
    double meanValue = 0.0;
    std::uint64_t sampleCount = 0;
    /// Counts per bin; bin b covers [binLow + b*binWidth, binLow + (b+1)*binWidth). For float
    /// samples there are exactly `bins` bins over [min, max] (max falls in the last bin). For
    /// integer samples each bin holds a whole number of sample values (binWidth =
    /// ceil((max-min+1)/bins), binLow = min - 0.5) so no bin is starved by the integer grid;
    /// the histogram then has ceil((max-min+1)/binWidth) <= bins bins. A constant volume has
    /// one bin of width 0 for float samples (of width 1 for integer samples).
    std::vector<std::uint64_t> histogram;
    double binLow = 0.0;
    double binWidth = 0.0;
    /// The main peaks at their bin centres: low then high when bimodal, else just the highest.
    std::vector<double> peaks;
    /// The ISO-50 threshold (see the file comment); in sample units.
    double iso50 = 0.0;
    /// Whether a second peak behind a clear valley was found.
    bool bimodal = false;

    /// Centre of bin b in sample units.
    double binCentre(std::size_t b) const {
        return binLow + (static_cast<double>(b) + 0.5) * binWidth;
    }
};

/// Range, mean, histogram and ISO-50 threshold of a scalar volume (components() == 1).
/// `bins` (default 256) must be at least 2. Throws ValueError for an empty volume, a vector
/// volume, bins < 2, or float samples that are NaN or infinite. Cost: two parallel passes over
/// the samples (range, then histogram), in the native sample type.
VolumeStats computeStats(const Volume& volume, int bins = 256);

/// The same statistics read slab by slab (z-slabs of `slabPlanes` planes) through a reader, in
/// two passes over the data, with memory bounded by one slab. Equal to computeStats of the whole
/// volume in every field except meanValue's last bits (summation order). 8- and 16-bit
/// samples take one pass (every value counted). Without `withHistogram`, see computeRange.
VolumeStats computeStats(io::VolumeReader& reader, Index slabPlanes, int bins = 256,
                         bool withHistogram = true);

/// As computeStats(reader, ...), with slabs read on every thread, each through its own reader
/// from `open` (for formats read by offset: raw, uncompressed NRRD). The results are the same:
/// min, max and integer counts do not depend on the order; an error is the lowest slab's.
/// `bytesRead` gets what all the readers read.
VolumeStats computeStatsParallel(const std::function<std::unique_ptr<io::VolumeReader>()>& open,
                                 Index slabPlanes, int bins, bool withHistogram,
                                 std::uint64_t& bytesRead);

/// Smallest, largest and sum of p[0, n) (n > 0), in one vectorised pass (eight independent
/// lanes). NaN or infinity among float samples sets nonFinite.
struct SampleRange {
    double lo = std::numeric_limits<double>::infinity();
    double hi = -std::numeric_limits<double>::infinity();
    double sum = 0.0;
    bool nonFinite = false;
};
template <class T>
SampleRange sampleRange(const T* p, std::size_t n);
/// The same without the sum (sum 0), for finite samples (what the readers hand out).
template <class T>
SampleRange sampleMinMax(const T* p, std::size_t n);

/// Range and sample count only (one pass; 8/16-bit samples get the histogram and the mean
/// anyway, they are free): what a run needs when the isovalue is given. iso50 is the range
/// midpoint and bimodal false unless the histogram was computed; the mean of samples wider than
/// 16 bits is NaN (summing them made up most of the pass's arithmetic).
VolumeStats computeRange(io::VolumeReader& reader, Index slabPlanes);

/// The planes whose value range sets the default minimum gradient (defaultMinGradient): all
/// of a volume of at most kRangeSamplePlanes planes, else kRangeSamplePlanes evenly spaced ones,
/// plane floor((2i + 1) nz / (2 kRangeSamplePlanes)) for i = 0, 1, ... A fixed sample, so the
/// threshold depends on the volume alone, and reading it costs a fixed share of a scan rather
/// than a second pass over it (the isovalue known, a run then reads the volume once).
constexpr Index kRangeSamplePlanes = 32;
std::vector<Index> rangeSamplePlanes(Index nz);

/// What the rangeSamplePlanes tell of a volume: its value range there and, given an isovalue,
/// how far the field is from linear across its isosurface. The profile curvature is the
/// median of |f(p+1) - 2 f(p) + f(p-1)| / |f(p+1) - f(p-1)| / 2 along x and y (every fourth
/// row and column) at the samples p one voxel off each bipolar grid edge of the planes: 0 for a distance field (linear between
/// its creases), about d / sigma^2 for a step blurred by sigma at distance d from it (0.5 to
/// 2 for CT), and noise raises it. Cost: the planes' reading, a pass over each.
struct SampledPlanes {
    double minValue = 0.0, maxValue = 0.0;
    double profileCurvature = 0.0;
    Index profilePoints = 0;  ///< samples the median is over (0: no isovalue, or no crossing)
    /// Noise: 1.4826 median |f(p+1) - 2 f(p) + f(p-1)| / sqrt(6) over every eighth sample of
    /// the rows whose neighbours (p +- 2) lie on p's side of the isovalue (white noise of this sigma gives
    /// it; a linear field 0), and the median |first difference| at the profile samples: their
    /// ratio is how far the noise moves the isosurface, in voxels.
    double noiseSigma = 0.0;
    double isosurfaceStep = 0.0;
    /// With `axisBlur` (each sample plane is read with the plane after it): how wide the edges
    /// are across x, y and across z, in mm, as Gaussian sigmas of the scanner's PSF and the
    /// voxels' partial volume together, sigma_xy for the pixels and sigma_z for the slices
    /// (0 where not measured; blurPoints samples). A blurred planar step between levels L and
    /// H samples u = (f - L) / (H - L) = Phi(d / sigma_n) at signed distance d, so
    /// t = Phi^-1(u) steps by h_a n_a / sigma_n along each axis a: the forward steps of t give
    /// n / sigma_n without derivatives of the blur. sigma_n^2 = (1 - n_z^2) sigma_xy^2 +
    /// n_z^2 sigma_z^2 is then fitted to the medians of sigma_n^2 in five bins of n_z^2 (L and
    /// H: each plane's median below and above the isovalue; samples with u in [0.04, 0.96]).
    double blurSigmaXY = 0.0, blurSigmaZ = 0.0;
    Index blurPoints = 0;
};
SampledPlanes samplePlanes(const std::function<std::unique_ptr<io::VolumeReader>()>& open,
                         bool parallel, std::optional<double> isovalue, std::uint64_t& bytesRead,
                         bool axisBlur = false);
SampledPlanes samplePlanes(const Volume& volume, std::optional<double> isovalue, bool axisBlur = false);

/// Smallest and largest sample of the rangeSamplePlanes of a volume read through readers from
/// `open` (one per thread, several threads when `parallel`; readers reject NaN/Inf), or of an
/// in-memory scalar volume (ValueError for NaN/Inf).
std::pair<double, double> sampledValueRange(
    const std::function<std::unique_ptr<io::VolumeReader>()>& open, bool parallel,
    std::uint64_t& bytesRead);
std::pair<double, double> sampledValueRange(const Volume& volume);

}  // namespace sharpct
