#!/usr/bin/env python3
"""Small valid seed inputs for the fuzz targets of topocast's file loaders.

    python3 fuzz/seeds.py OUTDIR [--check]

writes OUTDIR/<target>/<name> for the targets csv, points, binary, vtk, bgeo
and phantom (fuzz/fuzz_targets/). Every file is a few hundred bytes to about
2 KiB and loads without error (the VTK and bgeo files with --support-radius,
as the fuzz targets try). Standard library only.

--check re-reads every file it wrote with a Python transcription of the Rust
readers (src/data/particles.rs: from_csv, parse_points, from_binary, validate;
src/data/formats.rs: detect, read_vtk, read_bgeo, read_phantom, Points::add,
Points::into_set), step by step, and fails loudly if one is refused or reads
back other values than were written. See fuzz/SEEDS.md for what each seed is.
"""

import gzip
import math
import os
import re
import struct
import sys

MAX_SEED_BYTES = 4096

# ---------------------------------------------------------------------------
# The particles the seeds carry.
#
# Four water-like particles 0.1 apart (rest density 1000, mass 1 = 1000 * 0.1^3),
# support radius 0.2: each sees its neighbours.
P4 = [
    (0.45, 0.45, 0.50),
    (0.55, 0.45, 0.50),
    (0.45, 0.55, 0.50),
    (0.55, 0.55, 0.60),
]
SUPPORT = 0.2
DENSITY4 = [998.5, 1001.25, 1000.0, 999.75]
MASS4 = [1.0, 1.0, 1.0, 1.0]
VELOCITY4 = [
    (0.0, 0.0, -0.5),
    (0.25, 0.0, -0.5),
    (0.0, -0.125, -0.25),
    (0.125, 0.125, 0.0),
]
ID4 = [0, 1, 2, 3]


def f32(v):
    """v rounded to f32 as Rust's `as f32` does (overflow gives +-inf)."""
    try:
        return struct.unpack("<f", struct.pack("<f", v))[0]
    except OverflowError:
        return math.copysign(math.inf, v)


# ---------------------------------------------------------------------------
# csv: ParticleSet::from_csv (src/data/particles.rs). Header row with x,y,z,h in any
# order; every other column is a named field (mass, density recognised); '#'
# at the start of a line makes a comment (also before the header); fields are
# trimmed; blank lines are skipped; \n or \r\n.


def csv_seeds():
    out = {}
    lines = [
        "# topocast particle CSV: x,y,z,h required (h = support radius)",
        "x,y,z,h,mass,density",
    ]
    for p, m, rho in zip(P4, MASS4, DENSITY4):
        lines.append(f"{p[0]},{p[1]},{p[2]},{SUPPORT},{m},{rho}")
    out["basic.csv"] = "\n".join(lines) + "\n"

    # Columns in another order, spaces around values (trimmed), a comment
    # between records, scientific notation, CRLF line ends, 5 particles.
    rows = [
        (0.3, 0.3, 0.3, 295.5, 1.0e3),
        (0.4, 0.3, 0.3, 300.0, 1.002e3),
        (0.3, 0.4, 0.3, 301.25, 9.98e2),
        (0.3, 0.3, 0.4, 299.0, 1.0e3),
        (0.4, 0.4, 0.4, 310.5, 1.001e3),
    ]
    lines = ["density, h, z, temperature, y, x, mass"]
    for k, (x, y, z, t, rho) in enumerate(rows):
        if k == 2:
            lines.append("# a comment between records")
        lines.append(f"{rho:.4e}, 2e-1, {z}, {t}, {y}, {x}, 1.0")
    out["reordered_crlf.csv"] = "\r\n".join(lines) + "\r\n"

    # Only the required columns: no fields at all (loads; nothing to render).
    lines = ["x,y,z,h", "0.5,0.5,0.5,0.2", "0.6,0.5,0.5,0.2", "0.5,0.6,0.5,0.2"]
    out["required_only.csv"] = "\n".join(lines) + "\n"
    return {k: v.encode() for k, v in out.items()}


# ---------------------------------------------------------------------------
# points: parse_points (src/data/particles.rs). Header with x,y,z (any order, other
# columns allowed and ignored); every record as many columns as the header;
# finite numbers.


def points_seeds():
    out = {}
    lines = ["x,y,z"]
    for i in range(6):
        lines.append(f"{0.1 + 0.15 * i:.2f},0.5,{0.25 + 0.1 * (i % 3):.2f}")
    out["line.csv"] = "\n".join(lines) + "\n"
    lines = ["# sample points with an extra column", "id, z, y, x"]
    for i, p in enumerate(P4):
        lines.append(f"{i}, {p[2]}, {p[1]}, {p[0]}")
    out["extra_column.csv"] = "\n".join(lines) + "\n"
    return {k: v.encode() for k, v in out.items()}


# ---------------------------------------------------------------------------
# binary: ParticleSet::to_binary / from_binary (src/data/particles.rs), little-endian:
# b"TPCS", u32 version 1, u64 N, u32 F, F x (u16 length, UTF-8 name), then f32
# columns x[N], y[N], z[N], h[N], field[N]... and nothing after.


def to_binary(positions, support, fields):
    n = len(positions)
    out = bytearray(b"TPCS")
    out += struct.pack("<I", 1)
    out += struct.pack("<Q", n)
    out += struct.pack("<I", len(fields))
    for name, _ in fields:
        b = name.encode()
        out += struct.pack("<H", len(b)) + b
    for axis in range(3):
        for p in positions:
            out += struct.pack("<f", p[axis])
    for h in support:
        out += struct.pack("<f", h)
    for _, v in fields:
        for x in v:
            out += struct.pack("<f", x)
    return bytes(out)


def binary_seeds():
    support = [SUPPORT] * 4
    return {
        "one_field.tpc": to_binary(P4, support, [("value", [0.5, 1.0, 1.5, 2.0])]),
        "mass_density.tpc": to_binary(
            P4, support, [("mass", MASS4), ("density", DENSITY4)]
        ),
    }


# ---------------------------------------------------------------------------
# vtk: read_vtk (src/data/formats.rs). Version line, title line, ASCII|BINARY,
# DATASET POLYDATA|UNSTRUCTURED_GRID, then keyword sections. BINARY data is
# big-endian and each block is followed by one '\n' (skipped when present).


def be(fmt, values):
    return struct.pack(">" + fmt * len(values), *values)


def vtk_seeds():
    out = {}
    # ASCII POLYDATA (as DualSPHysics-style writers do): POINTS, VERTICES,
    # POINT_DATA with SCALARS (+ LOOKUP_TABLE) and VECTORS.
    t = [
        "# vtk DataFile Version 3.0",
        "topocast seed: 4 particles, ASCII POLYDATA",
        "ASCII",
        "DATASET POLYDATA",
        "POINTS 4 float",
    ]
    t += [f"{p[0]} {p[1]} {p[2]}" for p in P4]
    t += ["VERTICES 4 8"] + [f"1 {i}" for i in range(4)]
    t += ["POINT_DATA 4", "SCALARS density float 1", "LOOKUP_TABLE default"]
    t += [f"{rho}" for rho in DENSITY4]
    t += ["VECTORS velocity float"]
    t += [f"{v[0]} {v[1]} {v[2]}" for v in VELOCITY4]
    out["ascii_polydata.vtk"] = ("\n".join(t) + "\n").encode()

    # BINARY UNSTRUCTURED_GRID as SPlisHSPlasH writes it (compare
    # tests/data/splishsplash-dam-fresh/ParticleData_Fluid_2.vtk).
    n = len(P4)
    b = bytearray()
    b += b"# vtk DataFile Version 4.1\n"
    b += b"SPlisHSPlasH particle data\n"
    b += b"BINARY\n"
    b += b"DATASET UNSTRUCTURED_GRID\n"
    b += f"POINTS {n} float\n".encode()
    b += be("f", [c for p in P4 for c in p]) + b"\n"
    b += f"CELLS {n} {2 * n}\n".encode()
    b += be("i", [w for i in range(n) for w in (1, i)]) + b"\n"
    b += f"CELL_TYPES {n}\n".encode()
    b += be("i", [1] * n) + b"\n"  # VTK_VERTEX
    b += f"POINT_DATA {n}\n".encode()
    b += b"SCALARS id unsigned_int 1\n"
    b += b"LOOKUP_TABLE id_table\n"
    b += be("I", ID4) + b"\n"
    b += b"FIELD FieldData 2\n"
    b += f"density 1 {n} float\n".encode()
    b += be("f", DENSITY4) + b"\n"
    b += f"velocity 3 {n} float\n".encode()
    b += be("f", [c for v in VELOCITY4 for c in v]) + b"\n"
    out["splishsplash_binary.vtk"] = bytes(b)
    return out


# ---------------------------------------------------------------------------
# bgeo: read_bgeo (src/data/formats.rs), partio's Houdini geometry version 5,
# big-endian: b"BgeoV", u32 5, u32 points, prims, point groups, prim groups,
# point attributes, vertex attributes, prim attributes, detail attributes;
# per point attribute (u16 name length, name, u16 size, u32 type 0 float |
# 1 int | 5 vector, size x u32 defaults); per point x, y, z, w (f32) then each
# attribute's size words. The position is implicit (no definition: partio
# leaves "position" out of the count). Then the trailer 0x00 0xff (which is
# all SPlisHSPlasH writes after the records; the reader does not read it).


def bgeo_bytes():
    attrs = [("density", 1, 0, [[d] for d in DENSITY4]),
             ("velocity", 3, 5, [list(v) for v in VELOCITY4])]
    n = len(P4)
    b = bytearray(b"BgeoV")
    b += struct.pack(">9I", 5, n, 0, 0, 0, len(attrs), 0, 0, 0)
    for name, size, kind, _ in attrs:
        nb = name.encode()
        b += struct.pack(">H", len(nb)) + nb
        b += struct.pack(">HI", size, kind)
        b += b"\0" * (4 * size)  # defaults
    for i, p in enumerate(P4):
        b += struct.pack(">4f", p[0], p[1], p[2], 1.0)
        for _, size, _, vals in attrs:
            b += struct.pack(">%df" % size, *vals[i])
    b += b"\x00\xff"
    return bytes(b)


def bgeo_seeds():
    raw = bgeo_bytes()
    return {
        "particles.bgeo": raw,
        # What SPlisHSPlasH's .bgeo files are: the same stream gzip-compressed.
        "particles_gzip.bgeo": gzip.compress(raw, compresslevel=9, mtime=0),
    }


# ---------------------------------------------------------------------------
# phantom: read_phantom (src/data/formats.rs). Fortran unformatted sequential
# records, each u32 length + body + u32 length (little-endian). Record 1:
# i1 = 60769, r1 (real*8 here, so 24 bytes), i2, iversion, i3; record 2: the
# 100-character file identifier, 'F' for a full dump; then for each of the 8
# types (int, int*1, int*2, int*4, int*8, real, real*4, real*8) a count record
# and, when the count is > 0, a record of 16-character tags and a record of
# values; then the block count, one 40-byte record per block (int*8 particle
# count, 8 x int*4 array counts per type); then per block, per type, per
# array: a 16-character tag record and a data record. Block 0: the particles;
# block 1 (sink particles): none, as in a dump without sinks.

PHANTOM_FMT = ["<i", "<b", "<h", "<i", "<q", "<d", "<f", "<d"]  # real = real*8


def frec(body):
    return struct.pack("<I", len(body)) + body + struct.pack("<I", len(body))


def tag16(names):
    return b"".join(n.encode().ljust(16)[:16] for n in names)


def phantom_particles():
    # 8 particles on a 2x2x2 lattice around (0.5, 0.5, 0.5), spacing
    # h / hfact = 0.1 / 1.2, so each h = 0.1 (support 2h = 0.2) is consistent
    # with the density rho = m (hfact / h)^3 = 0.125 * 1728 = 216.
    d = 0.1 / 1.2 / 2
    pos = [(0.5 + sx * d, 0.5 + sy * d, 0.5 + sz * d)
           for sz in (-1, 1) for sy in (-1, 1) for sx in (-1, 1)]
    vel = [(0.1 * (p[0] - 0.5), 0.1 * (p[1] - 0.5), 0.1 * (p[2] - 0.5)) for p in pos]
    return pos, vel


PHANTOM_HFACT = 1.2
PHANTOM_MASS = 0.125
PHANTOM_H = 0.1


def phantom_bytes():
    pos, vel = phantom_particles()
    n = len(pos)
    b = bytearray()
    b += frec(struct.pack("<idiii", 60769, 60878.0, 60878, 1, 690706))
    b += frec(b"FT:Phantom:topocast fuzz seed: (hydro): 8 particles".ljust(100))
    header = [
        # int
        [("nparttot", n), ("ntypes", 2), ("npartoftype", n), ("npartoftype", 0),
         ("nblocks", 1), ("nptmass", 0)],
        [],  # int*1
        [],  # int*2
        [("iexternalforce", 0), ("ieos", 2)],  # int*4
        [("nparttot", n), ("npartoftype", n), ("npartoftype", 0)],  # int*8
        # real: massoftype repeats per type, the first is the gas's
        [("time", 0.0), ("dtmax", 0.1), ("gamma", 5.0 / 3.0), ("rhozero", 216.0),
         ("hfact", PHANTOM_HFACT), ("tolh", 1e-4), ("C_cour", 0.3),
         ("C_force", 0.25), ("alpha", 1.0), ("massoftype", PHANTOM_MASS),
         ("massoftype", 0.0)],
        [],  # real*4
        [("udist", 1.0), ("umass", 1.0), ("utime", 1.0),
         ("umagfd", math.sqrt(4 * math.pi))],  # real*8
    ]
    for kind, items in enumerate(header):
        b += frec(struct.pack("<i", len(items)))
        if items:
            b += frec(tag16([t for t, _ in items]))
            b += frec(b"".join(struct.pack(PHANTOM_FMT[kind], v) for _, v in items))
    arrays = [
        (1, "iphase", [1] * n),
        (4, "iorig", list(range(1, n + 1))),
        (5, "x", [p[0] for p in pos]),
        (5, "y", [p[1] for p in pos]),
        (5, "z", [p[2] for p in pos]),
        (5, "vx", [v[0] for v in vel]),
        (5, "vy", [v[1] for v in vel]),
        (5, "vz", [v[2] for v in vel]),
        (5, "u", [1.5] * n),
        (6, "h", [PHANTOM_H] * n),
        (6, "alpha", [1.0] * n),
    ]
    counts = [sum(1 for k, _, _ in arrays if k == kind) for kind in range(8)]
    b += frec(struct.pack("<i", 2))  # blocks: particles, sinks
    b += frec(struct.pack("<q8i", n, *counts))
    b += frec(struct.pack("<q8i", 0, *([0] * 8)))
    for kind, tag, values in sorted(arrays, key=lambda a: a[0]):  # stable: type order
        b += frec(tag16([tag]))
        b += frec(b"".join(struct.pack(PHANTOM_FMT[kind], v) for v in values))
    return bytes(b)


def phantom_seeds():
    return {"full_dump_00000": phantom_bytes()}


SEEDS = {
    "csv": csv_seeds,
    "points": points_seeds,
    "binary": binary_seeds,
    "vtk": vtk_seeds,
    "bgeo": bgeo_seeds,
    "phantom": phantom_seeds,
}


# ===========================================================================
# --check: the Rust readers transcribed. Each raises Refused(message) where the
# Rust code returns an error.


class Refused(Exception):
    pass


def rust_usize(word, what):
    # str::parse::<usize>: an optional '+', then ASCII digits only.
    if word is None:
        raise Refused(f"{what} is missing")
    if not re.fullmatch(r"\+?[0-9]+", word):
        raise Refused(f"{what} '{word}' is not a count")
    return int(word)


def rust_float(text):
    # str::parse::<f32 / f64> for what the seeds hold (decimal, exponent, inf, nan).
    if not re.fullmatch(r"[+-]?(([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?|inf|infinity|nan)",
                        text, re.IGNORECASE):
        raise ValueError(text)
    return float(text)


def detect(b):
    if b.startswith(b"TPCS"):
        return "binary"
    if b.startswith(b"# vtk DataFile"):
        return "vtk"
    if b.startswith(b"\x1f\x8b") or b.startswith(b"Bgeo"):
        return "bgeo"
    if (len(b) >= 8 and struct.unpack_from("<i", b, 0)[0] in (20, 24)
            and struct.unpack_from("<i", b, 4)[0] == 60769):
        return "phantom"
    return "csv"


def csv_records(b):
    """csv crate (comment b'#', Trim::All, flexible) on quote-free input: records
    as lists of trimmed strings; blank lines and lines starting with '#' skip."""
    text = b.decode("utf-8")
    out = []
    for line in re.split(r"\r\n|\n|\r", text):
        if line == "" or line.startswith("#"):
            continue
        if '"' in line:
            raise AssertionError("the transcription handles no quotes")
        out.append([f.strip() for f in line.split(",")])
    return out


def from_csv(b):
    recs = csv_records(b)
    if not recs:
        raise Refused("cannot read the header row")  # (the crate gives empty headers)
    names = recs[0]
    column_of = []
    for req in ("x", "y", "z", "h"):
        if req not in names:
            raise Refused(f"the header row lacks column '{req}'")
        column_of.append(names.index(req))
    for c, n in enumerate(names):
        if n == "":
            raise Refused("empty column name in the header row")
        if n in names[:c]:
            raise Refused(f"column '{n}' appears twice")
    field_cols = [c for c in range(len(names)) if c not in column_of]
    positions, support = [], []
    fields = [(names[c], []) for c in field_cols]
    for rec in recs[1:]:
        if len(rec) != len(names):
            raise Refused(f"expected {len(names)} columns, found {len(rec)}")

        def num(c):
            try:
                return f32(rust_float(rec[c]))
            except ValueError:
                raise Refused(f"column '{names[c]}': '{rec[c]}' is not a number")

        positions.append(tuple(num(column_of[k]) for k in range(3)))
        support.append(num(column_of[3]))
        for k, c in enumerate(field_cols):
            fields[k][1].append(num(c))
    return positions, support, fields


def parse_points(b):
    recs = csv_records(b)
    names = recs[0] if recs else []
    cols = []
    for c in ("x", "y", "z"):
        if c not in names:
            raise Refused(f"the header row lacks column '{c}'")
        cols.append(names.index(c))
    points = []
    for rec in recs[1:]:
        if len(rec) != len(names):
            raise Refused(f"expected {len(names)} columns, found {len(rec)}")
        p = []
        for c in cols:
            try:
                v = f32(rust_float(rec[c]))
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise Refused(f"column '{names[c]}': '{rec[c]}' is not a finite number")
            p.append(v)
        points.append(tuple(p))
    return points


class Cursor:
    """ByteReader / BeReader: take(len) or refuse as truncated."""

    def __init__(self, data, endian):
        self.b, self.pos, self.e = data, 0, endian

    def take(self, n, what):
        end = self.pos + n
        if end > len(self.b):
            raise Refused(f"truncated at {self.pos}: the file ends before {what}")
        s = self.b[self.pos:end]
        self.pos = end
        return s

    def unpack(self, fmt, what):
        return struct.unpack(self.e + fmt, self.take(struct.calcsize(self.e + fmt), what))[0]


def from_binary(b):
    r = Cursor(b, "<")
    if r.take(4, "the magic bytes TPCS") != b"TPCS":
        raise Refused("not a topocast binary file")
    version = r.unpack("I", "the version")
    if version != 1:
        raise Refused(f"version {version} is not supported")
    n = r.unpack("Q", "the particle count")
    field_count = r.unpack("I", "the field count")
    if field_count > 4096:
        raise Refused("implausible field count")
    names = []
    for k in range(field_count):
        ln = r.unpack("H", f"the length of field name {k}")
        try:
            name = r.take(ln, f"field name {k}").decode("utf-8")
        except UnicodeDecodeError:
            raise Refused(f"field name {k} is not UTF-8")
        if name in ("x", "y", "z", "h") or name in names or name == "":
            raise Refused(f"field name '{name}' is empty, repeated or reserved")
        names.append(name)
    columns = 4 + field_count
    prod = n * 4 * columns
    if prod >= 2 ** 64:
        raise Refused(f"particle count {n} is implausible")
    expected = r.pos + prod
    if expected > len(b):
        raise Refused(f"truncated: need {expected} bytes, the file has {len(b)}")
    if expected < len(b):
        raise Refused(f"{len(b) - expected} trailing bytes after the last column")

    def column(what):
        raw = r.take(n * 4, what)
        return [struct.unpack_from("<f", raw, 4 * i)[0] for i in range(n)]

    x, y, z, h = column("x"), column("y"), column("z"), column("h")
    fields = [(name, column(f"field {name}")) for name in names]
    return list(zip(x, y, z)), h, fields


class Points:
    def __init__(self, positions, support=None):
        self.positions, self.support, self.fields = positions, support, []

    def add(self, name, components, values):
        if name in ("x", "y", "z", "h"):
            name = f"{name}_attribute"
        n = len(self.positions)

        def column(c):
            return [f32(values[i * components + c]) for i in range(n)]

        if components == 1:
            self.fields.append((name, column(0)))
        elif components == 3:
            mag = [f32(math.sqrt(sum(v * v for v in values[3 * i:3 * i + 3]))) for i in range(n)]
            self.fields.append((name, mag))
            for c, axis in enumerate("xyz"):
                self.fields.append((f"{name}.{axis}", column(c)))
        else:
            for c in range(components):
                self.fields.append((f"{name}.{c}", column(c)))

    def into_set(self, support_radius):
        n = len(self.positions)
        if support_radius is not None:
            if not (math.isfinite(support_radius) and support_radius > 0):
                raise Refused("--support-radius: give a positive radius")
            support = [f32(support_radius)] * n
        elif self.support is not None:
            support = self.support
        else:
            raise Refused("the file carries no per-particle support radius; give one with --support-radius R")
        return self.positions, support, self.fields


VTK_WS = b" \t\n\x0c\r"  # u8::is_ascii_whitespace


class VtkReader:
    def __init__(self, b):
        self.b, self.pos, self.line, self.binary = b, 0, 0, False

    def line_text(self):
        if self.pos >= len(self.b):
            return None
        start = self.pos
        k = self.b.find(b"\n", start)
        end = k if k >= 0 else len(self.b)
        self.pos = min(end + 1, len(self.b))
        self.line += 1
        try:
            text = self.b[start:end].decode("utf-8")
        except UnicodeDecodeError:
            text = ""
        return text.rstrip("\r")

    def keyword_line(self):
        while True:
            text = self.line_text()
            if text is None:
                return None
            words = text.split()
            if words:
                return words

    def token(self, what):
        b = self.b
        while self.pos < len(b) and b[self.pos] in VTK_WS:
            if b[self.pos] == 0x0A:
                self.line += 1
            self.pos += 1
        start = self.pos
        while self.pos < len(b) and b[self.pos] not in VTK_WS:
            self.pos += 1
        if start == self.pos:
            raise Refused(f"line {self.line}: the file ends before {what}")
        try:
            return b[start:self.pos].decode("utf-8")
        except UnicodeDecodeError:
            raise Refused(f"{what} is not text")

    def values(self, kind, count, what):
        kind = kind.lower()
        if not self.binary:
            out = []
            for k in range(count):
                t = self.token(what)
                try:
                    out.append(rust_float(t))
                except ValueError:
                    raise Refused(f"{what}: value {k} '{t}' is not a number")
            while self.pos < len(self.b) and self.b[self.pos] != 0x0A:
                self.pos += 1
            return out
        sizes = {"float": 4, "double": 8, "int": 4, "unsigned_int": 4, "vtkidtype": 4,
                 "long": 8, "unsigned_long": 8, "vtktypeint64": 8, "vtktypeuint64": 8,
                 "short": 2, "unsigned_short": 2, "char": 1, "unsigned_char": 1, "bit": 1}
        if kind not in sizes:
            raise Refused(f"{what}: unknown data type '{kind}'")
        size = sizes[kind]
        end = self.pos + count * size
        if end > len(self.b):
            raise Refused(f"truncated at {self.pos}: {what} needs {count * size} bytes, "
                          f"the file has {len(self.b) - self.pos} left")
        data = self.b[self.pos:end]
        if kind == "float":
            fmt = "f"
        elif kind == "double":
            fmt = "d"
        elif kind == "unsigned_int":
            fmt = "I"
        elif size == 4:
            fmt = "i"
        elif kind in ("unsigned_long", "vtktypeuint64"):
            fmt = "Q"
        elif size == 8:
            fmt = "q"
        elif kind == "unsigned_short":
            fmt = "H"
        elif size == 2:
            fmt = "h"
        elif kind == "char":
            fmt = "b"
        else:
            fmt = "B"
        out = [float(v) for v in struct.unpack(">%d%s" % (count, fmt), data)]
        self.pos = end
        if self.pos < len(self.b) and self.b[self.pos] == 0x0A:
            self.pos += 1
        return out


def read_vtk(b):
    r = VtkReader(b)
    r.line_text()
    if r.line_text() is None:
        raise Refused("the file ends before its title line")
    mode = r.keyword_line()
    if mode is None:
        raise Refused("the file ends before ASCII or BINARY")
    if mode[0].upper() == "ASCII":
        r.binary = False
    elif mode[0].upper() == "BINARY":
        r.binary = True
    else:
        raise Refused(f"expected ASCII or BINARY, found '{mode[0]}'")
    dataset = r.keyword_line()
    if dataset is None:
        raise Refused("the file ends before DATASET")
    if len(dataset) < 2 or dataset[0].upper() != "DATASET":
        raise Refused("expected DATASET")
    if dataset[1].upper() not in ("POLYDATA", "UNSTRUCTURED_GRID"):
        raise Refused(f"DATASET {dataset[1]}: not read")
    points = Points([])
    have_points = False
    section = None
    seen = []
    while True:
        words = r.keyword_line()
        if words is None:
            break
        key = words[0].upper()
        seen.append(key)
        get = (lambda k: words[k] if k < len(words) else None)
        if key == "POINTS":
            n = rust_usize(get(1), "the POINTS count")
            v = r.values(get(2) or "float", n * 3, "the POINTS data")
            points.positions = [tuple(f32(c) for c in v[3 * i:3 * i + 3]) for i in range(len(v) // 3)]
            have_points = True
        elif key in ("CELLS", "VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS"):
            size = rust_usize(get(2), f"the {key} size")
            r.values("int", size, f"the {key} data")
        elif key in ("OFFSETS", "CONNECTIVITY"):
            raise Refused(f"{key}: VTK 5.1 cells are not read")
        elif key == "CELL_TYPES":
            n = rust_usize(get(1), "the CELL_TYPES count")
            r.values("int", n, "the CELL_TYPES data")
        elif key == "METADATA":
            while True:
                t = r.line_text()
                if t is None or t.strip() == "":
                    break
        elif key in ("POINT_DATA", "CELL_DATA"):
            n = rust_usize(get(1), f"the {key} count")
            of_points = key == "POINT_DATA"
            if of_points and have_points and n != len(points.positions):
                raise Refused(f"POINT_DATA {n} for {len(points.positions)} points")
            section = (of_points, n)
        elif key in ("SCALARS", "VECTORS", "NORMALS", "COLOR_SCALARS",
                     "TEXTURE_COORDINATES", "TENSORS", "FIELD"):
            if section is None:
                raise Refused(f"{key} before POINT_DATA or CELL_DATA")
            of_points, n = section
            arrays = []
            if key == "SCALARS":
                name = get(1)
                if name is None:
                    raise Refused("SCALARS without a name")
                kind = get(2) or "float"
                comps = rust_usize(get(3), "the SCALARS component count") if get(3) is not None else 1
                save = (r.pos, r.line)
                w = r.keyword_line()
                if w is not None and w[0].upper() == "LOOKUP_TABLE":
                    seen.append("LOOKUP_TABLE")
                else:
                    r.pos, r.line = save
                arrays.append((name, comps, r.values(kind, n * comps, f"SCALARS {name}")))
            elif key in ("VECTORS", "NORMALS"):
                name = get(1)
                if name is None:
                    raise Refused(f"{key} without a name")
                arrays.append((name, 3, r.values(get(2) or "float", n * 3, f"{key} {name}")))
            elif key == "TEXTURE_COORDINATES":
                name = get(1) or "tcoords"
                comps = rust_usize(get(2), "the TEXTURE_COORDINATES dimension")
                arrays.append((name, comps, r.values(get(3) or "float", n * comps, key)))
            elif key == "TENSORS":
                name = get(1) or "tensors"
                arrays.append((name, 9, r.values(get(2) or "float", n * 9, key)))
            elif key == "COLOR_SCALARS":
                name = get(1) or "colors"
                comps = rust_usize(get(2), "the COLOR_SCALARS component count")
                kind = "unsigned_char" if r.binary else "float"
                arrays.append((name, comps, r.values(kind, n * comps, key)))
            else:
                count = rust_usize(get(2), "the FIELD array count")
                for _ in range(count):
                    head = r.keyword_line()
                    if head is None:
                        raise Refused("the file ends inside a FIELD")
                    if len(head) < 4:
                        raise Refused(f"FIELD array header '{' '.join(head)}'")
                    comps = rust_usize(head[1], "the FIELD array's component count")
                    tuples = rust_usize(head[2], "the FIELD array's tuple count")
                    if of_points and tuples != n:
                        raise Refused(f"FIELD array {head[0]} has {tuples} tuples for {n} points")
                    seen.append(f"[{head[0]}]")
                    arrays.append((head[0], comps,
                                   r.values(head[3], comps * tuples, f"FIELD array {head[0]}")))
            if of_points:
                if not have_points:
                    raise Refused("point data before POINTS")
                for name, comps, v in arrays:
                    points.add(name, comps, v)
        else:
            raise Refused(f"unexpected keyword '{key}'")
    if not have_points:
        raise Refused("no POINTS in the file")
    points.seen = seen
    return points


def read_bgeo(b):
    compressed = b.startswith(b"\x1f\x8b")
    if compressed:
        try:
            # GzDecoder reads one gzip member (what gzip.compress writes).
            data = gzip.decompress(b)
        except Exception as e:
            raise Refused(f"the gzip stream is damaged: {e}")
    else:
        data = b
    r = Cursor(data, ">")
    if r.take(5, "the magic bytes BgeoV") != b"BgeoV":
        raise Refused("not a bgeo file")
    version = r.unpack("I", "the version")
    if version != 5:
        raise Refused(f"bgeo version {version}")
    n = r.unpack("I", "the point count")
    for what in ("prims", "point groups", "prim groups"):
        r.unpack("I", what)
    point_attributes = r.unpack("I", "the point attribute count")
    for what in ("vertex attributes", "prim attributes", "detail attributes"):
        r.unpack("I", what)
    if n > 1 << 31:
        raise Refused(f"{n} points")
    attrs = []
    for a in range(point_attributes):
        ln = r.unpack("H", f"attribute {a}'s name length")
        name = r.take(ln, f"attribute {a}'s name").decode("utf-8", "replace")
        size = r.unpack("H", f"attribute {name}'s size")
        kind = r.unpack("I", f"attribute {name}'s type")
        if kind in (0, 1, 5):
            r.take(4 * size, f"attribute {name}'s defaults")
        elif kind == 4:
            strings = r.unpack("I", "string count")
            for _ in range(strings):
                r.take(r.unpack("H", "a string"), "a string")
        else:
            raise Refused(f"attribute {name}: type {kind} is not read")
        attrs.append((name, size, kind))
    positions = []
    columns = [[] for _ in attrs]
    for i in range(n):
        x, y, z, _w = (r.unpack("f", f"point {i}") for _ in range(4))
        positions.append((x, y, z))
        for (name, size, kind), col in zip(attrs, columns):
            for _ in range(size):
                bits = r.unpack("I", f"point {i}")
                if kind in (1, 4):
                    col.append(float(struct.unpack("<i", struct.pack("<I", bits))[0]))
                else:
                    col.append(struct.unpack("<f", struct.pack("<I", bits))[0])
    points = Points(positions)
    for (name, size, _), col in zip(attrs, columns):
        points.add(name, size, col)
    points.trailing = data[r.pos:]
    return points


class Records:
    def __init__(self, b):
        self.b, self.pos = b, 0

    def next(self, what):
        start = self.pos
        if start + 4 > len(self.b):
            raise Refused(f"truncated at {start}: the file ends before {what}")
        ln = struct.unpack_from("<I", self.b, start)[0]
        end = start + 4 + ln
        if end > len(self.b):
            raise Refused(f"truncated at {start}: {what} needs {ln} bytes")
        body = self.b[start + 4:end]
        if end + 4 > len(self.b) or struct.unpack_from("<I", self.b, end)[0] != ln:
            raise Refused(f"{what}: the record's closing length marker does not match")
        self.pos = end + 4
        return body

    def i32(self, what):
        b = self.next(what)
        if len(b) < 4:
            raise Refused(f"{what}: a {len(b)}-byte record where an int was expected")
        return struct.unpack_from("<i", b, 0)[0]


def phantom_value(b, kind, real):
    size = [4, 1, 2, 4, 8, real, 4, 8][kind]
    if kind == 1:
        return float(struct.unpack_from("<b", b)[0])
    if kind == 2:
        return float(struct.unpack_from("<h", b)[0])
    if kind in (0, 3):
        return float(struct.unpack_from("<i", b)[0])
    if kind == 4:
        return float(struct.unpack_from("<q", b)[0])
    if size == 4:
        return struct.unpack_from("<f", b)[0]
    return struct.unpack_from("<d", b)[0]


def phantom_tags(body):
    return [body[i:i + 16].decode("utf-8", "replace").strip() for i in range(0, len(body), 16)]


def read_phantom(b):
    r = Records(b)
    first = r.next("the first record")
    real = len(first) - 16
    if real not in (4, 8):
        raise Refused(f"first record of {len(first)} bytes")
    ident = r.next("the file identifier").decode("utf-8", "replace").strip()
    if not ident.startswith("F"):
        raise Refused(f"'{ident}' is not a full dump")
    sizes = [4, 1, 2, 4, 8, real, 4, 8]
    header = []
    for kind, size in enumerate(sizes):
        n = r.i32("a header count")
        if n < 0:
            raise Refused(f"negative header count {n}")
        if n > 0:
            names = phantom_tags(r.next("header tags"))
            values = r.next("header values")
            if len(values) < n * size:
                raise Refused(f"{n} header values need {n * size} bytes")
            for k, name in enumerate(names[:n]):
                header.append((name, phantom_value(values[k * size:], kind, real)))

    def get(name):
        return next((v for t, v in header if t == name), None)

    hfact, mass_of_gas = get("hfact"), get("massoftype")
    if hfact is None:
        raise Refused("the header has no hfact")
    if mass_of_gas is None:
        raise Refused("the header has no massoftype")
    blocks = r.i32("the block count")
    if not 1 <= blocks <= 64:
        raise Refused(f"{blocks} blocks")
    layout = []
    for bk in range(blocks):
        rec = r.next(f"block {bk}'s sizes")
        if len(rec) < 40:
            raise Refused(f"block {bk}'s size record has {len(rec)} bytes")
        n = struct.unpack_from("<q", rec, 0)[0]
        counts = [max(0, struct.unpack_from("<i", rec, 8 + 4 * k)[0]) for k in range(8)]
        if not 0 <= n <= 1 << 31:
            raise Refused(f"block {bk}: {n} particles")
        layout.append((n, counts))
    arrays = []
    for bk, (n, counts) in enumerate(layout):
        for kind, count in enumerate(counts):
            for _ in range(count):
                tags = phantom_tags(r.next("an array tag"))
                tag = tags[0] if tags else ""
                data = r.next(f"array {tag}")
                if bk > 0:
                    continue
                size = sizes[kind]
                if len(data) < n * size:
                    raise Refused(f"array {tag}: {len(data)} bytes for {n} values of {size}")
                arrays.append((tag, [phantom_value(data[i * size:], kind, real) for i in range(n)]))
    n = layout[0][0]

    def column(name):
        return next((v for t, v in arrays if t == name), None)

    x, y, z, h = column("x"), column("y"), column("z"), column("h")
    if x is None or y is None or z is None or h is None:
        raise Refused("the dump lacks x, y, z or h")
    positions = [(f32(x[i]), f32(y[i]), f32(z[i])) for i in range(n)]
    points = Points(positions, [f32(2.0 * hh) for hh in h])
    points.add("mass", 1, [mass_of_gas] * n)
    points.add("density", 1, [mass_of_gas * (hfact / hh) ** 3 for hh in h])
    vx, vy, vz = column("vx"), column("vy"), column("vz")
    if vx is not None and vy is not None and vz is not None:
        points.add("velocity", 3, [c for i in range(n) for c in (vx[i], vy[i], vz[i])])
    for tag, v in arrays:
        if tag in ("x", "y", "z", "vx", "vy", "vz"):
            continue
        points.add("smoothing_length" if tag == "h" else tag, 1, v)
    points.trailing = b[r.pos:]
    return points


def validate(positions, support, fields):
    n = len(positions)
    if len(support) != n:
        raise Refused("positions and support radii differ in count")
    for name, v in fields:
        if len(v) != n:
            raise Refused(f"field '{name}' has {len(v)} values for {n} particles")
    for i, (p, h) in enumerate(zip(positions, support)):
        if not all(math.isfinite(c) for c in p):
            raise Refused(f"particle {i}: position not finite")
        if not (math.isfinite(h) and h > 0):
            raise Refused(f"particle {i}: support radius {h}")
    for name, v in fields:
        if not all(math.isfinite(x) for x in v):
            raise Refused(f"field '{name}' not finite")


def from_bytes_as(fmt, b, support_radius):
    """ParticleSet::from_bytes_as(format, ...) as the fuzz targets call it."""
    if fmt == "binary":
        set_ = from_binary(b)
    elif fmt in ("vtk", "bgeo", "phantom"):
        reader = {"vtk": read_vtk, "bgeo": read_bgeo, "phantom": read_phantom}[fmt]
        set_ = reader(b).into_set(support_radius)
    else:
        set_ = from_csv(b)
    positions, support, fields = set_
    if support_radius is not None:
        support = [f32(support_radius)] * len(positions)
    validate(positions, support, fields)
    return positions, support, fields


def close(a, b, rel=1e-6):
    return abs(a - b) <= rel * max(1.0, abs(b))


def expect_positions(got, want):
    assert len(got) == len(want), (len(got), len(want))
    for g, w in zip(got, want):
        assert all(close(a, f32(b)) for a, b in zip(g, w)), (g, w)


def expect_field(fields, name, want):
    d = dict(fields)
    assert name in d, f"no field {name}; have {[n for n, _ in fields]}"
    assert len(d[name]) == len(want) and all(close(a, f32(b)) for a, b in zip(d[name], want)), \
        (name, d[name], want)


def check_file(target, name, b):
    """Re-reads one seed as its fuzz target does; returns a one-line summary."""
    assert len(b) < MAX_SEED_BYTES, f"{target}/{name}: {len(b)} bytes"
    if target == "points":
        pts = parse_points(b)
        assert 3 <= len(pts) <= 6, len(pts)
        assert detect(b) == "csv"
        return f"{len(pts)} points"
    fmt = target
    assert detect(b) == fmt, f"{target}/{name} detected as {detect(b)}"
    results = {}
    for option in (None, 0.1):  # the two LoadOptions the fuzz targets try
        try:
            results[option] = from_bytes_as(fmt, b, option)
        except Refused as e:
            results[option] = e
    loaded = results[0.1]
    if isinstance(loaded, Refused):
        raise AssertionError(f"{target}/{name} refused: {loaded}")
    if fmt in ("vtk", "bgeo"):
        # No support radius in the file: refused without one, as designed.
        assert isinstance(results[None], Refused) and "support radius" in str(results[None]), results[None]
    else:
        if isinstance(results[None], Refused):
            raise AssertionError(f"{target}/{name} refused: {results[None]}")
        loaded = results[None]
    positions, support, fields = loaded
    names = [n for n, _ in fields]
    extra = ""
    if fmt == "csv":
        assert 3 <= len(positions) <= 6
        assert all(close(h, SUPPORT) for h in support)
        if name == "basic.csv":
            expect_positions(positions, P4)
            expect_field(fields, "density", DENSITY4)
            expect_field(fields, "mass", MASS4)
    elif fmt == "binary":
        expect_positions(positions, P4)
        assert all(close(h, SUPPORT) for h in support)
        if "density" in names:
            expect_field(fields, "density", DENSITY4)
    elif fmt == "vtk":
        expect_positions(positions, P4)
        expect_field(fields, "density", DENSITY4)
        expect_field(fields, "velocity.x", [v[0] for v in VELOCITY4])
        expect_field(fields, "velocity.z", [v[2] for v in VELOCITY4])
        expect_field(fields, "velocity", [math.sqrt(sum(c * c for c in v)) for v in VELOCITY4])
        if "id" in names:
            expect_field(fields, "id", ID4)
        extra = " keywords " + " ".join(read_vtk(b).seen)
    elif fmt == "bgeo":
        expect_positions(positions, P4)
        expect_field(fields, "density", DENSITY4)
        expect_field(fields, "velocity.y", [v[1] for v in VELOCITY4])
        extra = f" ({len(read_bgeo(b).trailing)} trailer bytes after the records)"
    elif fmt == "phantom":
        pos, _ = phantom_particles()
        expect_positions(positions, pos)
        assert all(close(h, 2 * PHANTOM_H) for h in support), support
        expect_field(fields, "mass", [PHANTOM_MASS] * 8)
        expect_field(fields, "density", [PHANTOM_MASS * (PHANTOM_HFACT / f32(PHANTOM_H)) ** 3] * 8)
        expect_field(fields, "smoothing_length", [PHANTOM_H] * 8)
        expect_field(fields, "u", [1.5] * 8)
        expect_field(fields, "iorig", list(range(1, 9)))
        assert "velocity" in names and "alpha" in names and "iphase" in names
        tail = read_phantom(b).trailing
        assert tail == b"", f"{len(tail)} bytes after the last record"
    return f"{len(positions)} particles, fields {names}{extra}"


def main(argv):
    check = "--check" in argv
    args = [a for a in argv if a != "--check"]
    if len(args) != 1 or args[0].startswith("-"):
        sys.stderr.write(__doc__)
        return 2
    outdir = args[0]
    failures = 0
    for target, make in SEEDS.items():
        d = os.path.join(outdir, target)
        os.makedirs(d, exist_ok=True)
        for name, data in make().items():
            path = os.path.join(d, name)
            with open(path, "wb") as f:
                f.write(data)
            line = f"{target}/{name}: {len(data)} bytes"
            if check:
                with open(path, "rb") as f:
                    back = f.read()
                try:
                    line += ": ok, " + check_file(target, name, back)
                except (AssertionError, Refused) as e:
                    failures += 1
                    line += f": FAILED: {type(e).__name__}: {e}"
            print(line)
    if failures:
        print(f"{failures} seed(s) failed the check", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
