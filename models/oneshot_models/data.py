"""Reader of `oneshot dataset segments` files (format OSSEGS01, see daemon/src/describe/dataset.rs)."""
import json
import numpy as np

MAGIC = b"OSSEGS01"


FIELDS_V1 = ["scales", "object", "source", "frame", "points", "purity", "class", "voxels"]
FIELDS = FIELDS_V1 + ["z_range"]


class Segments:
    """All arrays of one file. `voxels(idx)` unpacks occupancy grids to float32 (N, 1, nz, ny, nx);
    `z_range` (N, 2) is the lowest and highest z of each segment in the sensor frame (metres),
    None for files written before that field; `scale_inputs(idx, width)` is the `scales`
    input of a model of that width (3: extent; 5: extent, z_min, z_max)."""

    def __init__(self, path):
        raw = np.fromfile(path, dtype=np.uint8)
        if raw[:8].tobytes() != MAGIC:
            raise ValueError(f"{path}: not an OSSEGS01 file")
        hl = int(raw[8:12].view("<u4")[0])
        self.header = json.loads(raw[12:12 + hl].tobytes())
        g = self.header["grid"]
        self.shape = (g["nz"], g["ny"], g["nx"])
        self.voxel_m = g["voxel_m"]
        n = self.count = self.header["count"]
        fields = self.header.get("fields")
        if fields not in (FIELDS, FIELDS_V1):
            raise ValueError(f"{path}: unknown fields {fields}, expected {FIELDS} or {FIELDS_V1}")
        at = 12 + hl
        self.scales = raw[at:at + 12 * n].view("<f4").reshape(n, 3)
        at += 12 * n
        cols = {}
        for name, dt in [("object", "<u4"), ("source", "<u4"), ("frame", "<u4"),
                         ("points", "<u4"), ("purity", "<f4"), ("class", "<u4")]:
            cols[name] = raw[at:at + 4 * n].view(dt)
            at += 4 * n
        self.object, self.source, self.frame = cols["object"], cols["source"], cols["frame"]
        self.points, self.purity, self.cls = cols["points"], cols["purity"], cols["class"]
        cells = int(np.prod(self.shape))
        nb = (cells + 7) // 8
        self.bits = raw[at:at + nb * n].reshape(n, nb)
        at += nb * n
        self.z_range = None
        if fields == FIELDS:
            self.z_range = raw[at:at + 8 * n].view("<f4").reshape(n, 2)
            at += 8 * n
        if at != raw.size:
            raise ValueError(f"{path}: size {raw.size} does not match {n} segments with fields {fields}")
        self.cells = cells
        self.path = path

    def scale_inputs(self, idx, width=3):
        """float32 (len(idx), width): extent x, y, z, then (width 5) z_min, z_max."""
        if width == 3:
            return np.ascontiguousarray(self.scales[idx])
        if width != 5:
            raise ValueError(f"scales of width {width}: 3 or 5 only")
        if self.z_range is None:
            raise ValueError(f"{getattr(self, 'path', 'segments')}: no z_range field "
                             "(written before it existed): regenerate with `oneshot dataset segments`")
        return np.ascontiguousarray(np.concatenate([self.scales[idx], self.z_range[idx]], 1))

    def voxels(self, idx):
        b = np.unpackbits(self.bits[idx], axis=-1, bitorder="little")[..., :self.cells]
        return b.reshape((-1, 1) + self.shape).astype(np.float32)


def concat(paths):
    """Several segment files as one `Segments`: object ids and source indices offset per
    file so that files never share an object (each file holds its own worlds)."""
    parts = [Segments(p) for p in paths]
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    if any(p.shape != first.shape for p in parts):
        raise ValueError(f"{paths}: the files have different grids")
    out = object.__new__(Segments)
    out.header = {"grid": first.header["grid"], "count": sum(p.count for p in parts),
                  "sources": [s for p in parts for s in p.header["sources"]], "files": list(paths)}
    out.shape, out.voxel_m, out.cells, out.count = first.shape, first.voxel_m, first.cells, out.header["count"]
    obj_at, src_at, objs, srcs = 0, 0, [], []
    for p in parts:
        objs.append(p.object.astype(np.uint32) + obj_at)
        srcs.append(p.source.astype(np.uint32) + src_at)
        obj_at += int(p.object.max()) + 1 if p.count else 0
        src_at += len(p.header["sources"])
    out.object, out.source = np.concatenate(objs), np.concatenate(srcs)
    for name in ["scales", "frame", "points", "purity", "cls", "bits"]:
        setattr(out, name, np.concatenate([getattr(p, name) for p in parts]))
    out.z_range = None if any(p.z_range is None for p in parts) else np.concatenate([p.z_range for p in parts])
    out.path = ", ".join(str(p) for p in paths)
    return out


PATCH_MAGIC = b"OSPATCH1"


class Patches:
    """A patch sidecar (OSPATCH1, see daemon/src/describe/patch.rs) of a segment file:
    `in_view` (N,) bool, `boxes` (N, 4) f32, `index` (N,) row of each in-view segment in
    `rgb` (M, S, S, 3) uint8 (-1 when out of view)."""

    def __init__(self, path):
        raw = np.fromfile(path, dtype=np.uint8)
        if raw[:8].tobytes() != PATCH_MAGIC:
            raise ValueError(f"{path}: not an OSPATCH1 file")
        hl = int(raw[8:12].view("<u4")[0])
        self.header = json.loads(raw[12:12 + hl].tobytes())
        n, m, s = self.header["count"], self.header["in_view"], self.header["size"]
        self.count, self.size = n, s
        at = 12 + hl
        self.in_view = raw[at:at + n].astype(bool)
        at += n
        self.boxes = raw[at:at + 16 * n].view("<f4").reshape(n, 4)
        at += 16 * n
        if at + m * s * s * 3 != raw.size or int(self.in_view.sum()) != m:
            raise ValueError(f"{path}: size {raw.size} does not match {n} segments, {m} patches")
        self.rgb = raw[at:].reshape(m, s, s, 3)
        self.index = np.full(n, -1, np.int64)
        self.index[self.in_view] = np.arange(m)

    def chw(self, idx):
        """Float32 (B, 3, S, S) patches (0-255) of in-view segments `idx`."""
        return self.rgb[self.index[idx]].transpose(0, 3, 1, 2).astype(np.float32)
