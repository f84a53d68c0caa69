/* oneshot frame contract, version 1: the C view of drivers/frames/src/lib.rs.
 *
 * Every struct travels through iceoryx2 shared memory as is: fixed size, no pointers,
 * little-endian, natural alignment (no packing pragmas). Open the services with the
 * iceoryx2 C or C++ bindings using the type names below, e.g. in C++:
 *   node.service_builder("oneshot/lidar/points").publish_subscribe<oneshot_LidarScanV1>()
 * with the type name set to ONESHOT_LIDAR_SCAN_V1_TYPE_NAME (iceoryx2 C++:
 * `static constexpr const char* IOX2_TYPE_NAME = ...` inside the struct).
 * The tests of drivers/frames compile this header and compare every offset and size.
 */
#ifndef ONESHOT_FRAMES_H
#define ONESHOT_FRAMES_H

#include <stdint.h>

#define ONESHOT_LIDAR_MAX_POINTS 131072u
#define ONESHOT_CAMERA_MAX_BYTES (1920u * 1200u * 3u)
#define ONESHOT_STATUS_MESSAGE_BYTES 128u
#define ONESHOT_POSE_STAGES 8u

#define ONESHOT_LIDAR_POINT_V1_TYPE_NAME "oneshot::LidarPointV1"
#define ONESHOT_LIDAR_SCAN_V1_TYPE_NAME "oneshot::LidarScanV1"
#define ONESHOT_CAMERA_IMAGE_V1_TYPE_NAME "oneshot::CameraImageV1"
#define ONESHOT_POSE_V1_TYPE_NAME "oneshot::PoseV1"
#define ONESHOT_STATUS_V1_TYPE_NAME "oneshot::StatusV1"

/* Service names, after the configured prefix (default "oneshot/"); each has an event
 * service of the same name + "/event" that the publisher notifies after each send. */
#define ONESHOT_SERVICE_LIDAR_POINTS "lidar/points"
#define ONESHOT_SERVICE_CAMERA_IMAGE "camera/image"
#define ONESHOT_SERVICE_LOCALIZATION_POSE "localization/pose"
#define ONESHOT_SERVICE_LOCALIZATION_STATUS "localization/status"
#define ONESHOT_EVENT_SUFFIX "/event"

/* layout bits */
#define ONESHOT_LAYOUT_RING_COLUMN 1u
#define ONESHOT_LAYOUT_TIME_OFFSET 2u

/* sensor_model */
enum oneshot_sensor_model {
    ONESHOT_SENSOR_UNKNOWN = 0,
    ONESHOT_SENSOR_VLP16 = 1,
    ONESHOT_SENSOR_HDL32 = 2,
    ONESHOT_SENSOR_HDL64 = 3,
    ONESHOT_SENSOR_OS0_32 = 4,
    ONESHOT_SENSOR_OS1_64 = 5,
    ONESHOT_SENSOR_OS1_128 = 6,
    ONESHOT_SENSOR_CUSTOM = 255
};

typedef struct oneshot_LidarPointV1 {
    float x, y, z;           /* metres, sensor frame: x forward, y left, z up */
    float intensity;
    uint16_t ring;           /* row of the range image, 0 = highest beam */
    uint16_t column;         /* azimuth column */
    uint32_t time_offset_ns; /* after stamp_ns */
} oneshot_LidarPointV1;     /* 24 bytes */

typedef struct oneshot_LidarScanV1 {
    uint64_t sequence;
    uint64_t stamp_ns;       /* first return, ns since the Unix epoch */
    uint32_t sensor_id;
    uint32_t sensor_model;   /* enum oneshot_sensor_model */
    uint32_t point_count;    /* valid points */
    uint16_t rings;
    uint16_t columns;
    uint32_t layout;         /* ONESHOT_LAYOUT_* bits */
    uint32_t reserved;
    oneshot_LidarPointV1 points[ONESHOT_LIDAR_MAX_POINTS];
} oneshot_LidarScanV1;

#define ONESHOT_PIXEL_RGB8 1u
#define ONESHOT_PIXEL_BGR8 2u
#define ONESHOT_PIXEL_MONO8 3u

typedef struct oneshot_CameraImageV1 {
    uint64_t sequence;
    uint64_t stamp_ns;
    uint32_t camera_id;
    uint32_t format;         /* ONESHOT_PIXEL_* */
    uint32_t width;
    uint32_t height;
    uint32_t stride_bytes;
    uint32_t calibration_id;
    uint32_t data_bytes;     /* stride_bytes * height */
    uint32_t reserved;
    uint8_t pixels[ONESHOT_CAMERA_MAX_BYTES];
} oneshot_CameraImageV1;

enum oneshot_pose_status {
    ONESHOT_POSE_LOCALIZED = 0,
    ONESHOT_POSE_NOT_LOCALIZED = 1,
    ONESHOT_POSE_NO_SEGMENTS = 2,
    ONESHOT_POSE_REJECTED = 3
};

/* stage_us indices */
enum oneshot_stage {
    ONESHOT_STAGE_SEGMENT = 0,
    ONESHOT_STAGE_DESCRIBE = 1,
    ONESHOT_STAGE_MATCH = 2,
    ONESHOT_STAGE_VERIFY = 3,
    ONESHOT_STAGE_POSE = 4,
    ONESHOT_STAGE_REFINE = 5,
    ONESHOT_STAGE_TOTAL = 6,
    ONESHOT_STAGE_FUSED = 7   /* fused LiDAR-vision description (part of DESCRIBE); 0: no camera image used */
};

typedef struct oneshot_PoseV1 {
    uint64_t source_sequence;
    uint64_t source_stamp_ns;
    uint64_t publish_stamp_ns;
    double t_map_sensor[16];  /* T_map_sensor, 4x4 row-major */
    double covariance[36];    /* 6x6 row-major, (x, y, z, roll, pitch, yaw) */
    double confidence;        /* 0..1 */
    uint32_t status;          /* enum oneshot_pose_status */
    uint32_t segments;
    uint32_t matches;
    uint32_t clique_size;
    uint32_t stage_us[ONESHOT_POSE_STAGES];
} oneshot_PoseV1;

enum oneshot_daemon_state {
    ONESHOT_STATE_STARTING = 0,
    ONESHOT_STATE_READY = 1,
    ONESHOT_STATE_LOCALIZING = 2,
    ONESHOT_STATE_SENSOR_TIMEOUT = 3,
    ONESHOT_STATE_ERROR = 4,
    ONESHOT_STATE_STOPPING = 5
};

typedef struct oneshot_StatusV1 {
    uint64_t stamp_ns;
    uint64_t scans_received;
    uint64_t scans_localized;
    uint64_t scans_rejected;
    uint64_t scans_dropped;
    uint32_t state;           /* enum oneshot_daemon_state */
    uint32_t last_error_code;
    uint64_t map_segments;
    char message[ONESHOT_STATUS_MESSAGE_BYTES]; /* NUL-terminated UTF-8 */
} oneshot_StatusV1;

/* Driver status, on "drivers/<driver>/status", type name "oneshot::DriverStatusV1". */
#define ONESHOT_DRIVER_NAME_BYTES 32
#define ONESHOT_DRIVER_KINDS 8
#define ONESHOT_DRIVER_KIND_NAME_BYTES 24
#define ONESHOT_DRIVER_WARNING_BYTES 128

enum oneshot_driver_state {
    ONESHOT_DRIVER_STARTING = 0,
    ONESHOT_DRIVER_RUNNING = 1,
    ONESHOT_DRIVER_REOPENING = 2,
    ONESHOT_DRIVER_STOPPED = 3
};

typedef struct oneshot_DriverStatusV1 {
    uint64_t stamp_ns;
    uint64_t started_ns;
    uint64_t packets;
    uint64_t frames;
    uint64_t dropped;
    uint64_t malformed;
    uint64_t skipped;
    uint32_t sensor_id;
    uint32_t state;           /* enum oneshot_driver_state */
    char driver[ONESHOT_DRIVER_NAME_BYTES]; /* NUL-terminated */
    uint32_t kind_count;      /* valid entries of kind_counts / kind_names */
    uint32_t reserved;
    uint64_t kind_counts[ONESHOT_DRIVER_KINDS];
    char kind_names[ONESHOT_DRIVER_KINDS][ONESHOT_DRIVER_KIND_NAME_BYTES]; /* NUL-terminated */
    char last_warning[ONESHOT_DRIVER_WARNING_BYTES]; /* NUL-terminated UTF-8 */
} oneshot_DriverStatusV1;

#endif /* ONESHOT_FRAMES_H */
