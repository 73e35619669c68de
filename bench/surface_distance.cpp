// The true surface near points, for bench/compare_flying_edges.py: for each point its signed
// distance to the analytic isosurface (mm, a synthetic field's value or a phantom part's exact
// CSG distance) and the outward unit normal there (the field's gradient, towards higher values
// for synth fields — the side below the isovalue is inside — and out of the part for phantoms).
//   surface_distance synth NAME X,Y,Z POINTS OUT
//   surface_distance phantom PART X,Y,Z AX,AY,AZ ANGLE POINTS OUT   (spacing 0.1 mm, as `sharpct phantom`)
// POINTS: float64 x, y, z per point (world mm); OUT: float64 distance, nx, ny, nz per point.
#include "sharpct/phantom.hpp"
#include "sharpct/synth.hpp"

#include "../src/phantom_csg.hpp"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <fstream>
#include <functional>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

using namespace sharpct;

namespace {

std::vector<double> numbers(const std::string& s) {
    std::vector<double> v;
    std::istringstream in(s);
    for (std::string x; std::getline(in, x, ',');) v.push_back(std::stod(x));
    return v;
}

std::vector<double> readDoubles(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::vector<char> bytes((std::istreambuf_iterator<char>(in)), {});
    std::vector<double> v(bytes.size() / sizeof(double));
    std::memcpy(v.data(), bytes.data(), v.size() * sizeof(double));
    return v;
}

}  // namespace

int main(int argc, char** argv) {
    const std::vector<std::string> a(argv + 1, argv + argc);
    std::function<double(const Vec3d&)> field;
    std::string pointsPath, outPath;
    std::unique_ptr<SynthFunction> synth;
    detail::PartModel model;
    detail::Placement place;
    if (a.size() == 5 && a[0] == "synth") {
        SynthSpec spec = defaultSynthSpec(a[1]);
        const auto d = numbers(a[2]);
        spec.dims = {static_cast<Index>(d[0]), static_cast<Index>(d[1]), static_cast<Index>(d[2])};
        synth = std::make_unique<SynthFunction>(spec);
        field = [&](const Vec3d& p) { return synth->fieldMm(p); };
        pointsPath = a[3];
        outPath = a[4];
    } else if (a.size() == 7 && a[0] == "phantom") {
        PhantomSpec spec;
        spec.part = a[1];
        const auto d = numbers(a[2]), ax = numbers(a[3]);
        spec.dims = {static_cast<Index>(d[0]), static_cast<Index>(d[1]), static_cast<Index>(d[2])};
        spec.rotationAxis = {ax[0], ax[1], ax[2]};
        spec.rotationDeg = std::stod(a[4]);
        model = detail::partModel(spec.part);
        place = detail::placePart(spec, model);
        field = [&](const Vec3d& p) {
            const detail::V3 local = place.R.transpose() * (detail::V3(p[0], p[1], p[2]) - place.t) / place.scale;
            return model.solid.value(local) * place.scale;
        };
        pointsPath = a[5];
        outPath = a[6];
    } else {
        std::cerr << "usage: surface_distance synth NAME X,Y,Z POINTS OUT | phantom PART X,Y,Z AXIS ANGLE POINTS OUT\n";
        return 2;
    }
    const std::vector<double> p = readDoubles(pointsPath);
    std::vector<double> out;
    out.reserve(p.size() / 3 * 4);
    const double h = 1e-5;  // mm, central differences of the field for the normal
    for (std::size_t i = 0; i + 2 < p.size(); i += 3) {
        const Vec3d x{p[i], p[i + 1], p[i + 2]};
        Vec3d g;
        for (int d = 0; d < 3; ++d) {
            Vec3d lo = x, hi = x;
            lo[d] -= h;
            hi[d] += h;
            g[d] = (field(hi) - field(lo)) / (2 * h);
        }
        const double l = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
        out.push_back(field(x));
        for (int d = 0; d < 3; ++d) out.push_back(l > 0 ? g[d] / l : 0.0);
    }
    std::ofstream o(outPath, std::ios::binary);
    o.write(reinterpret_cast<const char*>(out.data()), static_cast<std::streamsize>(out.size() * sizeof(double)));
    return o ? 0 : 1;
}
