"""Is a cloud or mesh file whole? Header counts and sizes checked against what was read.

Open3D reads a truncated PLY or PCD without failing (a message from its PLY reader, and fewer
points), so a file cut short would plan a path over part of the part and report success. These
checks compare each format's own counts (PLY ``element`` lines, PCD ``POINTS``, binary STL's
triangle count) and byte sizes with the file, and refuse what does not add up.

OBJ has no counts of its own; a cut that lands between two lines cannot be told from a whole file.
What can be told is refused: a last line cut short, a face naming a vertex that is not there.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from paintopt.exceptions import ScanError

_PLY_SIZES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
    "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8,
}
_HEADER_LIMIT = 1 << 16


@dataclass
class PlyElement:
    name: str
    count: int
    sizes: list[int] = field(default_factory=list)  # scalar property sizes [bytes]
    has_list: bool = False


@dataclass
class PlyHeader:
    fmt: str
    length: int  # bytes up to and including end_header's newline
    elements: list[PlyElement]

    def count(self, name: str) -> int | None:
        return next((e.count for e in self.elements if e.name == name), None)


def _bad(path: Path, why: str, stage: str) -> ScanError:
    return ScanError(f"{path}: {why}", stage=stage)


def read_ply_header(path: Path, *, stage: str = "load") -> PlyHeader:
    """Parse a PLY header; ScanError if it is missing or malformed."""
    head = path.read_bytes()[:_HEADER_LIMIT] if path.stat().st_size < 1 << 20 else _read_head(path)
    if not head.startswith(b"ply"):
        raise _bad(path, "not a PLY file (it must start with 'ply')", stage)
    end = head.find(b"end_header")
    if end < 0:
        raise _bad(path, "PLY header has no end_header (file truncated or corrupt)", stage)
    nl = head.find(b"\n", end)
    if nl < 0:
        raise _bad(path, "PLY header is cut after end_header (file truncated)", stage)
    fmt = ""
    elements: list[PlyElement] = []
    for line in head[:end].decode("ascii", errors="replace").splitlines():
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "format" and len(tok) >= 2:
            fmt = tok[1]
        elif tok[0] == "element" and len(tok) == 3:
            try:
                elements.append(PlyElement(tok[1], int(tok[2])))
            except ValueError:
                raise _bad(path, f"PLY header: bad element line {line!r}", stage) from None
            if elements[-1].count < 0:
                raise _bad(path, f"PLY header: negative count in {line!r}", stage)
        elif tok[0] == "property" and elements:
            if len(tok) >= 2 and tok[1] == "list":
                elements[-1].has_list = True
            elif len(tok) >= 3:
                if tok[1] not in _PLY_SIZES:
                    raise _bad(path, f"PLY header: unknown property type {tok[1]!r}", stage)
                elements[-1].sizes.append(_PLY_SIZES[tok[1]])
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise _bad(path, f"PLY header: unknown format {fmt!r}", stage)
    return PlyHeader(fmt=fmt, length=nl + 1, elements=elements)


def _read_head(path: Path) -> bytes:
    with path.open("rb") as f:
        return f.read(_HEADER_LIMIT)


def check_ply(path: Path, *, n_vertices: int, n_faces: int | None = None, stage: str = "load") -> None:
    """A PLY file whose reader returned ``n_vertices`` points (and ``n_faces`` triangles) is whole."""
    h = read_ply_header(path, stage=stage)
    size = path.stat().st_size
    if h.fmt != "ascii":
        # scalar-only elements before the first list element have a fixed size: the file must hold them
        need = h.length
        for e in h.elements:
            if e.has_list:
                need += e.count * 2  # at least a count byte and one item each
                break
            need += e.count * sum(e.sizes)
        if size < need:
            raise _bad(path, f"file truncated: its header needs at least {need:,} bytes, the file has {size:,}", stage)
    want = h.count("vertex")
    if h.fmt == "ascii":
        need = sum(e.count for e in h.elements)
        lines = _count_lines(path, h.length)
        if lines < need:
            raise _bad(path, f"file truncated: its header says {need:,} lines of data, it holds {lines:,}", stage)
    if want is not None and n_vertices != want:
        raise _bad(path, f"file truncated or corrupt: its header says {want:,} vertices, {n_vertices:,} could be read",
                   stage)
    faces = h.count("face")
    if n_faces is not None and faces is not None and n_faces < faces:
        raise _bad(
            path, f"file truncated or corrupt: its header says {faces:,} faces, {n_faces:,} could be read", stage
        )


def check_pcd(path: Path, *, n_points: int, stage: str = "load") -> None:
    """A PCD file whose reader returned ``n_points`` points is whole."""
    head = _read_head(path)
    fields: dict[str, list[str]] = {}
    data_at = -1
    pos = 0
    for raw in head.split(b"\n"):
        line = raw.decode("ascii", errors="replace").strip()
        pos += len(raw) + 1
        if not line or line.startswith("#"):
            continue
        tok = line.split()
        fields[tok[0].upper()] = tok[1:]
        if tok[0].upper() == "DATA":
            data_at = pos
            break
    if data_at < 0 or "POINTS" not in fields and "WIDTH" not in fields:
        raise _bad(path, "PCD header incomplete (no DATA line): file truncated or not a PCD file", stage)
    try:
        want = (
            int(fields["POINTS"][0])
            if "POINTS" in fields
            else int(fields["WIDTH"][0]) * int(fields.get("HEIGHT", ["1"])[0])
        )
    except (ValueError, IndexError):
        raise _bad(path, "PCD header: bad POINTS/WIDTH/HEIGHT", stage) from None
    kind = (fields.get("DATA") or ["?"])[0].lower()
    if kind == "binary":
        try:
            stride = sum(
                int(s) * int(c)
                for s, c in zip(fields["SIZE"], fields.get("COUNT", ["1"] * len(fields["SIZE"])), strict=False)
            )
        except (KeyError, ValueError):
            raise _bad(path, "PCD header: bad SIZE/COUNT", stage) from None
        need = data_at + want * stride
        size = path.stat().st_size
        if size < need:
            raise _bad(path, f"file truncated: its header says {want:,} points ({need:,} bytes), the file has {size:,}",
                       stage)
    elif kind == "ascii":
        # Open3D fills the points an ASCII file lacks with zeros: count the data lines
        lines = _count_lines(path, data_at)
        if lines < want:
            raise _bad(
                path, f"file truncated: its header says {want:,} points, it holds {lines:,} lines of data", stage
            )
    # Open3D drops nothing here (NaN points are kept), so the counts must agree
    if n_points != want:
        raise _bad(
            path, f"file truncated or corrupt: its header says {want:,} points, {n_points:,} could be read", stage
        )


def check_cloud(path: Path, *, n_points: int, stage: str = "load") -> None:
    """A PLY or PCD cloud whose reader returned ``n_points`` points is whole (other formats: no check)."""
    ext = path.suffix.lower()
    if ext == ".ply":
        check_ply(path, n_vertices=n_points, stage=stage)
    elif ext == ".pcd":
        check_pcd(path, n_points=n_points, stage=stage)


def check_stl(path: Path, *, n_triangles: int, stage: str = "part") -> None:
    """An STL file whose reader returned ``n_triangles`` triangles is whole."""
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(84)
    if len(head) >= 84:
        count = int.from_bytes(head[80:84], "little")
        if size == 84 + 50 * count:
            return  # binary, exactly as long as its count says
    if head[:5].lower() == b"solid" and b"\0" not in head:
        tail = _tail(path, 512).decode("ascii", errors="replace").strip().splitlines()
        if not tail or not tail[-1].strip().lower().startswith("endsolid"):
            raise _bad(path, "ASCII STL does not end with 'endsolid': file truncated", stage)
        return
    if len(head) < 84:
        raise _bad(path, f"file truncated: {size} bytes is shorter than an STL header", stage)
    count = int.from_bytes(head[80:84], "little")
    raise _bad(path, f"binary STL truncated or corrupt: its header says {count:,} triangles "
               f"({84 + 50 * count:,} bytes), the file has {size:,}", stage)


_OBJ_V = re.compile(rb"^v\s+(\S+)\s+(\S+)\s+(\S+)")


def check_obj(path: Path, *, stage: str = "part") -> None:
    """An OBJ file: its last line is whole, and faces name only vertices that exist (the reader
    may merge or drop vertices, so its count is not compared)."""
    data = path.read_bytes()
    lines = data.splitlines()
    last = next((ln.strip() for ln in reversed(lines) if ln.strip()), b"")
    n_v = sum(1 for ln in lines if ln.startswith(b"v ") or ln.startswith(b"v\t"))
    if last.startswith(b"v ") or last.startswith(b"v\t"):
        parts = last.split()
        try:
            [float(x) for x in parts[1:4]]
            ok = len(parts) >= 4
        except ValueError:
            ok = False
        if not ok:
            raise _bad(
                path, f"the last line is cut short ({last[:40].decode(errors='replace')!r}): file truncated", stage
            )
    max_index = 0
    for ln in lines:
        if ln.startswith(b"f ") or ln.startswith(b"f\t"):
            idx = [t.split(b"/")[0] for t in ln.split()[1:]]
            if len(idx) < 3:
                raise _bad(path, f"a face with fewer than 3 vertices ({ln[:40].decode(errors='replace')!r}): "
                           "file truncated or corrupt", stage)
            try:
                vals = [int(i) for i in idx]
            except ValueError:
                raise _bad(
                    path, f"a face with a bad vertex index ({ln[:40].decode(errors='replace')!r})", stage
                ) from None
            max_index = max(max_index, *(v for v in vals if v > 0), 0)
    if max_index > n_v:
        raise _bad(
            path,
            f"a face names vertex {max_index:,} but the file has {n_v:,} vertices: file truncated or corrupt",
            stage,
        )


def _tail(path: Path, n: int) -> bytes:
    with path.open("rb") as f:
        f.seek(0, 2)
        size = f.tell()
        f.seek(max(0, size - n))
        return f.read()


def _count_lines(path: Path, start: int) -> int:
    """Non-empty lines from byte ``start`` to the end."""
    n = 0
    with path.open("rb") as f:
        f.seek(start)
        for line in f:
            n += bool(line.strip())
    return n
