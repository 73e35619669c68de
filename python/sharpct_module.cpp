// The Python module `sharpct` (pybind11): find_features over a numpy array read in place,
// read_volume for every format the tool reads. Keyword options are the tool's options
// (`alpha1=5` is `--alpha1 5`), parsed by the same code (src/cli/options.cpp), so names,
// defaults, checks and messages are the tool's.
#include "sharpct/io/reader.hpp"
#include "sharpct/sharpct.hpp"

#include "../src/cli/options.hpp"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <future>
#include <string>
#include <vector>

namespace py = pybind11;
using namespace sharpct;

namespace {

/// A row of the structured arrays find_features returns; the dtype names its fields.
struct Row {
    double position[3];   // world mm, (x, y, z)
    double grid[3];       // grid units of the grid worked on, (x, y, z)
    float direction[3];   // unit edge direction, 0 for corners
    std::int64_t cube[3]; // the active cube's minimum vertex (i, j, k) = (x, y, z)
    std::uint8_t type;    // 1 smooth, 2 edge, 3 corner
    std::uint8_t gradients;
};

py::dtype rowDtype() {
    py::list names, formats, offsets;
    auto field = [&](const char* name, const char* format, std::size_t offset) {
        names.append(name);
        formats.append(format);
        offsets.append(offset);
    };
    field("position", "(3,)<f8", offsetof(Row, position));
    field("grid", "(3,)<f8", offsetof(Row, grid));
    field("type", "u1", offsetof(Row, type));
    field("direction", "(3,)<f4", offsetof(Row, direction));
    field("cube", "(3,)<i8", offsetof(Row, cube));
    field("gradients", "u1", offsetof(Row, gradients));
    py::dict d;
    d["names"] = names;
    d["formats"] = formats;
    d["offsets"] = offsets;
    d["itemsize"] = sizeof(Row);
    return py::dtype::from_args(d);
}

py::array toArray(const std::vector<IsoVertex>& vertices) {
    py::array out(rowDtype(), std::vector<py::ssize_t>{static_cast<py::ssize_t>(vertices.size())});
    auto* rows = static_cast<Row*>(out.mutable_data());
    for (std::size_t i = 0; i < vertices.size(); ++i) {
        const IsoVertex& v = vertices[i];
        Row r{};
        for (int d = 0; d < 3; ++d) {
            r.position[d] = v.positionMm[d];
            r.grid[d] = v.positionGrid[d];
            r.direction[d] = v.direction[d];
            r.cube[d] = v.cube[d];
        }
        r.type = static_cast<std::uint8_t>(v.type);
        r.gradients = v.selectedCount;
        rows[i] = r;
    }
    return out;
}

/// An int as it is, any other number as the shortest repr that reads back as the same double.
std::string number(const py::object& value) {
    if (py::isinstance(value, py::module_::import("numbers").attr("Integral"))) return py::str(py::int_(value));
    return py::str(py::repr(py::float_(value)));
}

/// Keyword arguments as the tool's options: `name=value` is `--name value` (underscores as
/// dashes; True/False as true/false; a sequence as a,b,c). None leaves the option out.
std::vector<std::string> toArgs(const py::kwargs& kwargs) {
    std::vector<std::string> args;
    for (const auto& [key, value] : kwargs) {
        if (value.is_none()) continue;
        std::string name = py::str(key);
        for (char& c : name)
            if (c == '_') c = '-';
        std::string text;
        if (py::isinstance<py::bool_>(value)) {
            text = value.cast<bool>() ? "true" : "false";
        } else if (py::isinstance<py::str>(value)) {
            text = value.cast<std::string>();
        } else if (py::isinstance<py::sequence>(value)) {
            for (const auto& item : value.cast<py::sequence>())
                text += (text.empty() ? "" : ",") + number(py::reinterpret_borrow<py::object>(item));
        } else {
            text = number(py::reinterpret_borrow<py::object>(value));
        }
        args.push_back("--" + name);
        args.push_back(text);
    }
    return args;
}

cli::po::variables_map parseOptions(const std::vector<std::string>& args,
                                    const cli::po::options_description& description) {
    try {
        return cli::parse(args, description, {});
    } catch (const cli::po::unknown_option& e) {
        std::string name = e.get_option_name();
        if (name.rfind("--", 0) == 0) name = name.substr(2);
        for (char& c : name)
            if (c == '-') c = '_';
        throw py::type_error("sharpct: unknown option '" + name + "'");
    } catch (const cli::po::error& e) {
        throw sharpct::ValueError(e.what());
    }
}

Vec3d toVec3(const py::object& o, const char* what) {
    const auto v = o.cast<std::vector<double>>();
    if (v.size() != 3) throw sharpct::ValueError(std::string(what) + " must have 3 values (x, y, z)");
    return {v[0], v[1], v[2]};
}

ScalarType scalarTypeOfArray(const py::array& a) {
    const py::dtype dt = a.dtype();
    if (dt.byteorder() == '>' || (dt.byteorder() == '!' ))
        throw sharpct::ValueError("array: big-endian samples; convert with array.astype(array.dtype.newbyteorder('='))");
    const char kind = dt.kind();
    const auto size = dt.itemsize();
    if (kind == 'u' && size == 1) return ScalarType::UInt8;
    if (kind == 'i' && size == 1) return ScalarType::Int8;
    if (kind == 'u' && size == 2) return ScalarType::UInt16;
    if (kind == 'i' && size == 2) return ScalarType::Int16;
    if (kind == 'u' && size == 4) return ScalarType::UInt32;
    if (kind == 'i' && size == 4) return ScalarType::Int32;
    if (kind == 'f' && size == 4) return ScalarType::Float32;
    if (kind == 'f' && size == 8) return ScalarType::Float64;
    throw sharpct::ValueError("array: samples of dtype " + std::string(py::str(py::handle(dt))) +
                              " (expected uint8, int8, uint16, int16, uint32, int32, float32 or float64)");
}

/// A view of a 3-D array with axes (z, y, x), read in place.
VolumeView viewOfArray(const py::array& a, const Vec3d& spacing, const Vec3d& origin) {
    if (a.ndim() != 3)
        throw sharpct::ValueError("array: expected 3 axes (z, y, x), got " + std::to_string(a.ndim()));
    VolumeView v;
    v.data = a.data();
    v.type = scalarTypeOfArray(a);
    v.dims = {a.shape(2), a.shape(1), a.shape(0)};
    v.stridesBytes = {a.strides(2), a.strides(1), a.strides(0)};
    v.spacingMm = spacing;
    v.originMm = origin;
    v.name = "array";
    return v;
}

/// The Options of find_features' keywords: the tool's algorithm options, plus the method
/// (`method="paper"`: Parameters::paper()'s defaults), a config file, threads, a memory limit.
Options optionsOf(const py::object& isovalue, const py::kwargs& kwargs) {
    std::string method = "ct";
    py::kwargs rest;
    for (const auto& [key, value] : kwargs) {
        if (std::string(py::str(key)) == "method") method = value.cast<std::string>();
        else rest[key] = value;
    }
    if (method != "ct" && method != "paper")
        throw sharpct::ValueError("method must be 'ct' or 'paper', got '" + method + "'");
    const Parameters defaults = method == "paper" ? Parameters::paper() : Parameters();
    cli::po::options_description d = cli::algorithmOptions(defaults);
    d.add_options()("config", cli::po::value<std::string>(), "INI file of options")
        ("threads", cli::po::value<int>()->default_value(0), "worker threads (0: all)")
        ("memory-limit", cli::po::value<std::string>(), "memory limit (256M, 2G, bytes)");
    const cli::po::variables_map vm = parseOptions(toArgs(rest), d);
    Options o;
    o.method = defaults;
    cli::readAlgorithmOptions(vm, o.method);
    o.method.threads = vm["threads"].as<int>();
    if (vm["smooth"].as<std::string>() != "auto") o.smoothSigmaVoxels = o.method.smoothSigmaVoxels;
    if (vm.count("min-gradient")) o.minGradient = vm["min-gradient"].as<double>();
    if (vm.count("memory-limit"))
        o.memoryLimitBytes = cli::parseByteSize(vm["memory-limit"].as<std::string>(), "--memory-limit");
    if (!isovalue.is_none()) o.isovalue = isovalue.cast<double>();
    return o;
}

py::dict countsOf(const Features& f) {
    py::dict c;
    c["active_cubes"] = f.counts.activeCubes;
    c["vertices_smooth"] = f.counts.smooth;
    c["vertices_edge"] = f.counts.edge;
    c["vertices_corner"] = f.counts.corner;
    c["fallback_no_gradient"] = f.counts.fallbackNoGradient;
    c["fallback_far"] = f.counts.fallbackFar;
    c["near_isosurface_vertices"] = f.nearIsosurface.vertices;
    c["near_isosurface_gradients_defined"] = f.nearIsosurface.gradientsDefined;
    c["near_isosurface_findreliable"] = f.nearIsosurface.findReliable;
    c["near_isosurface_reliable"] = f.nearIsosurface.reliable;
    c["features"] = f.features.size();
    return c;
}

/// Stops a run when asked to (from Python's side) and keeps the share done.
struct FlagInterrupter final : Interrupter {
    std::atomic<bool> stop{false};
    bool wasInterrupted(double) override { return stop.load(); }
};

/// findFeatures on a thread of its own, without the GIL (the array stays referenced by the
/// caller's frame), while this thread looks for signals every 50 ms: Ctrl-C (or any signal
/// handler that raises) stops the run at its next chunk and raises here.
Features runInterruptibly(const VolumeView& view, const Options& options) {
    FlagInterrupter interrupter;
    bool interrupted = false;
    Features f;
    {
        py::gil_scoped_release release;
        auto run = std::async(std::launch::async, [&] { return findFeatures(view, options, &interrupter); });
        while (run.wait_for(std::chrono::milliseconds(50)) != std::future_status::ready) {
            if (interrupted) continue;
            py::gil_scoped_acquire gil;
            if (PyErr_CheckSignals() != 0) interrupted = interrupter.stop = true;
        }
        try {
            f = run.get();
        } catch (const sharpct::Cancelled&) {
            if (!interrupted) throw;
        }
    }
    if (interrupted) throw py::error_already_set();  // the signal handler's exception
    return f;
}

py::object findFeaturesPy(const py::array& array, const py::object& spacing, const py::object& origin,
                          const py::object& isovalue, bool vertices, const py::kwargs& kwargs) {
    const VolumeView view = viewOfArray(array, toVec3(spacing, "spacing"), toVec3(origin, "origin"));
    Options options = optionsOf(isovalue, kwargs);
    options.vertices = vertices;
    const Features f = runInterruptibly(view, options);
    py::module_ types = py::module_::import("types");
    py::dict r;
    r["features"] = toArray(f.features);
    r["vertices"] = vertices ? py::object(toArray(f.vertices)) : py::object(py::none());
    r["isovalue"] = f.isovalue;
    r["isovalue_source"] = f.isovalueSource;
    r["value_range"] = py::make_tuple(f.valueRange.first, f.valueRange.second);
    r["min_gradient"] = f.minGradient;
    r["smooth_sigma_voxels"] = py::make_tuple(f.smoothSigmaVoxels[0], f.smoothSigmaVoxels[1], f.smoothSigmaVoxels[2]);
    r["resample_z_factor"] = f.resampleZFactor;
    r["grid_shape"] = py::make_tuple(f.grid.dims.z, f.grid.dims.y, f.grid.dims.x);
    r["grid_spacing"] = py::make_tuple(f.grid.spacingMm[0], f.grid.spacingMm[1], f.grid.spacingMm[2]);
    r["threads"] = f.threads;
    r["counts"] = countsOf(f);
    r["seconds"] = f.stageSeconds;
    return types.attr("SimpleNamespace")(**r);
}

/// The whole volume at `path` as an array of axes (z, y, x) in its own sample type, read
/// straight into the array, with spacing and origin (x, y, z).
py::tuple readVolumePy(const std::string& path, const py::object& spacing, const py::kwargs& kwargs) {
    const cli::po::variables_map vm = parseOptions(toArgs(kwargs), cli::rawInputOptions());
    const io::RawOptions raw = cli::readRawOptions(vm);
    std::optional<Vec3d> spacingMm;
    if (!spacing.is_none()) spacingMm = toVec3(spacing, "spacing");
    std::unique_ptr<io::VolumeReader> reader;
    {
        py::gil_scoped_release release;
        reader = io::openVolume(path, raw, spacingMm);
    }
    const io::VolumeInfo info = reader->info();
    const Index3 n = info.geometry.dims;
    const py::dtype dt = visitScalarType(info.type, [](auto tag) { return py::dtype::of<decltype(tag)>(); });
    py::array out(dt, std::vector<py::ssize_t>{n.z, n.y, n.x});
    void* data = out.mutable_data();
    {
        py::gil_scoped_release release;
        reader->readBox(info.geometry.vertexBox(), data);
    }
    const Vec3d& s = info.geometry.spacingMm;
    const Vec3d& o = info.geometry.originMm;
    return py::make_tuple(out, py::make_tuple(s[0], s[1], s[2]), py::make_tuple(o[0], o[1], o[2]));
}

}  // namespace

PYBIND11_MODULE(sharpct, m) {
    m.doc() = "Sharp edges and corners of isosurfaces in CT volumes (see README.md, 'Python').";
    // Library errors as Python exceptions with the library's messages; the most derived first.
    // Library errors as Python exceptions with the library's messages (pybind11 tries the
    // translators last registered first, so the base goes first).
    auto& error = py::register_exception<sharpct::Error>(m, "Error", PyExc_RuntimeError);
    py::register_exception<sharpct::IoError>(m, "IoError", PyExc_OSError);
    py::register_exception<sharpct::FormatError>(m, "FormatError", PyExc_ValueError);
    py::register_exception<sharpct::ValueError>(m, "ValueError", PyExc_ValueError);
    py::register_exception<sharpct::Cancelled>(m, "Cancelled", error.ptr());
    m.def("find_features", &findFeaturesPy, py::arg("array"), py::kw_only(),
          py::arg("spacing") = py::make_tuple(1.0, 1.0, 1.0), py::arg("origin") = py::make_tuple(0.0, 0.0, 0.0),
          py::arg("isovalue") = py::none(), py::arg("vertices") = false,
          R"(Sharp edges and corners of the isosurface of a 3-D array, as `sharpct run` finds them.

array: axes (z, y, x) (numpy and SimpleITK's GetArrayViewFromImage order), uint8, int8, uint16,
  int16, uint32, int32, float32 or float64, read in place (any strides, no copy); the GIL is
  released while it runs, so the array must not change meanwhile; Ctrl-C stops it at its
  next chunk of planes (KeyboardInterrupt).
spacing, origin: (x, y, z) in mm, SimpleITK's GetSpacing() / GetOrigin() order.
isovalue: None: ISO-50 (one extra read of the samples).
vertices: also return every isosurface vertex.
Keywords: the tool's options with underscores (alpha1=5, smooth=0.8 or (sx, sy, sz),
  resample_z='off', reliability='paper', min_gradient=..., threads=4, memory_limit='2G',
  config='configs/paper.ini'), and method='ct' (default) or 'paper' for the paper's defaults.

Returns a namespace: features (a structured array: position (x, y, z) mm, grid (x, y, z) grid
units, type 2 edge / 3 corner, direction, cube (i, j, k), gradients), vertices (or None), and
the choices made (isovalue, isovalue_source, min_gradient, smooth_sigma_voxels,
resample_z_factor, grid_shape, grid_spacing), counts and seconds.)");
    m.def("read_volume", &readVolumePy, py::arg("path"), py::kw_only(), py::arg("spacing") = py::none(),
          R"(Read a whole volume in any format the tool reads: (array, spacing, origin).

array: axes (z, y, x), the file's own sample type; spacing, origin: (x, y, z) mm.
path as for `sharpct run`: .nrrd/.nhdr, .mha/.mhd, .h5 (or file.h5:/dataset), .vgi, a folder
or glob of TIFF slices, or a raw file with raw_dims=(X, Y, Z), raw_type='uint16',
raw_spacing=(sx, sy, sz), raw_offset=0, endian='little'. spacing: replaces the file's.)");
}
