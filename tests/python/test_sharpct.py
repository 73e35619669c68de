"""The Python module: find_features on numpy arrays equals `sharpct run` on the same samples in a
file (several dtypes), read_volume reads every format, the GIL is released, errors raise.

Run by ctest (label python) with PYTHONPATH at the build's python/ and SHARPCT_CLI the tool."""
import os
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

import sharpct

CLI = os.environ.get("SHARPCT_CLI", "sharpct")
NRRD_TYPES = {"u1": "uint8", "i1": "int8", "u2": "uint16", "i2": "int16", "u4": "uint32",
              "i4": "int32", "f4": "float", "f8": "double"}
PLY_ROW = np.dtype([("position", "<f4", 3), ("type", "u1"), ("direction", "<f4", 3),
                    ("cube", "<i4", 3), ("gradients", "u1")])


def write_nrrd(path, array, spacing, origin=(0.0, 0.0, 0.0)):
    """A raw little-endian NRRD of a (z, y, x) array; spacing and origin (x, y, z)."""
    nz, ny, nx = array.shape
    header = (f"NRRD0004\ntype: {NRRD_TYPES[array.dtype.str[1:]]}\ndimension: 3\n"
              f"sizes: {nx} {ny} {nz}\nspace dimension: 3\n"
              f"space directions: ({spacing[0]!r},0,0) (0,{spacing[1]!r},0) (0,0,{spacing[2]!r})\n"
              f"space origin: ({origin[0]!r},{origin[1]!r},{origin[2]!r})\n"
              "endian: little\nencoding: raw\n\n")
    with open(path, "wb") as f:
        f.write(header.encode())
        f.write(np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("<")).tobytes())


def read_ply(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    return np.frombuffer(data[end:], dtype=PLY_ROW)


def cli(*args):
    subprocess.run([CLI, *map(str, args)], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    """The box phantom, blurred and noisy, slices 1.5 times the pixels: (array, spacing, origin)."""
    path = tmp_path_factory.mktemp("scan") / "box.nrrd"
    cli("phantom", "box", "-o", path, "--dims", "52,50,40", "--spacing", "0.1,0.1,0.15",
        "--axis", "1,2,3", "--angle", "25")
    return sharpct.read_volume(str(path))


def as_dtype(array, dtype):
    """The scan's uint16 samples (air 10000, material 40000) in the range of dtype."""
    scale, offset = {"u1": (1 / 150, -10000 / 150 + 20), "i1": (1 / 250, -10000 / 250 - 60),
                     "u2": (1, 0), "i2": (1, -25000), "u4": (1000, 0), "i4": (1000, -25e6),
                     "f4": (0.01, 0), "f8": (0.01, 0)}[dtype]
    v = array.astype(np.float64) * scale + offset
    return (v if dtype[0] == "f" else np.round(v)).astype(dtype)


def expect_same_as_cli(tmp_path, array, spacing, origin, cli_args=(), **options):
    f = sharpct.find_features(array, spacing=spacing, origin=origin, **options)
    write_nrrd(tmp_path / "in.nrrd", array, spacing, origin)
    cli("run", tmp_path / "in.nrrd", "-o", tmp_path / "out", "-q", *cli_args)
    ply = read_ply(tmp_path / "out" / "features.ply")
    got = f.features
    assert len(got) > 20 and len(got) == len(ply)
    assert got["position"].astype("<f4").tobytes() == ply["position"].tobytes()
    assert (got["type"] == ply["type"]).all()
    assert got["direction"].tobytes() == ply["direction"].tobytes()
    assert (got["cube"] == ply["cube"]).all()
    assert (got["gradients"] == ply["gradients"]).all()
    assert set(np.unique(got["type"])) <= {2, 3}
    return f


@pytest.mark.parametrize("dtype", ["u1", "i1", "u2", "i2", "i4", "f4", "f8"])
def test_find_features_equals_the_tool_on_the_same_samples(tmp_path, scan, dtype):
    array, spacing, origin = scan
    f = expect_same_as_cli(tmp_path, as_dtype(array, dtype), spacing, origin)
    assert f.isovalue_source == "iso50"
    assert f.resample_z_factor == pytest.approx(1.5)


def test_options_are_the_tools_options(tmp_path, scan):
    array, spacing, origin = scan
    f = expect_same_as_cli(tmp_path, array, spacing, origin,
                           ("--isovalue", "26000", "--smooth", "1,1,0.5", "--resample-z", "off",
                            "--alpha0", "3", "--threads", "2"),
                           isovalue=26000, smooth=(1, 1, 0.5), resample_z="off", alpha0=3.0,
                           threads=2)
    assert f.isovalue == 26000 and f.isovalue_source == "option"
    assert f.smooth_sigma_voxels == (1.0, 1.0, 0.5) and f.resample_z_factor == 1.0


def test_strided_arrays_are_read_in_place_with_the_same_result(scan):
    array, spacing, origin = scan
    a = sharpct.find_features(array, spacing=spacing, origin=origin)
    transposed = np.ascontiguousarray(array.transpose(2, 1, 0)).transpose(2, 1, 0)  # x slowest
    assert not transposed.flags.c_contiguous
    b = sharpct.find_features(transposed, spacing=spacing, origin=origin)
    assert a.features.tobytes() == b.features.tobytes()


def test_an_axis_aligned_cube_has_its_eight_corners():
    centre, a = np.array([20.3, 19.7, 20.1]), 10.4
    z, y, x = np.mgrid[0:41, 0:41, 0:41].astype(np.float64)
    field = np.maximum.reduce([abs(x - centre[0]), abs(y - centre[1]), abs(z - centre[2])])
    f = sharpct.find_features(field, isovalue=a, vertices=True)
    corners = f.features[f.features["type"] == 3]
    assert len(corners) == 8
    np.testing.assert_allclose(abs(corners["position"] - centre), a, atol=1e-4)
    assert len(f.vertices) == f.counts["active_cubes"]
    assert f.smooth_sigma_voxels == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("fmt,name", [("nrrd-gzip", "v.nrrd"), ("mha", "v.mha"), ("hdf5", "v.h5"),
                                      ("tiff", "v.tif"), ("raw", "v.raw")])
def test_read_volume_reads_every_format(tmp_path, fmt, name):
    rng = np.random.default_rng(3)
    array = rng.integers(0, 60000, size=(5, 6, 7)).astype(np.uint16)
    spacing = (0.5, 0.25, 2.0)
    write_nrrd(tmp_path / "in.nrrd", array, spacing, (1.0, -2.0, 3.0))
    cli("convert", tmp_path / "in.nrrd", tmp_path / name, "--format", fmt)
    if fmt == "raw":
        got, s, o = sharpct.read_volume(str(tmp_path / name), raw_dims=(7, 6, 5), raw_type="uint16",
                                        raw_spacing=spacing)
    elif fmt == "tiff":
        got, s, o = sharpct.read_volume(str(tmp_path / name), spacing=spacing)
    else:
        got, s, o = sharpct.read_volume(str(tmp_path / name))
        assert o == (1.0, -2.0, 3.0)
    assert got.dtype == np.uint16 and got.shape == (5, 6, 7)
    np.testing.assert_array_equal(got, array)
    assert s == spacing


def test_the_gil_is_released_while_it_runs():
    rng = np.random.default_rng(1)
    z, y, x = np.mgrid[0:112, 0:112, 0:112].astype(np.float32)
    field = np.maximum.reduce([abs(x - 55.3), abs(y - 56.1), abs(z - 55.7)]) + \
        rng.normal(0, 0.3, size=x.shape).astype(np.float32)
    ticks, done = [], threading.Event()

    def count():
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    t = threading.Thread(target=count)
    t.start()
    time.sleep(0.02)
    start = time.perf_counter()
    sharpct.find_features(field, isovalue=40.0, threads=2)
    end = time.perf_counter()
    done.set()
    t.join()
    inside = [s for s in ticks if start + 0.1 * (end - start) < s < end - 0.1 * (end - start)]
    assert end - start > 0.05
    assert len(inside) >= 5, f"the other thread ran {len(inside)} times in {end - start:.2f} s"


def test_errors_raise_with_the_librarys_messages(tmp_path):
    field = np.zeros((4, 4, 4), np.float32)
    field[1:3, 1:3, 1:3] = 1
    with pytest.raises(sharpct.ValueError, match=r"array: isovalue 2 \(from option\) is outside"):
        sharpct.find_features(field, isovalue=2)
    with pytest.raises(ValueError, match=r"--alpha1 must be in \(0, 90\)"):
        sharpct.find_features(field, isovalue=0.5, alpha1=95)
    with pytest.raises(TypeError, match="unknown option 'no_such_option'"):
        sharpct.find_features(field, no_such_option=1)
    with pytest.raises(ValueError, match="expected 3 axes"):
        sharpct.find_features(field[0])
    with pytest.raises(ValueError, match="dtype float16"):
        sharpct.find_features(field.astype(np.float16))
    nan = field.copy()
    nan[0, 0, 0] = np.nan
    with pytest.raises(sharpct.FormatError):
        sharpct.find_features(nan)
    with pytest.raises(OSError, match="no-such.nrrd"):
        sharpct.read_volume(str(tmp_path / "no-such.nrrd"))


def test_ctrl_c_stops_a_run_and_raises_keyboard_interrupt():
    rng = np.random.default_rng(2)
    z, y, x = np.mgrid[0:192, 0:192, 0:192].astype(np.float32)
    field = np.maximum.reduce([abs(x - 95.3), abs(y - 96.1), abs(z - 95.7)]) + \
        rng.normal(0, 0.3, size=x.shape).astype(np.float32)
    start = time.perf_counter()
    sharpct.find_features(field, isovalue=60.0, threads=1)
    whole = time.perf_counter() - start
    timer = threading.Timer(0.1 * whole, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    start = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        sharpct.find_features(field, isovalue=60.0, threads=1)
    stopped = time.perf_counter() - start
    timer.join()
    assert stopped < 0.7 * whole, f"stopped after {stopped:.2f} s of a {whole:.2f} s run"
