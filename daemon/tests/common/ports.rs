//! The daemon's scan ports and a driver's scan filling, shared by the daemon's tests
//! (`tests/common`) and benchmarks (`benches/common` includes this file by path).

use oneshot_frames::transport::{
    FramePublisher, FrameSubscriber, Ipc, ServiceOptions, create_node,
};
use oneshot_frames::{LidarScanV1, service};

/// Fills a VLP-16 scan frame in place as a driver would (no ring/column layout); with
/// `nan_y` every point's y is NaN (a frame the daemon must refuse).
pub fn fill_scan(
    s: &mut oneshot_frames::LidarScanV1,
    sequence: u64,
    stamp_ns: u64,
    points: &[oneshot::cloud::Point],
    nan_y: bool,
) {
    s.sequence = sequence;
    s.stamp_ns = stamp_ns;
    s.sensor_id = 0;
    s.sensor_model = oneshot_frames::SensorModelCode::Vlp16 as u32;
    s.point_count = points.len() as u32;
    s.rings = 16;
    s.columns = 0;
    s.layout = 0;
    s.reserved = 0;
    for (dst, p) in s.points.iter_mut().zip(points) {
        dst.x = p.x;
        dst.y = if nan_y { f32::NAN } else { p.y };
        dst.z = p.z;
        dst.intensity = p.intensity;
        dst.ring = 0;
        dst.column = 0;
        dst.time_offset_ns = 0;
    }
}

/// A node under a service prefix of this process, with the daemon's scan subscriber and a
/// driver's scan publisher on `lidar/points` (default sensor-frame options).
pub struct ScanPorts {
    /// The node (ports of other services are made from it).
    pub node: iceoryx2::node::Node<Ipc>,
    /// `{name}-{pid}`.
    pub prefix: String,
    /// The daemon's side.
    pub lidar: FrameSubscriber<LidarScanV1>,
    /// The driver's side.
    pub driver: FramePublisher<LidarScanV1>,
}

/// [`ScanPorts`] for node `name`.
pub fn scan_ports(name: &str) -> ScanPorts {
    let prefix = format!("{name}-{}", std::process::id());
    let (node, _) = create_node(name).expect("node");
    let opts = ServiceOptions::default();
    let lidar = FrameSubscriber::<LidarScanV1>::new(&node, &prefix, service::LIDAR_POINTS, &opts)
        .expect("scan subscriber");
    let driver = FramePublisher::<LidarScanV1>::new(&node, &prefix, service::LIDAR_POINTS, &opts)
        .expect("scan publisher");
    ScanPorts {
        node,
        prefix,
        lidar,
        driver,
    }
}
