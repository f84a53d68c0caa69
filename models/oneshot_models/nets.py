"""The descriptor networks. Inputs: `voxels` (B, 1, 16, 32, 32) occupancy (z, y, x) and
`scales` (B, 3) aligned extent in metres (`scale_dims` 3), or (B, 5) the extent then z_min, z_max
of the segment in the sensor frame (`scale_dims` 5, metadata `oneshot.scales`); output
`descriptor` (B, 64) (not normalised: compared by Euclidean distance)."""
import torch
from torch import nn
import torch.nn.functional as F

DESCRIPTOR_DIM = 64


SCALE_NAMES = {3: "extent_x,extent_y,extent_z", 5: "extent_x,extent_y,extent_z,z_min_m,z_max_m"}


class SegMapNet(nn.Module):
    """Paper-faithful SegMap CNN: Conv3d 32/64/64 (3x3x3), two max-pools, dense 512, 64-d."""

    model_id = "segmap-v1"
    scale_dims = 3
    # Exported with its 3-D convolutions as they are: folding them (graph.py) made it
    # slower (8 segments 69 -> 104 ms, one thread; models/segmap.md).
    fold_conv3d = False

    def __init__(self):
        super().__init__()
        self.c1 = nn.Conv3d(1, 32, 3, padding=1)
        self.c2 = nn.Conv3d(32, 64, 3, padding=1)
        self.c3 = nn.Conv3d(64, 64, 3, padding=1)
        self.fc1 = nn.Linear(64 * 4 * 8 * 8 + 3, 512)
        self.bn = nn.BatchNorm1d(512)
        self.fc2 = nn.Linear(512, DESCRIPTOR_DIM)

    def forward(self, voxels, scales):
        x = F.max_pool3d(F.relu(self.c1(voxels)), 2)
        x = F.relu(self.c2(x))
        x = F.max_pool3d(F.relu(self.c3(x)), 2)
        x = torch.cat([x.flatten(1), scales], 1)
        x = F.relu(self.bn(self.fc1(x)))
        return self.fc2(x)


class EdgeNet(nn.Module):
    """Edge CNN: two strided convolutions (8 and 16 ch, stride 2 each) take the grid to
    4x8x8, then Conv3d 24 and a max-pool (2x4x4x24), dense 256, 64-d. ~4 M multiply-adds
    (edge-v1 had 16/16/32: 0.35 ms per segment, over the 0.3 ms budget; edge-v3 is edge-v2 retrained on more worlds, longer)."""

    model_id = "edge-v3"
    scale_dims = 3
    channels = (8, 16, 24)
    # Exported with graph.conv3d_as_conv2d: 38 segments 9.0 -> 5.1 ms (models/edge.md, Graph pass).
    fold_conv3d = True

    def __init__(self):
        super().__init__()
        a, b, c = self.channels
        self.c1 = nn.Conv3d(1, a, 3, stride=2, padding=1)
        self.c2 = nn.Conv3d(a, b, 3, stride=2, padding=1)
        self.c3 = nn.Conv3d(b, c, 3, padding=1)
        self.fc1 = nn.Linear(c * 2 * 4 * 4 + self.scale_dims, 256)
        self.bn = nn.BatchNorm1d(256)
        self.fc2 = nn.Linear(256, DESCRIPTOR_DIM)

    def forward(self, voxels, scales):
        x = F.relu(self.c1(voxels))
        x = F.relu(self.c2(x))
        x = F.max_pool3d(F.relu(self.c3(x)), 2)
        x = torch.cat([x.flatten(1), scales], 1)
        x = F.relu(self.bn(self.fc1(x)))
        return self.fc2(x)


class EdgeHeightNet(EdgeNet):
    """EdgeNet with the segment's height relative to the sensor as input: `scales` of width 5
    (extent x, y, z, then z_min, z_max in the sensor frame, metres), which the voxelizer's
    centring removes from the grid; the same trunk and cost otherwise (issue #4)."""

    model_id = "edge-v4"
    scale_dims = 5
    # models/edge.onnx (the default) since edge-v4 replaced edge-v3 (models/edge-v3.onnx).


class EdgeHeightWideNet(EdgeHeightNet):
    """EdgeHeightNet with a wider trunk, 12/24/32 channels (affordable since the fold)."""

    channels = (12, 24, 32)


ARCHS = {"segmap": SegMapNet, "edge": EdgeNet, "edge-height": EdgeHeightNet,
         "edge-height-wide": EdgeHeightWideNet}
