#!/usr/bin/env python3
"""How far each tc setting is from a pixel's whole footprint, not its centre.

The bench measures every image against the f64 reference, which samples each
pixel at its centre. From far cameras a support is about a pixel, so that
point sample aliases, and a level of detail (which stands for a node's
footprint) is judged against detail it cannot keep. This script asks the
question the other way round: it renders the reference at FxF samples per
pixel (an image F times as large, box-filtered: linear premultiplied RGBA, so
the mean is the footprint's colour) and reports, for the point-sampled
reference and each tc setting, the share of covered pixels off by more than
3 % against that footprint truth and against the point samples, and how
many of those off against the truth it shows more opaque.

    scripts/footprint_truth.py TOPOCAST_BINARY OUT_DIR [--factor 4]
        [--scenes dam,fountain,tsensor] [--distances 8,16] [--render-args "..."]

Writes OUT_DIR/footprint.md (a Markdown table) and the images it compared.
Pure Python (no NumPy): reads the .npy files `render --linear` writes.
"""
import argparse
import array
import ast
import math
import os
import subprocess
import sys

SETTINGS = [
    ("tc --no-lod", ["--no-lod"]),
    ("tc (default tolerance)", []),
    ("tc --tolerance 0.5", ["--tolerance", "0.5"]),
    ("tc --tolerance 1", ["--tolerance", "1"]),
    ("tc --tolerance inf", ["--tolerance", "inf"]),
    ("tc --tolerance inf --lod-bias -1", ["--tolerance", "inf", "--lod-bias", "-1"]),
    ("tc --tolerance inf --lod-bias -2", ["--tolerance", "inf", "--lod-bias", "-2"]),
]


def load_npy(path):
    data = open(path, "rb").read()
    if data[:6] != b"\x93NUMPY":
        sys.exit(f"{path}: not a .npy file")
    header_len = int.from_bytes(data[8:10], "little")
    header = ast.literal_eval(data[10 : 10 + header_len].decode())
    if header["descr"] != "<f4" or header["fortran_order"]:
        sys.exit(f"{path}: expected little-endian float32 in C order")
    pixels = array.array("f")
    pixels.frombytes(data[10 + header_len :])
    return header["shape"], pixels


def box_filter(shape, pixels, f):
    """Mean of each f x f block: an image f times smaller."""
    height, width, _ = shape
    h, w = height // f, width // f
    out = array.array("f", bytes(4 * h * w * 4))
    inv = 1.0 / (f * f)
    for y in range(h * f):
        row, out_row = y * width * 4, (y // f) * w
        for x in range(w * f):
            i = row + 4 * x
            if pixels[i + 3] == 0.0 and pixels[i] == 0.0 and pixels[i + 1] == 0.0 and pixels[i + 2] == 0.0:
                continue
            o = 4 * (out_row + x // f)
            for k in range(4):
                out[o + k] += pixels[i + k] * inv
    return out


def compare(a, b):
    """The bench's measures (src/render/metrics.rs): covered = either alpha
    above 1/255; off = some channel differs by more than 0.03. Also, of the
    pixels off, how many `a` shows more opaque than `b`, and their mean
    alpha error."""
    covered = over = opaquer = 0
    sum_sq = alpha_err = 0.0
    for i in range(0, len(a), 4):
        d = [abs(a[i + k] - b[i + k]) for k in range(4)]
        sum_sq += sum(x * x for x in d)
        if max(a[i + 3], b[i + 3]) > 1.0 / 255.0:
            covered += 1
            if max(d) > 0.03:
                over += 1
                opaquer += a[i + 3] > b[i + 3]
                alpha_err += d[3]
    return math.sqrt(sum_sq / max(len(a), 1)), covered, over, opaquer, alpha_err / max(over, 1)


def render(binary, scene, distance, size, extra, npy, common):
    cmd = [binary, "render", "--scene", scene, "--camera-distance", str(distance), "--size", size,
           "--out", npy[:-4] + ".png", "--linear", npy] + common + extra
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("binary")
    ap.add_argument("out_dir")
    ap.add_argument("--factor", type=int, default=4)
    ap.add_argument("--scenes", default="dam,fountain,tsensor")
    ap.add_argument("--distances", default="8,16")
    ap.add_argument("--size", default="800x600")
    ap.add_argument("--render-args", default="", help="more `render` flags for every image, e.g. \"--edge hard\"")
    args = ap.parse_args()
    common = args.render_args.split()
    width, height = (int(v) for v in args.size.split("x"))
    big = f"{width * args.factor}x{height * args.factor}"
    os.makedirs(args.out_dir, exist_ok=True)
    spp = args.factor * args.factor
    lines = [
        f"| scene | camera | image | covered px > 3 % vs the point samples | vs {spp} samples per pixel "
        f"| RMSE vs {spp} samples | of those off, more opaque | their mean alpha error |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for scene in args.scenes.split(","):
        for distance in args.distances.split(","):
            stem = os.path.join(args.out_dir, f"{scene}-{distance}x")
            render(args.binary, scene, distance, big, ["--method", "reference"], stem + "-reference-fine.npy", common)
            render(args.binary, scene, distance, args.size, ["--method", "reference"], stem + "-reference.npy", common)
            shape, fine = load_npy(stem + "-reference-fine.npy")
            truth = box_filter(shape, fine, args.factor)
            _, point = load_npy(stem + "-reference.npy")
            images = [("reference (one sample per pixel)", point)]
            for n, (name, extra) in enumerate(SETTINGS):
                npy = f"{stem}-tc{n}.npy"
                render(args.binary, scene, distance, args.size, extra, npy, common)
                images.append((name, load_npy(npy)[1]))
            for name, image in images:
                _, cov_p, over_p, _, _ = compare(image, point)
                rmse, cov_t, over_t, opaquer, alpha_err = compare(image, truth)
                lines.append(
                    f"| {scene} | {distance}x | {name} | {100 * over_p / max(cov_p, 1):.1f} % "
                    f"| {100 * over_t / max(cov_t, 1):.1f} % | {rmse:.2e} "
                    f"| {100 * opaquer / max(over_t, 1):.0f} % | {alpha_err:.3f} |"
                )
            print(f"{scene} {distance}x done", file=sys.stderr)
    table = "\n".join(lines) + "\n"
    open(os.path.join(args.out_dir, "footprint.md"), "w").write(table)
    print(table)


if __name__ == "__main__":
    main()
