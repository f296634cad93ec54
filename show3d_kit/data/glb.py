"""Binary glTF (GLB) meshes: the object surfaces that define the target.

The official meshes (docs/format.md "A mirror on disk") hold one mesh whose ``POSITION`` attribute is in
millimetres, in the object frame. The reader returns the vertices exactly as
stored (float32 widened to float64), every primitive of every mesh
concatenated, and the triangle indices. Node transforms are not applied: the
official files carry none, and the label rule uses the raw ``POSITION`` values;
a file with a node transform is refused rather than silently mis-read.

The writer makes the same kind of file (used by the synthetic mirror).
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from show3d_kit import strict_json
from show3d_kit.atomic import atomic_path
from show3d_kit.errors import KitError

_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942
_COMPONENTS = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_TYPE_SIZE = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh in the object frame, millimetres."""

    vertices_mm: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64


def _non_negative_int(value: object, what: str, index: int, path: Path) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise KitError(
            f"corrupt GLB: accessor {index}'s {what} is {value!r}, expected an integer >= 0",
            path=path,
        )
    return value


def _accessor(doc: dict, binary: bytes, index: int, path: Path) -> np.ndarray:
    """Accessor ``index`` as an array; its count and offsets are checked against its buffer
    view and the view against the binary chunk (a count of 0, a negative one or one that
    reads past either is refused, never read as "the rest of the buffer")."""
    try:
        acc = doc["accessors"][index]
        view = doc["bufferViews"][acc["bufferView"]]
        dtype = np.dtype(_COMPONENTS[acc["componentType"]])
        width = _TYPE_SIZE[acc["type"]]
        count = acc["count"]
    except (KeyError, IndexError, TypeError) as err:
        raise KitError(f"corrupt GLB: accessor {index} is malformed ({err!r})", path=path) from None
    count = _non_negative_int(count, "count", index, path)
    if count == 0:
        raise KitError(f"corrupt GLB: accessor {index} holds no elements (count 0)", path=path)
    if view.get("byteStride") not in (None, dtype.itemsize * width):
        raise KitError(f"corrupt GLB: accessor {index} uses an interleaved buffer view", path=path)
    view_start = _non_negative_int(view.get("byteOffset", 0), "view's byteOffset", index, path)
    view_len = _non_negative_int(view.get("byteLength"), "view's byteLength", index, path)
    offset = _non_negative_int(acc.get("byteOffset", 0), "byteOffset", index, path)
    nbytes = count * width * dtype.itemsize
    if offset + nbytes > view_len:
        raise KitError(
            f"corrupt GLB: accessor {index} (count {count}) needs {offset + nbytes} bytes of "
            f"its buffer view, which holds {view_len}",
            path=path,
        )
    if view_start + view_len > len(binary):
        raise KitError(
            f"corrupt GLB: accessor {index}'s buffer view ends at byte {view_start + view_len}, "
            f"past the binary chunk's {len(binary)}",
            path=path,
        )
    arr = np.frombuffer(
        binary, dtype=dtype.newbyteorder("<"), count=count * width, offset=view_start + offset
    )
    return arr.reshape(count, width) if width > 1 else arr


def read_glb(path: str | Path) -> Mesh:
    """Read a GLB mesh; a corrupt or unsupported file gives one clear :class:`KitError`."""
    path = Path(path)
    if not path.is_file():
        raise KitError("object mesh not found", path=path)
    data = path.read_bytes()
    if len(data) < 20 or data[:4] != _MAGIC:
        raise KitError("corrupt GLB: no glTF header", path=path)
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2 or length > len(data):
        raise KitError(
            f"corrupt GLB: version {version}, declared length {length}, file {len(data)} bytes",
            path=path,
        )
    doc: dict | None = None
    binary = b""
    offset = 12
    while offset + 8 <= length:
        chunk_len, chunk_type = struct.unpack_from("<II", data, offset)
        body = data[offset + 8 : offset + 8 + chunk_len]
        if len(body) != chunk_len:
            raise KitError("corrupt GLB: truncated chunk", path=path)
        if chunk_type == _CHUNK_JSON:
            try:
                doc = json.loads(body.decode("utf-8"))
            except (ValueError, RecursionError) as err:  # not UTF-8, not JSON, too many digits
                raise KitError(
                    f"corrupt GLB: JSON chunk does not parse ({err})", path=path
                ) from None
        elif chunk_type == _CHUNK_BIN:
            binary = body
        offset += 8 + chunk_len
    if doc is None or not doc.get("meshes"):
        raise KitError("corrupt GLB: no mesh", path=path)
    for node in doc.get("nodes", []):
        if any(k in node for k in ("matrix", "translation", "rotation", "scale")):
            raise KitError(
                "unsupported GLB: node transforms are not applied by the label rule", path=path
            )
    try:
        verts, faces = _primitives(doc, binary, path)
    except (KeyError, IndexError, TypeError, AttributeError, ValueError) as err:
        # a JSON chunk of the wrong structure (e.g. a list where an object belongs)
        raise KitError(f"corrupt GLB: malformed mesh description ({err!r})", path=path) from None
    if not verts:
        raise KitError("corrupt GLB: no primitive with vertices", path=path)
    vertices = np.concatenate(verts)
    if not np.isfinite(vertices).all():
        raise KitError("corrupt GLB: non-finite vertex", path=path)
    return Mesh(vertices_mm=vertices, faces=np.concatenate(faces))


def _primitives(doc: dict, binary: bytes, path: Path) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Every primitive's vertices (mm) and triangles, the triangles offset into one vertex list."""
    verts: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    base = 0
    for mesh in doc["meshes"]:
        for prim in mesh.get("primitives", []):
            if "POSITION" not in prim.get("attributes", {}):
                raise KitError("corrupt GLB: a primitive has no POSITION", path=path)
            v = _accessor(doc, binary, prim["attributes"]["POSITION"], path).astype(np.float64)
            if v.ndim != 2 or v.shape[1] != 3:
                raise KitError("corrupt GLB: POSITION is not VEC3", path=path)
            if "indices" in prim:
                f = _accessor(doc, binary, prim["indices"], path).astype(np.int64).reshape(-1, 3)
            else:
                f = np.arange(len(v), dtype=np.int64).reshape(-1, 3)
            if f.size and (f.min() < 0 or f.max() >= len(v)):
                raise KitError("corrupt GLB: a triangle index is out of range", path=path)
            verts.append(v)
            faces.append(f + base)
            base += len(v)
    return verts, faces


def write_glb(path: str | Path, vertices_mm: np.ndarray, faces: np.ndarray) -> None:
    """Write one mesh (float32 POSITION in mm, uint32 indices) as a GLB file, atomically."""
    v = np.ascontiguousarray(vertices_mm, dtype="<f4")
    f = np.ascontiguousarray(faces, dtype="<u4").reshape(-1)
    ib, vb = f.tobytes(), v.tobytes()
    doc = {
        "asset": {"version": "2.0", "generator": "show3d-kit"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "world", "children": [1]}, {"name": "geometry_0", "mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 1}, "indices": 0, "mode": 4}]}],
        "accessors": [
            {
                "bufferView": 0,
                "componentType": 5125,
                "count": int(f.size),
                "type": "SCALAR",
                "max": [int(f.max())],
                "min": [int(f.min())],
            },
            {
                "bufferView": 1,
                "componentType": 5126,
                "count": int(len(v)),
                "type": "VEC3",
                "max": v.max(0).tolist(),
                "min": v.min(0).tolist(),
            },
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(ib)},
            {"buffer": 0, "byteOffset": len(ib), "byteLength": len(vb)},
        ],
        "buffers": [{"byteLength": len(ib) + len(vb)}],
    }
    js = strict_json.dumps(doc, separators=(",", ":"), indent=None).encode()
    js += b" " * (-len(js) % 4)
    bin_ = ib + vb
    bin_ += b"\0" * (-len(bin_) % 4)
    total = 12 + 8 + len(js) + 8 + len(bin_)
    blob = (
        struct.pack("<4sII", _MAGIC, 2, total)
        + struct.pack("<II", len(js), _CHUNK_JSON)
        + js
        + struct.pack("<II", len(bin_), _CHUNK_BIN)
        + bin_
    )
    with atomic_path(path) as tmp:
        tmp.write_bytes(blob)
