#!/usr/bin/env python3
"""Compare topocast's projections, slices and grids with sarracen's (a peer).

Run through scripts/compare-peers.sh, which builds the venv. Writes
DIR/report.md, DIR/report.json and, for inspection, both tools' arrays under
DIR/arrays/.

How the two tools are made to compute the same quantity
--------------------------------------------------------
Read from sarracen 1.4.1's source (file: lines of the installed package):

* Kernel. kernels/cubic_spline.py:11-22: get_radius() = 2 and
  w(q, 3) = 1/pi [(1 - 1.5 q^2 + 0.75 q^3) on [0,1) + 0.25 (2 - q)^3 on [1,2)];
  interpolate/cpu_backend.py:250 divides by h^3 (term = w_data / h**n_dims)
  and :289-307 takes q = r / h. That is the M4 spline with support 2h.
  topocast's --kernel cubic-spline is the same spline with support H, so
  H = 2h. Phantom: topocast's reader already turns Phantom's h into H = 2h and
  sarracen.read_phantom keeps Phantom's h, so no flag is needed. Dam (no h
  stored): topocast --support-radius 0.1, sarracen h = 0.05.

* Weights. interpolate/interpolate.py:444-468 (_get_weight): the particle
  weight is q m if dens_weight else q m / rho; with normalize=True every
  interpolate_3d_* divides by the same sum taken with q = 1 and then applies
  np.nan_to_num (e.g. :1081-1088), so an uncovered pixel is 0, not NaN.
  interpolate_3d_proj alone defaults dens_weight to (target != 'rho')
  (:1054-1055): a density-weighted projection for every other target. We
  always pass dens_weight=False, so
      normalize=True : sum q (m/rho) W / sum (m/rho) W
      normalize=False: sum q (m/rho) W
  - Sedov (mass and density known; density = m (hfact/h)^3 in both tools,
    sarracen's _get_density at :435-441): projection = topocast
    --weights sph --normalize; slice and grid = topocast --interpolant sph
    against normalize=False.
  - Dam (no mass): sarracen's mass column is set equal to its density column,
    so m/rho = 1: projection = topocast --weights unit --normalize; slice and
    grid = topocast's default Shepard interpolant (sum q W / sum W) against
    normalize=True.

* Sample positions. exact=False (the default) evaluates at pixel centres
  xmin + (i + 0.5) dx into output[j, i] (cpu_backend.py:289-307); the grid's
  planes sit at zmin + (k + 0.5) dz into image[k] (:209-215). topocast's
  values[j][i] and values[k][j][i] are laid out the same way, so the arrays
  compare element by element. hmin=False (the default) leaves h alone.

* Column kernel. sarracen tabulates the line-of-sight integral with the
  trapezoid rule (kernels/base_kernel.py:102-117), by default at 1000 steps
  of q, and interpolates linearly; topocast integrates by Gauss-Legendre.
  At 1000 steps the dam's normalised projection differed by up to 5.5e-2
  relative where only a support's rim reaches (weight sums 1e-10 of the
  median); at 100,000 by 9.9e-5. Projections here pass
  integral_samples=PROJECTION_INTEGRAL_SAMPLES, built once and memoised
  (below), so the table is not what the comparison measures.

* Coverage. Since sarracen reports 0 where no support reaches, its coverage
  is taken from a separate, untimed call: the weight sum sum (m/rho) W
  (target = 1, normalize=False) is > 0.

* Periodic boundaries. sarracen 1.4.1 has none: no interpolate_* function
  takes a box or a periodic flag, and "periodic" appears only in
  writers/write_phantom.py (the box xmin..zmax in params is only written back).
  The reference for topocast --periodic is therefore sarracen's projection of
  the particles plus their images in the 8 neighbouring boxes in x and y
  (those whose support reaches the window), over the box window: the
  minimum-image field. Nothing wraps along the line of sight (z) in either.

* Timing. Sarracen's interpolate_3d_proj recompiles with numba on every call:
  BaseKernel.get_column_kernel_func (base_kernel.py:84-99) checks
  _ckernel_func_cache but never assigns it, so each call builds a fresh njit
  closure, and a new dispatcher argument makes numba compile _fast_2d again
  (about 5 s here). We time the projection once as shipped and otherwise
  through a CubicSplineKernel subclass that memoises that public method; its
  values are bit-identical and the memoised time is the JIT-free one. Every
  sarracen case is first called once at a tiny size so the timed calls exclude
  numba's compile; that warm-up time is reported too.
"""

import argparse
import datetime
import hashlib
import importlib.metadata
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

import numba
import sarracen
from sarracen.interpolate import (interpolate_3d_cross, interpolate_3d_grid,
                                  interpolate_3d_proj)
from sarracen.kernels import CubicSplineKernel

REPO = Path(__file__).resolve().parent.parent
SEDOV = REPO / "../shared/data/phantom-sedov/sedov_00004"
DAM = REPO / "../shared/data/splishsplash-dam/ParticleData_Fluid_5.vtk"

# SPlisHSPlasH's support is 4 particle radii (0.1 here); sarracen's h is the
# smoothing length, half the cubic spline's support.
DAM_SUPPORT = 0.1

# Pixels whose reference is below this share of its largest |value| are left
# out of the relative difference (it is meaningless near zero).
REL_FLOOR = 1e-3

# The warm-up calls' sizes: big enough to touch every code path, too small to
# cost anything beyond the JIT compile.
TINY = 8


# sarracen's column-kernel table steps for projections (its default: 1000).
PROJECTION_INTEGRAL_SAMPLES = 100_000


class MemoColumnCubicSpline(CubicSplineKernel):
    """CubicSplineKernel whose column-kernel function is built once.

    Only so that repeated projections stop recompiling (see the docstring);
    the function returned is sarracen's own, so the values do not change.
    """

    def __init__(self):
        super().__init__()
        self._memo = {}

    def get_column_kernel_func(self, samples):
        if samples not in self._memo:
            self._memo[samples] = super().get_column_kernel_func(samples)
        return self._memo[samples]


# --- the dam's legacy VTK ----------------------------------------------------

_VTK_TYPES = {
    "bit": None, "char": ">i1", "unsigned_char": ">u1", "short": ">i2",
    "unsigned_short": ">u2", "int": ">i4", "unsigned_int": ">u4",
    "long": ">i8", "unsigned_long": ">u8", "vtktypeint64": ">i8",
    "vtktypeuint64": ">u8", "float": ">f4", "double": ">f8",
}


def read_legacy_vtk(path):
    """Points and POINT_DATA arrays of a BINARY legacy VTK file.

    topocast reads these files itself but has no command that writes the
    particles back out, so sarracen's input is parsed here. Returns
    (points (N, 3) float64, {name: array (N,) or (N, k)}).
    """
    buf = Path(path).read_bytes()
    pos = 0

    def line():
        nonlocal pos
        while pos < len(buf) and buf[pos] in b" \t\r\n":
            pos += 1
        if pos >= len(buf):
            return None
        end = buf.find(b"\n", pos)
        end = len(buf) if end < 0 else end
        text = buf[pos:end].decode("ascii").strip()
        pos = end + 1
        return text

    def block(count, vtk_type):
        nonlocal pos
        dtype = _VTK_TYPES.get(vtk_type)
        if dtype is None:
            raise ValueError(f"{path}: VTK type {vtk_type!r} not supported")
        nbytes = count * np.dtype(dtype).itemsize
        if pos + nbytes > len(buf):
            raise ValueError(f"{path}: truncated at byte {pos}")
        out = np.frombuffer(buf, dtype=dtype, count=count, offset=pos)
        pos += nbytes
        return out.astype(np.float64 if out.dtype.kind == "f" else np.int64)

    # First the 3-line preamble: the version, a title and the encoding.
    first = buf[:buf.find(b"\n")].decode("ascii", "replace")
    if not first.startswith("# vtk DataFile"):
        raise ValueError(f"{path}: not a legacy VTK file")
    pos = buf.find(b"\n") + 1
    pos = buf.find(b"\n", pos) + 1          # the title may be anything
    if line().upper() != "BINARY":
        raise ValueError(f"{path}: only BINARY legacy VTK is supported")

    points, arrays, section, n_point = None, {}, None, None
    while (text := line()) is not None:
        tok = text.split()
        key = tok[0].upper()
        if key == "DATASET":
            continue
        if key == "POINTS":
            n = int(tok[1])
            points = block(3 * n, tok[2]).reshape(n, 3)
        elif key in ("CELLS", "VERTICES", "LINES", "POLYGONS",
                     "TRIANGLE_STRIPS"):
            block(int(tok[2]), "int")
        elif key == "CELL_TYPES":
            block(int(tok[1]), "int")
        elif key in ("POINT_DATA", "CELL_DATA"):
            section, n_point = key, int(tok[1])
        elif key == "SCALARS":
            ncomp = int(tok[3]) if len(tok) > 3 else 1
            lut = line()
            if not lut.upper().startswith("LOOKUP_TABLE"):
                raise ValueError(f"{path}: SCALARS {tok[1]} lacks LOOKUP_TABLE")
            data = block(n_point * ncomp, tok[2])
            if section == "POINT_DATA":
                arrays[tok[1]] = data.reshape(n_point, ncomp).squeeze()
        elif key in ("VECTORS", "NORMALS"):
            data = block(3 * n_point, tok[2]).reshape(n_point, 3)
            if section == "POINT_DATA":
                arrays[tok[1]] = data
        elif key == "FIELD":
            for _ in range(int(tok[2])):
                name, ncomp, ntup, vtk_type = line().split()
                data = block(int(ncomp) * int(ntup), vtk_type)
                if section == "POINT_DATA":
                    arrays[name] = data.reshape(int(ntup), int(ncomp)).squeeze()
        elif key == "METADATA":
            # VTK 5 metadata: lines up to a blank one; carries no values.
            while buf[pos:pos + 1] not in (b"\n", b""):
                pos = buf.find(b"\n", pos) + 1
        else:
            raise ValueError(f"{path}: unexpected VTK keyword {tok[0]!r} "
                             f"at byte {pos}")
    if points is None:
        raise ValueError(f"{path}: no POINTS")
    return points, arrays


# --- the datasets and their cases -------------------------------------------

def fmt(values):
    """Comma-joined floats, exact enough that both tools see the same window."""
    return ",".join(repr(float(v)) for v in values)


def sedov_dataset(size, grid):
    sdf = sarracen.read_phantom(str(SEDOV))
    p = sdf.params
    box = [p["xmin"], p["xmax"], p["ymin"], p["ymax"], p["zmin"], p["zmax"]]
    window = box[:4]
    zmid = float(0.5 * (box[4] + box[5]))
    sdf["one"] = 1.0
    load = ["--input", str(SEDOV), "--kernel", "cubic-spline",
            "--field", "density"]
    # target 'rho' is computed by sarracen as m (hfact/h)^3, as topocast does.
    target = "rho"
    cases = [
        dict(case="projection z, normalised",
             topocast=["project", "--axis", "z", f"--size={size}x{size}",
                       f"--window={fmt(window)}", "--normalize",
                       "--weights", "sph"],
             sarracen=("proj", dict(normalize=True)),
             shape=(size, size), window=window),
        dict(case=f"slice z = {zmid:.6g}",
             topocast=["slice", "--axis", "z", f"--at={float(zmid)!r}",
                       f"--size={size}x{size}", f"--window={fmt(window)}",
                       "--interpolant", "sph"],
             sarracen=("cross", dict(normalize=False, z_slice=zmid)),
             shape=(size, size), window=window),
        dict(case=f"grid {grid}^3",
             topocast=["grid", f"--size={grid}x{grid}x{grid}",
                       f"--bounds={fmt(box)}", "--interpolant", "sph"],
             sarracen=("grid", dict(normalize=False)),
             shape=(grid, grid, grid), bounds=box),
        dict(case="projection z, normalised, periodic",
             topocast=["project", "--axis", "z", f"--size={size}x{size}",
                       f"--window={fmt(window)}", "--normalize",
                       "--weights", "sph", "--periodic", f"--box={fmt(box)}"],
             sarracen=("proj", dict(normalize=True)),
             shape=(size, size), window=window, periodic_box=box),
    ]
    return dict(name="Phantom Sedov", file=str(SEDOV.resolve()),
                particles=len(sdf), field="density", target=target,
                sdf=sdf, load=load, cases=cases,
                weights="m/rho",
                mapping="topocast --weights sph / --interpolant sph; sarracen "
                        "dens_weight=False")


def dam_dataset(size, grid):
    points, arrays = read_legacy_vtk(DAM)
    vel = np.asarray(arrays["velocity"], dtype=np.float64)
    rho = np.asarray(arrays["density"], dtype=np.float64)
    frame = pd.DataFrame({
        "x": points[:, 0], "y": points[:, 1], "z": points[:, 2],
        "h": np.full(len(points), DAM_SUPPORT / 2),
        # m = rho makes sarracen's m/rho weight 1: plain kernel weights.
        "rho": rho, "m": rho,
        "vmag": np.linalg.norm(vel, axis=1),
        "one": np.ones(len(points)),
    })
    sdf = sarracen.SarracenDataFrame(frame)
    # The supports' extent, widened to a square on (x, y) for square pixels.
    lo = points.min(axis=0) - DAM_SUPPORT
    hi = points.max(axis=0) + DAM_SUPPORT
    half = 0.5 * max(hi[0] - lo[0], hi[1] - lo[1])
    cx, cy = 0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])
    window = [cx - half, cx + half, cy - half, cy + half]
    bounds = [lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]]
    zmid = float(0.5 * (points[:, 2].min() + points[:, 2].max()))
    load = ["--input", str(DAM), f"--support-radius={DAM_SUPPORT!r}",
            "--kernel", "cubic-spline", "--field", "velocity"]
    cases = [
        dict(case="projection z, normalised",
             topocast=["project", "--axis", "z", f"--size={size}x{size}",
                       f"--window={fmt(window)}", "--normalize",
                       "--weights", "unit"],
             sarracen=("proj", dict(normalize=True)),
             shape=(size, size), window=window),
        dict(case=f"slice z = {zmid:.6g}",
             topocast=["slice", "--axis", "z", f"--at={float(zmid)!r}",
                       f"--size={size}x{size}", f"--window={fmt(window)}"],
             sarracen=("cross", dict(normalize=True, z_slice=zmid)),
             shape=(size, size), window=window),
        dict(case=f"grid {grid}^3",
             topocast=["grid", f"--size={grid}x{grid}x{grid}",
                       f"--bounds={fmt(bounds)}"],
             sarracen=("grid", dict(normalize=True)),
             shape=(grid, grid, grid), bounds=bounds),
    ]
    return dict(name="SPlisHSPlasH dam", file=str(DAM.resolve()),
                particles=len(sdf), field="velocity (magnitude)",
                target="vmag", sdf=sdf, load=load, cases=cases,
                weights="1 (sarracen m := rho)",
                mapping="topocast --weights unit / Shepard; sarracen "
                        "dens_weight=False, m = rho")


def with_xy_images(sdf, box, window):
    """The particles plus those of their x, y images whose support reaches
    the window: sarracen's stand-in for a periodic box."""
    lx, ly = box[1] - box[0], box[3] - box[2]
    x, y = sdf["x"].to_numpy(), sdf["y"].to_numpy()
    reach = CubicSplineKernel.get_radius() * sdf["h"].to_numpy()
    parts = [pd.DataFrame(sdf)]
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            if sx == 0 and sy == 0:
                continue
            xi, yi = x + sx * lx, y + sy * ly
            keep = ((xi + reach > window[0]) & (xi - reach < window[1])
                    & (yi + reach > window[2]) & (yi - reach < window[3]))
            img = pd.DataFrame(sdf[keep])
            img["x"] = xi[keep]
            img["y"] = yi[keep]
            parts.append(img)
    out = sarracen.SarracenDataFrame(pd.concat(parts, ignore_index=True),
                                     params=dict(sdf.params))
    return out


# --- running the tools -------------------------------------------------------

def run_topocast(binary, dataset, case, raw_dir, tag, repeats, shown):
    """Run one case `repeats` times; every run's stats, the last run's values.
    `shown` is the binary's name in the report (`binary` is its snapshot)."""
    npy = raw_dir / f"{tag}.topocast.npy"
    stats_path = raw_dir / f"{tag}.topocast.stats.json"
    cmd = [binary, case["topocast"][0], *dataset["load"], *case["topocast"][1:],
           "--values", str(npy), "--stats", str(stats_path)]
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"topocast failed ({proc.returncode}): "
                               f"{' '.join(cmd)}\n{proc.stderr}")
        stats = json.loads(stats_path.read_text())
        runs.append(dict(wall_s=wall, cast_ms=stats["timings_ms"]["cast"],
                         build_ms=stats["timings_ms"].get("build"),
                         total_ms=stats["timings_ms"].get("total"),
                         timing_source=stats.get("timing_source"),
                         summary=proc.stdout.strip().splitlines()[-1:]))
    values = np.load(npy).astype(np.float64)
    return values, dict(command=[shown, *cmd[1:]], runs=runs,
                        samples=stats["samples"], device=stats.get("device"),
                        fallbacks=stats.get("fallbacks"),
                        covered_samples=stats.get("covered_samples"))


def sarracen_call(kind, sdf, target, case, n, kernel, backend,
                  samples=None):
    """One sarracen interpolation of `case` at n pixels (cells) a side;
    projections with `samples` column-table steps (None: ours)."""
    # normalize=True divides 0 by 0 where no support reaches, then maps the
    # NaN to 0: expected, so numpy's warning is silenced.
    with np.errstate(invalid="ignore", divide="ignore"):
        return _sarracen_call(kind, sdf, target, case, n, kernel, backend,
                              samples or PROJECTION_INTEGRAL_SAMPLES)


def _sarracen_call(kind, sdf, target, case, n, kernel, backend, samples):
    kw = dict(case["sarracen"][1])
    common = dict(kernel=kernel, dens_weight=False, backend=backend)
    if kind == "proj":
        w = case["window"]
        return interpolate_3d_proj(sdf, target, x_pixels=n, y_pixels=n,
                                   xlim=(w[0], w[1]), ylim=(w[2], w[3]),
                                   integral_samples=samples,
                                   **common, **kw)
    if kind == "cross":
        w = case["window"]
        return interpolate_3d_cross(sdf, target, x_pixels=n, y_pixels=n,
                                    xlim=(w[0], w[1]), ylim=(w[2], w[3]),
                                    **common, **kw)
    b = case["bounds"]
    return interpolate_3d_grid(sdf, target, x_pixels=n, y_pixels=n,
                               z_pixels=n, xlim=(b[0], b[1]),
                               ylim=(b[2], b[3]), zlim=(b[4], b[5]),
                               **common, **kw)


def run_sarracen(dataset, case, repeats, backend):
    kind = case["sarracen"][0]
    sdf = dataset["sdf"]
    images = 0
    if "periodic_box" in case:
        n0 = len(sdf)
        sdf = with_xy_images(sdf, case["periodic_box"], case["window"])
        images = len(sdf) - n0
    n = case["shape"][0]
    kernel = MemoColumnCubicSpline()
    target = dataset["target"]
    be = backend if backend != "default" else sdf.backend

    t0 = time.perf_counter()
    sarracen_call(kind, sdf, target, case, TINY, kernel, be)
    warmup = time.perf_counter() - t0

    warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        values = sarracen_call(kind, sdf, target, case, n, kernel, be)
        warm.append(time.perf_counter() - t0)

    shipped = None
    if kind == "proj":
        # As a user gets it: a fresh kernel object, recompiling inside, and
        # sarracen's default 1000-step table. After the timed calls, since
        # the next call after a compile is slower.
        t0 = time.perf_counter()
        sarracen_call(kind, sdf, target, case, n, CubicSplineKernel(), be,
                      samples=1000)
        shipped = time.perf_counter() - t0

    # The weight sum, for coverage only (not timed).
    cov_case = dict(case, sarracen=(kind, dict(case["sarracen"][1],
                                               normalize=False)))
    weight_sum = sarracen_call(kind, sdf, "one", cov_case, n, kernel, be)
    return (np.asarray(values, dtype=np.float64), np.asarray(weight_sum),
            dict(backend=be, warmup_s=warmup, shipped_s=shipped, warm_s=warm,
                 particles=len(sdf), images=images))


# --- comparing ---------------------------------------------------------------

def compare(a, b, weight_sum):
    """topocast (a) against sarracen (b); sarracen covers where its weight sum
    is positive, topocast where its value is finite."""
    if a.shape != b.shape:
        raise ValueError(f"shapes differ: topocast {a.shape}, sarracen {b.shape}")
    a_cov = np.isfinite(a)
    b_cov = weight_sum > 0
    both = a_cov & b_cov
    out = dict(samples=int(a.size), topocast_covered=int(a_cov.sum()),
               sarracen_covered=int(b_cov.sum()),
               topocast_only=int((a_cov & ~b_cov).sum()),
               sarracen_only=int((~a_cov & b_cov).sum()))
    if not both.any():
        return dict(out, compared=0)
    ref_max = float(np.abs(b[b_cov]).max())
    sel = both & (np.abs(b) > REL_FLOOR * ref_max)
    rel = np.abs(a[sel] - b[sel]) / np.abs(b[sel])
    worst = np.unravel_index(np.flatnonzero(sel)[np.argmax(rel)], a.shape)
    # The same without the pixels only supports' rims reach, where the
    # column kernel's tabulation in sarracen is least accurate.
    inner = weight_sum[sel] >= REL_FLOOR * np.median(weight_sum[b_cov])
    rel_inner = float(rel[inner].max()) if inner.any() else None
    absdiff = np.abs(a[both] - b[both])
    out.update(
        compared=int(sel.sum()), ref_max_abs=ref_max,
        rel_max=float(rel.max()), rel_median=float(np.median(rel)),
        rel_max_inner=rel_inner, rim_samples=int((~inner).sum()),
        rel_p99=float(np.percentile(rel, 99)),
        frac_over_1e3=float((rel > 1e-3).mean()),
        abs_max_over_ref_max=float(absdiff.max() / ref_max),
        worst=dict(index=[int(i) for i in worst], topocast=float(a[worst]),
                   sarracen=float(b[worst]),
                   sarracen_weight_sum=float(weight_sum[worst]),
                   median_weight_sum=float(np.median(weight_sum[b_cov]))))
    # How large topocast's values are where sarracen sees no support.
    extra = a_cov & ~b_cov
    if extra.any():
        out["topocast_only_max_abs_over_ref_max"] = float(
            np.abs(a[extra]).max() / ref_max)
    return out


def median_valid(values):
    good = [v for v in values if v is not None and v > 0]
    return statistics.median(good) if good else None


def speed(topo, sarr, samples):
    cast = median_valid([r["cast_ms"] for r in topo["runs"]])
    wall = statistics.median(r["wall_s"] for r in topo["runs"])
    warm = statistics.median(sarr["warm_s"])
    bogus = [r["cast_ms"] for r in topo["runs"] if not r["cast_ms"] > 0]
    return dict(
        samples=samples,
        topocast_cast_ms=cast,
        topocast_cast_msps=samples / (cast * 1e3) if cast else None,
        topocast_wall_s=wall, topocast_wall_msps=samples / wall / 1e6,
        topocast_nonpositive_cast_ms=bogus,
        sarracen_warmup_s=sarr["warmup_s"], sarracen_warm_s=warm,
        sarracen_msps=samples / warm / 1e6,
        sarracen_shipped_s=sarr["shipped_s"],
        sarracen_shipped_msps=(samples / sarr["shipped_s"] / 1e6
                               if sarr["shipped_s"] else None))


# --- the report --------------------------------------------------------------

def g(v, spec=".3g", none="–"):
    return none if v is None else format(v, spec)


def write_report(out_dir, meta, results):
    (out_dir / "report.json").write_text(json.dumps(
        dict(meta=meta, results=results), indent=2, default=str))

    md = [f"# topocast vs sarracen {meta['sarracen_version']}", "",
          f"{meta['date']}; image {meta['size']}x{meta['size']}, grid "
          f"{meta['grid']}^3; {meta['repeats']} timed run(s) per tool and case.",
          "",
          f"- topocast: `{meta['topocast']}` ({meta['topocast_version']}, "
          f"built {meta['topocast_mtime']}, sha256 "
          f"{meta['topocast_sha256'][:12]}), device {meta['device']}",
          f"- sarracen {meta['sarracen_version']}, backend "
          f"{meta['sarracen_backend']}, numba {meta['numba_version']} with "
          f"{meta['numba_threads']} threads ({meta['numba_threading_layer']}),"
          f" numpy {meta['numpy_version']}, "
          f"pandas {meta['pandas_version']}; {meta['cpu']} ({meta['cpus']} CPUs)",
          "",
          "## Agreement", "",
          f"Relative difference |topocast - sarracen| / |sarracen| over the "
          f"samples both cover whose |sarracen| exceeds {REL_FLOOR:g} of its "
          f"largest |value|. Coverage: topocast covers where its value is "
          f"finite, sarracen where its weight sum is > 0.", "",
          f"The inner max leaves out the rim samples, where sarracen's weight "
          f"sum is below {REL_FLOOR:g} of its median (only supports' edges "
          f"reach).", "",
          "| dataset | case | weights | compared | max rel | median rel | "
          "p99 rel | > 1e-3 | inner max rel (rim samples) | covered only by "
          "topocast / only by sarracen |",
          "|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        c = r["compare"]
        md.append(
            f"| {r['dataset']} | {r['case']} | {r['weights']} | "
            f"{c['compared']:,} / {c['samples']:,} | {g(c.get('rel_max'))} | "
            f"{g(c.get('rel_median'))} | {g(c.get('rel_p99'))} | "
            f"{g(c.get('frac_over_1e3'), '.2%')} | "
            f"{g(c.get('rel_max_inner'))} ({c.get('rim_samples', 0):,}) | "
            f"{c['topocast_only']:,} / {c['sarracen_only']:,} |")
    md += ["", "## Speed", "",
           "Samples per second (M = 10^6), measured one after the other in "
           "this run. topocast: `timings_ms.cast` from `--stats` (median of "
           "the positive ones) and the wall clock of the whole process "
           "(start-up, loading, build, cast, writing). sarracen: wall clock "
           "of the interpolate call after a warm-up call at "
           f"{TINY} pixels a side (its time, mostly numba's JIT compile, is "
           "the warm-up column); projections also once as shipped (its "
           "default 1000-step column table), which recompiles on every "
           "call.", "",
           "| dataset | case | samples | topocast cast ms | cast M/s | "
           "topocast wall s | wall M/s | sarracen warm-up s | sarracen warm s "
           "| sarracen M/s | sarracen as shipped s |",
           "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        s = r["speed"]
        md.append(
            f"| {r['dataset']} | {r['case']} | {s['samples']:,} | "
            f"{g(s['topocast_cast_ms'], '.1f')} | "
            f"{g(s['topocast_cast_msps'])} | {g(s['topocast_wall_s'], '.2f')} "
            f"| {g(s['topocast_wall_msps'])} | {g(s['sarracen_warmup_s'], '.2f')}"
            f" | {g(s['sarracen_warm_s'], '.3f')} | {g(s['sarracen_msps'])} | "
            f"{g(s['sarracen_shipped_s'], '.2f')} |")

    md += ["", "## Notes", ""]
    md.append("- Periodic: sarracen 1.4.1 has no periodic boundaries (no "
              "interpolate_* function takes a box or flag). The periodic "
              "reference is sarracen's projection of the particles plus their "
              "x, y images in the 8 neighbouring boxes that reach the window "
              "(" + ", ".join(f"{r['sarracen']['images']:,} images"
                              for r in results if r["sarracen"]["images"])
              + "), cropped to the box; its time includes those images.")
    for name, mapping in dict.fromkeys((r["dataset"], r["mapping"])
                                       for r in results):
        md.append(f"- {name}: {mapping}.")
    md.append("- sarracen's warm-up: numba compiles once per function "
              "signature, so the first case using one pays it (the first "
              "projection also builds the column-kernel table) and later "
              "warm-ups are short.")
    md.append(f"- sarracen's projections use integral_samples="
              f"{PROJECTION_INTEGRAL_SAMPLES:,} (its default 1000-step column "
              f"table differs from the exact integral by up to 5e-2 relative "
              f"at the supports' rims).")
    md.append("- sarracen's uncovered pixels are 0 (np.nan_to_num), "
              "topocast's NaN; the coverage columns compare supports, not "
              "values.")
    if "llvmpipe" in str(meta["device"]):
        md.append("- llvmpipe (a CPU Vulkan driver): its timestamps have been "
                  "seen out of order (negative or near-zero cast times), so "
                  "topocast's cast column is unreliable here; trust the wall "
                  "clock.")
    for r in results:
        bogus = r["speed"]["topocast_nonpositive_cast_ms"]
        if bogus:
            md.append(f"- {r['dataset']}, {r['case']}: topocast reported "
                      f"non-positive cast times {bogus} ms (left out of the "
                      f"median).")
        if r["topocast"]["fallbacks"]:
            md.append(f"- {r['dataset']}, {r['case']}: topocast fallbacks "
                      f"{r['topocast']['fallbacks']}.")
    for r in results:
        c = r["compare"]
        if c.get("rel_max", 0) > 1e-3 or c["topocast_only"] or c["sarracen_only"]:
            w = c.get("worst", {})
            extra = c.get("topocast_only_max_abs_over_ref_max")
            md.append(
                f"- {r['dataset']}, {r['case']}: largest relative difference "
                f"{g(c.get('rel_max'))} at index {w.get('index')} (topocast "
                f"{g(w.get('topocast'), '.6g')}, sarracen "
                f"{g(w.get('sarracen'), '.6g')}, sarracen weight sum "
                f"{g(w.get('sarracen_weight_sum'), '.3g')} against a median "
                f"of {g(w.get('median_weight_sum'), '.3g')})"
                + (f"; where only topocast covers, |value| reaches "
                   f"{g(extra)} of the largest" if extra is not None else "")
                + ".")
    md.append("")
    (out_dir / "report.md").write_text("\n".join(md))


def cpu_name():
    try:
        for row in Path("/proc/cpuinfo").read_text().splitlines():
            if row.startswith("model name"):
                return row.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.machine()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--topocast", default=str(REPO / "target/release/topocast"))
    ap.add_argument("--size", type=int, default=1024,
                    help="image side in pixels (default 1024)")
    ap.add_argument("--grid", type=int, default=128,
                    help="grid side in cells (default 128)")
    ap.add_argument("--out", default=str(REPO / "peers"))
    ap.add_argument("--repeats", type=int, default=3,
                    help="timed runs per tool and case (default 3)")
    ap.add_argument("--sarracen-backend", default="default",
                    choices=["default", "cpu", "gpu"],
                    help="sarracen's backend (default: its own choice, gpu "
                         "where numba sees CUDA)")
    args = ap.parse_args()
    if args.size < TINY or args.grid < 2 or args.repeats < 1:
        ap.error(f"need --size >= {TINY}, --grid >= 2, --repeats >= 1")

    out_dir = Path(args.out)
    raw_dir = out_dir / "arrays"
    raw_dir.mkdir(parents=True, exist_ok=True)
    # Run a private copy: a cargo build that replaces the binary mid-run
    # would otherwise mix two versions in one report.
    original = Path(args.topocast).resolve()
    snapshot_dir = tempfile.TemporaryDirectory(prefix="topocast-peers-")
    binary = str(Path(snapshot_dir.name) / "topocast")
    shutil.copy2(original, binary)
    sha256 = hashlib.sha256(Path(binary).read_bytes()).hexdigest()
    version = subprocess.run([binary, "--version"], capture_output=True,
                             text=True).stdout.strip()

    results, device = [], None
    for make in (sedov_dataset, dam_dataset):
        ds = make(args.size, args.grid)
        print(f"{ds['name']}: {ds['particles']:,} particles", flush=True)
        for case in ds["cases"]:
            tag = (ds["name"] + " " + case["case"]).lower()
            tag = "_".join("".join(ch if ch.isalnum() else " " for ch in tag)
                           .split())
            a, topo = run_topocast(binary, ds, case, raw_dir, tag,
                                   args.repeats, str(original))
            device = device or topo["device"]
            b, wsum, sarr = run_sarracen(ds, case, args.repeats,
                                         args.sarracen_backend)
            np.save(raw_dir / f"{tag}.sarracen.npy", b.astype(np.float32))
            cmp_ = compare(a, b, wsum)
            results.append(dict(dataset=ds["name"], case=case["case"],
                                field=ds["field"], weights=ds["weights"],
                                mapping=ds["mapping"], compare=cmp_,
                                speed=speed(topo, sarr, a.size),
                                topocast=topo, sarracen=sarr))
            print(f"  {case['case']}: max rel {g(cmp_.get('rel_max'))}, "
                  f"median {g(cmp_.get('rel_median'))}, coverage "
                  f"{cmp_['topocast_only']}/{cmp_['sarracen_only']}; "
                  f"topocast cast {g(results[-1]['speed']['topocast_cast_ms'])}"
                  f" ms, sarracen {g(results[-1]['speed']['sarracen_warm_s'])}"
                  f" s", flush=True)

    meta = dict(
        date=datetime.datetime.now().isoformat(timespec="seconds"),
        size=args.size, grid=args.grid, repeats=args.repeats,
        topocast=str(original), topocast_version=version,
        topocast_sha256=sha256, topocast_mtime=datetime.datetime.fromtimestamp(
            Path(binary).stat().st_mtime).isoformat(timespec="seconds"),
        device=device,
        sarracen_version=importlib.metadata.version("sarracen"),
        sarracen_backend=results[0]["sarracen"]["backend"],
        numba_version=numba.__version__,
        numba_threads=numba.get_num_threads(),
        numba_threading_layer=numba.threading_layer(),
        numpy_version=np.__version__, pandas_version=pd.__version__,
        python=platform.python_version(), cpu=cpu_name(),
        cpus=os.cpu_count(), rel_floor=REL_FLOOR,
        datasets={"sedov": str(SEDOV.resolve()), "dam": str(DAM.resolve())})
    write_report(out_dir, meta, results)
    snapshot_dir.cleanup()
    print(f"wrote {out_dir / 'report.md'} and {out_dir / 'report.json'}")


if __name__ == "__main__":
    sys.exit(main())
