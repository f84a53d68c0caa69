"""Reader of `oneshot dataset segments` files (format OSSEGS01, see daemon/src/describe/dataset.rs)."""
import json
import numpy as np

MAGIC = b"OSSEGS01"


class Segments:
    """All arrays of one file. `voxels(idx)` unpacks occupancy grids to float32 (N, 1, nz, ny, nx)."""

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
        if at + nb * n != raw.size:
            raise ValueError(f"{path}: size {raw.size} does not match {n} segments")
        self.cells = cells

    def voxels(self, idx):
        b = np.unpackbits(self.bits[idx], axis=-1, bitorder="little")[..., :self.cells]
        return b.reshape((-1, 1) + self.shape).astype(np.float32)
