"""oneshot frame contract, version 1: the Python (ctypes) view of drivers/frames/src/lib.rs.

Use with the PyPI package ``iceoryx2==0.10.0``: each structure's ``type_name()`` is the
name the Rust daemon registers, so a Python driver opens the same service, e.g.::

    import iceoryx2 as iox2
    from oneshot_frames import LidarScanV1
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    service = (node.service_builder(iox2.ServiceName.new("oneshot/lidar/points"))
               .publish_subscribe(LidarScanV1).open_or_create())

The tests of drivers/frames run ``python3 oneshot_frames.py --layout`` and compare every
offset and size with the Rust definitions.
"""

import ctypes
import json
import sys

LIDAR_MAX_POINTS = 131072
CAMERA_MAX_BYTES = 1920 * 1200 * 3
STATUS_MESSAGE_BYTES = 128
POSE_STAGES = 8
DRIVER_NAME_BYTES = 32
DRIVER_KINDS = 8
DRIVER_KIND_NAME_BYTES = 24
DRIVER_WARNING_BYTES = 128
DRIVER_STARTING, DRIVER_RUNNING, DRIVER_REOPENING, DRIVER_STOPPED = 0, 1, 2, 3

LAYOUT_RING_COLUMN = 1
LAYOUT_TIME_OFFSET = 2

SENSOR_UNKNOWN, SENSOR_VLP16, SENSOR_HDL32, SENSOR_HDL64 = 0, 1, 2, 3
SENSOR_OS0_32, SENSOR_OS1_64, SENSOR_OS1_128, SENSOR_CUSTOM = 4, 5, 6, 255

PIXEL_RGB8, PIXEL_BGR8, PIXEL_MONO8 = 1, 2, 3

POSE_LOCALIZED, POSE_NOT_LOCALIZED, POSE_NO_SEGMENTS, POSE_REJECTED = 0, 1, 2, 3

# Indices of PoseV1.stage_us (microseconds per stage).
STAGE_SEGMENT, STAGE_DESCRIBE, STAGE_MATCH, STAGE_VERIFY = 0, 1, 2, 3
STAGE_POSE, STAGE_REFINE, STAGE_TOTAL = 4, 5, 6
# The fused LiDAR-vision description (part of DESCRIBE); 0 when no camera image was used.
STAGE_FUSED = 7

SERVICE_LIDAR_POINTS = "lidar/points"
SERVICE_CAMERA_IMAGE = "camera/image"
SERVICE_LOCALIZATION_POSE = "localization/pose"
SERVICE_LOCALIZATION_STATUS = "localization/status"
EVENT_SUFFIX = "/event"


class LidarPointV1(ctypes.Structure):
    _fields_ = [
        ("x", ctypes.c_float),
        ("y", ctypes.c_float),
        ("z", ctypes.c_float),
        ("intensity", ctypes.c_float),
        ("ring", ctypes.c_uint16),
        ("column", ctypes.c_uint16),
        ("time_offset_ns", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "oneshot::LidarPointV1"


class LidarScanV1(ctypes.Structure):
    _fields_ = [
        ("sequence", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("sensor_id", ctypes.c_uint32),
        ("sensor_model", ctypes.c_uint32),
        ("point_count", ctypes.c_uint32),
        ("rings", ctypes.c_uint16),
        ("columns", ctypes.c_uint16),
        ("layout", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("points", LidarPointV1 * LIDAR_MAX_POINTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "oneshot::LidarScanV1"


class CameraImageV1(ctypes.Structure):
    _fields_ = [
        ("sequence", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("camera_id", ctypes.c_uint32),
        ("format", ctypes.c_uint32),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("stride_bytes", ctypes.c_uint32),
        ("calibration_id", ctypes.c_uint32),
        ("data_bytes", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("pixels", ctypes.c_uint8 * CAMERA_MAX_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "oneshot::CameraImageV1"


class PoseV1(ctypes.Structure):
    _fields_ = [
        ("source_sequence", ctypes.c_uint64),
        ("source_stamp_ns", ctypes.c_uint64),
        ("publish_stamp_ns", ctypes.c_uint64),
        ("t_map_sensor", ctypes.c_double * 16),
        ("covariance", ctypes.c_double * 36),
        ("confidence", ctypes.c_double),
        ("status", ctypes.c_uint32),
        ("segments", ctypes.c_uint32),
        ("matches", ctypes.c_uint32),
        ("clique_size", ctypes.c_uint32),
        ("stage_us", ctypes.c_uint32 * POSE_STAGES),
    ]

    @staticmethod
    def type_name() -> str:
        return "oneshot::PoseV1"


class StatusV1(ctypes.Structure):
    _fields_ = [
        ("stamp_ns", ctypes.c_uint64),
        ("scans_received", ctypes.c_uint64),
        ("scans_localized", ctypes.c_uint64),
        ("scans_rejected", ctypes.c_uint64),
        ("scans_dropped", ctypes.c_uint64),
        ("state", ctypes.c_uint32),
        ("last_error_code", ctypes.c_uint32),
        ("map_segments", ctypes.c_uint64),
        ("message", ctypes.c_char * STATUS_MESSAGE_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "oneshot::StatusV1"


class DriverStatusV1(ctypes.Structure):
    """Published by every driver on ``drivers/<driver>/status`` (about 1 Hz and at stop)."""
    _fields_ = [
        ("stamp_ns", ctypes.c_uint64),
        ("started_ns", ctypes.c_uint64),
        ("packets", ctypes.c_uint64),
        ("frames", ctypes.c_uint64),
        ("dropped", ctypes.c_uint64),
        ("malformed", ctypes.c_uint64),
        ("skipped", ctypes.c_uint64),
        ("sensor_id", ctypes.c_uint32),
        ("state", ctypes.c_uint32),
        ("driver", ctypes.c_char * DRIVER_NAME_BYTES),
        ("kind_count", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("kind_counts", ctypes.c_uint64 * DRIVER_KINDS),
        ("kind_names", (ctypes.c_char * DRIVER_KIND_NAME_BYTES) * DRIVER_KINDS),
        ("last_warning", ctypes.c_char * DRIVER_WARNING_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "oneshot::DriverStatusV1"


TYPES = [LidarPointV1, LidarScanV1, CameraImageV1, PoseV1, StatusV1, DriverStatusV1]


def layout() -> dict:
    """Offsets and sizes of every field, and size and alignment of every type."""
    return {
        "fields": [[t.__name__, name, getattr(t, name).offset, getattr(t, name).size]
                   for t in TYPES for name, _ in t._fields_],
        "types": [[t.__name__, ctypes.sizeof(t), ctypes.alignment(t)] for t in TYPES],
        "type_names": {t.__name__: t.type_name() for t in TYPES},
    }


if __name__ == "__main__":
    if sys.argv[1:] == ["--layout"]:
        print(json.dumps(layout()))
    else:
        print(__doc__)
