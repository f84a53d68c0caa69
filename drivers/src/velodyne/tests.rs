use super::*;
use crate::net::{PcapSource, shared_pcap_dir, udp_payload};

/// A data packet: 12 blocks at `az0_cdeg + b * step_cdeg`, every channel empty.
fn packet(az0_cdeg: u16, step_cdeg: u16, mode: u8, product: u8) -> Vec<u8> {
    let mut p = vec![0u8; DATA_PACKET_BYTES];
    for b in 0..BLOCKS {
        p[b * 100] = 0xFF;
        p[b * 100 + 1] = 0xEE;
        let az = (az0_cdeg as u32 + b as u32 * step_cdeg as u32) % 36000;
        p[b * 100 + 2..b * 100 + 4].copy_from_slice(&(az as u16).to_le_bytes());
    }
    p[1200..1204].copy_from_slice(&1_000_000u32.to_le_bytes());
    p[1204] = mode;
    p[1205] = product;
    p
}

fn set(p: &mut [u8], block: usize, ch: usize, dist_raw: u16, refl: u8) {
    let at = block * 100 + 4 + ch * 3;
    p[at..at + 2].copy_from_slice(&dist_raw.to_le_bytes());
    p[at + 2] = refl;
}

fn all_returns(p: &[u8], product: Product, select: ReturnSelect) -> Vec<Return> {
    let Ok(Packet::Data(d)) = parse(p) else {
        panic!("not a data packet");
    };
    let mut v = Vec::new();
    returns(&d, product, select, |r| v.push(r));
    v
}

#[test]
fn one_vlp16_return_by_hand() {
    let mut p = packet(0, 40, 0x37, 0x22);
    set(&mut p, 0, 0, 5000, 100); // laser 0 (-15°), 10 m
    set(&mut p, 0, 16, 5000, 7); // laser 0 again, second firing sequence
    set(&mut p, 0, 15, 2500, 1); // laser 15 (+15°), 5 m
    let r = all_returns(&p, Product::Vlp16, ReturnSelect::Strongest);
    assert_eq!(r.len(), 3);
    assert_eq!((r[0].laser, r[0].reflectivity), (0, 100));
    assert!((r[0].distance_m - 10.0).abs() < 1e-6);
    assert!(r[0].azimuth_deg.abs() < 1e-6);
    // Laser 15 fires 15 × 2.304 µs after laser 0: 34.56/110.592 of the 0.4° block step.
    assert!((r[1].azimuth_deg - 0.4 * 34.56 / 110.592).abs() < 1e-5);
    assert_eq!(r[1].time_offset_ns, 34_560);
    // The second sequence is half a block (0.2°) later.
    assert!((r[2].azimuth_deg - 0.2).abs() < 1e-5);
    assert_eq!(r[2].time_offset_ns, 55_296);

    let mut asm = VelodyneAssembler::new(VelodyneConfig::default()).expect("config");
    let mut out = Vec::new();
    assert_eq!(asm.push(&p, 42, &mut out), Ok(Pushed::Data(3)));
    assert!(out.is_empty());
    let f = asm.finish().expect("frame");
    assert!(!f.complete);
    assert_eq!((f.rings, f.columns, f.stamp_ns), (16, 1800, 42));
    let p0 = f.points[0];
    // 10 m at elevation -15°, azimuth 0: straight ahead and down.
    assert!((p0.x - 10.0 * 15f32.to_radians().cos()).abs() < 1e-4);
    assert!(p0.y.abs() < 1e-5);
    assert!((p0.z + 10.0 * 15f32.to_radians().sin()).abs() < 1e-4);
    assert_eq!((p0.ring, p0.column, p0.intensity), (15, 900, 100.0));
    assert_eq!(f.points[1].ring, 0); // +15° is the top ring
    assert_eq!(f.points[2].column, 901); // 0.2° clockwise of forward
}

#[test]
fn hdl32_lasers_map_to_rings_top_first() {
    let mut p = packet(9000, 16, 0x37, 0x21);
    for ch in 0..32 {
        set(&mut p, 3, ch, 1000 + ch as u16, 10);
    }
    let mut asm = VelodyneAssembler::new(VelodyneConfig::default()).expect("config");
    let mut out = Vec::new();
    assert_eq!(asm.push(&p, 0, &mut out), Ok(Pushed::Data(32)));
    let f = asm.finish().expect("frame");
    assert_eq!((f.rings, f.columns), (32, 2170));
    let mut rings: Vec<u16> = f.points.iter().map(|p| p.ring).collect();
    // Laser 31 (+10.67°) is ring 0, laser 0 (-30.67°) ring 31, laser 15 (0°) ring 8.
    assert_eq!((rings[31], rings[0], rings[15]), (0, 31, 8));
    rings.sort_unstable();
    assert_eq!(rings, (0..32).collect::<Vec<u16>>());
    // Azimuth 90° clockwise = to the right: -y.
    for q in &f.points {
        assert!(q.y < 0.0 && q.x.abs() < 0.02 * q.y.abs(), "{q:?}");
    }
}

#[test]
fn dual_return_selection() {
    let mut p = packet(0, 0, 0x39, 0x22);
    // Pairs share an azimuth: blocks 0/1 at 0, 2/3 at 0.4°, ...
    for b in 0..BLOCKS {
        let az = ((b / 2) * 40) as u16;
        p[b * 100 + 2..b * 100 + 4].copy_from_slice(&az.to_le_bytes());
    }
    set(&mut p, 0, 0, 1000, 10); // last
    set(&mut p, 1, 0, 800, 50); // strongest (different)
    set(&mut p, 0, 1, 1500, 30); // last == strongest: the pair holds it twice
    set(&mut p, 1, 1, 1500, 30);
    set(&mut p, 1, 2, 700, 5); // only a strongest
    let d = |sel| {
        all_returns(&p, Product::Vlp16, sel)
            .iter()
            .map(|r| (r.laser, (r.distance_m * 500.0).round() as u16))
            .collect::<Vec<_>>()
    };
    assert_eq!(d(ReturnSelect::Last), vec![(0, 1000), (1, 1500)]);
    assert_eq!(
        d(ReturnSelect::Strongest),
        vec![(0, 800), (1, 1500), (2, 700)]
    );
    assert_eq!(
        d(ReturnSelect::Both),
        vec![(0, 800), (0, 1000), (1, 1500), (2, 700)]
    );
    // A dual packet whose pair azimuths differ is malformed.
    let mut bad = p.clone();
    bad[100 + 2] = 1;
    assert_eq!(parse(&bad).err().map(|e| e.kind()), Some("bad_dual_pair"));
}

#[test]
fn bad_packets_are_typed_errors_never_panics() {
    let good = packet(100, 40, 0x37, 0x22);
    assert!(matches!(parse(&good), Ok(Packet::Data(_))));
    for len in 0..good.len() {
        if len == POSITION_PACKET_BYTES {
            assert!(matches!(parse(&good[..len]), Ok(Packet::Position)));
        } else {
            assert_eq!(parse(&good[..len]).err(), Some(VelodyneError::Size { len }));
        }
    }
    let kind = |f: &dyn Fn(&mut Vec<u8>)| {
        let mut p = good.clone();
        f(&mut p);
        parse(&p).err().map(|e| e.kind())
    };
    assert_eq!(kind(&|p| p[500] = 0x00), Some("bad_block_flag"));
    assert_eq!(
        kind(&|p| p[702..704].copy_from_slice(&36000u16.to_le_bytes())),
        Some("bad_azimuth")
    );
    assert_eq!(kind(&|p| p[1204] = 0x40), Some("unknown_return_mode"));
    assert_eq!(
        kind(&|p| p[1200..1204].copy_from_slice(&3_600_000_000u32.to_le_bytes())),
        Some("bad_timestamp")
    );
    // An unknown product byte is rejected with model = auto, decoded when forced.
    let puck_hires = packet(100, 40, 0x37, 0x24);
    let mut auto = VelodyneAssembler::new(VelodyneConfig::default()).expect("config");
    let mut out = Vec::new();
    assert_eq!(
        auto.push(&puck_hires, 0, &mut out).err().map(|e| e.kind()),
        Some("unknown_product")
    );
    assert!(auto.finish().is_none());
    let mut forced = VelodyneAssembler::new(VelodyneConfig {
        model: Model::Vlp16,
        ..Default::default()
    })
    .expect("config");
    assert_eq!(forced.push(&puck_hires, 0, &mut out), Ok(Pushed::Data(0)));
    // Bad configs name their key.
    for (cfg, key) in [
        (
            VelodyneConfig {
                cut_azimuth_deg: 360.0,
                ..Default::default()
            },
            "cut_azimuth_deg",
        ),
        (
            VelodyneConfig {
                max_range_m: f32::NAN,
                ..Default::default()
            },
            "max_range_m",
        ),
        (
            VelodyneConfig {
                max_azimuth_gap_deg: 0.0,
                ..Default::default()
            },
            "max_azimuth_gap_deg",
        ),
    ] {
        assert_eq!(VelodyneAssembler::new(cfg).err().map(|e| e.key), Some(key));
    }
}

#[test]
fn sensor_time_takes_the_nearest_hour() {
    const H: u64 = 3_600_000_000_000;
    let host = 10 * H + 5_000_000_000; // 5 s past the hour
    assert_eq!(sensor_time_ns(host, 4_000_000), 10 * H + 4_000_000_000);
    // A packet stamped just before the hour, received just after it.
    assert_eq!(sensor_time_ns(host, 3_599_000_000), 10 * H - 1_000_000_000);
    // Received just before the hour, stamped just after it.
    assert_eq!(
        sensor_time_ns(11 * H - 1_000_000_000, 2_000_000),
        11 * H + 2_000_000_000
    );
}

/// UDP payloads and capture times of a shared capture.
fn payloads(name: &str) -> Option<Vec<(u64, Vec<u8>)>> {
    let dir = shared_pcap_dir()?;
    let mut src = PcapSource::open(&dir.join(name)).expect("open pcap");
    let mut v = Vec::new();
    while let Some(p) = src.next_packet() {
        let p = p.expect("packet");
        let u = udp_payload(src.linktype(), &p.data).expect("udp");
        v.push((p.stamp_ns, u.payload.to_vec()));
    }
    Some(v)
}

/// (data packets, position packets, channels with a return).
fn packet_counts(pk: &[(u64, Vec<u8>)]) -> (usize, usize, usize) {
    let (mut data, mut pos, mut returns) = (0, 0, 0);
    for (_, p) in pk {
        match parse(p).expect("valid packet") {
            Packet::Data(d) => {
                data += 1;
                returns += d.nonzero_returns();
            }
            Packet::Position => pos += 1,
        }
    }
    (data, pos, returns)
}

fn assemble(pk: &[(u64, Vec<u8>)], cfg: VelodyneConfig) -> Vec<ScanFrame> {
    let mut asm = VelodyneAssembler::new(cfg).expect("config");
    let mut out = Vec::new();
    for (t, p) in pk {
        asm.push(p, *t, &mut out).expect("valid packet");
    }
    out.extend(asm.finish());
    out
}

fn summary(frames: &[ScanFrame]) -> Vec<(usize, bool)> {
    frames
        .iter()
        .map(|f| (f.points.len(), f.complete))
        .collect()
}

// The counts below were checked against the raw bytes with a separate script: a
// "return" is a channel with a nonzero distance (the README's definition: its 31,630 and
// 19,579 are exactly these), and a rotation holds the returns whose interpolated azimuth
// lies between two passes of the cut azimuth.
#[test]
fn velodyne_example_vlp16_one_rotation() {
    let Some(pk) = payloads("velodyne_example.pcap") else {
        return;
    };
    assert_eq!(packet_counts(&pk), (84, 0, 31_630));
    // Cut at 0° (the default): the capture (234° → 0° → 275°) holds no whole rotation.
    let f = assemble(&pk, VelodyneConfig::default());
    assert_eq!(summary(&f), vec![(9_895, false), (21_735, false)]);
    assert_eq!(f.iter().map(|f| f.points.len()).sum::<usize>(), 31_630);
    // Cut at 240°: one whole rotation between a 455-return head and a 2,791-return tail.
    let f = assemble(
        &pk,
        VelodyneConfig {
            cut_azimuth_deg: 240.0,
            ..Default::default()
        },
    );
    assert_eq!(
        summary(&f),
        vec![(455, false), (28_384, true), (2_791, false)]
    );
    let full = &f[1];
    assert_eq!(
        (full.rings, full.columns, full.rings_seen()),
        (16, 1800, 16)
    );
    assert_eq!(full.sensor_model, SensorModelCode::Vlp16);
    for p in &full.points {
        // The ring is the elevation's: +15° - 2° × ring.
        let r = (p.x * p.x + p.y * p.y + p.z * p.z).sqrt();
        let el = (p.z / r).asin().to_degrees();
        assert!(
            (el - (15.0 - 2.0 * f32::from(p.ring))).abs() < 0.01,
            "{p:?}"
        );
        assert!(p.column < 1800);
        // The column is the azimuth's (up to rounding at a column boundary).
        let d = column_of(p.y.atan2(p.x), 1800).abs_diff(p.column);
        assert!(d <= 1 || d == 1799, "{p:?}");
    }
    // A rotation spans 0.1 s at 10 Hz; times are the capture's (2018-05-03 11:40 UTC).
    let last = full
        .points
        .iter()
        .map(|p| p.time_offset_ns)
        .max()
        .unwrap_or(0);
    assert!((98_000_000..102_000_000).contains(&last), "{last}");
    assert!((1_525_347_606.3..1_525_347_606.5).contains(&(full.stamp_ns as f64 * 1e-9)));
}

#[test]
fn velodyne_vlp16_capture_with_position_packets() {
    let Some(pk) = payloads("velodyne_vlp16.pcap") else {
        return;
    };
    assert_eq!(packet_counts(&pk), (84, 16, 19_579));
    // The product byte says HDL-32E; the timing is a VLP-16's: force the model.
    let f = assemble(
        &pk,
        VelodyneConfig {
            model: Model::Vlp16,
            cut_azimuth_deg: 270.0,
            ..Default::default()
        },
    );
    assert_eq!(
        summary(&f),
        vec![(804, false), (17_950, true), (825, false)]
    );
    assert_eq!(f[1].rings_seen(), 16);
    // With sensor time, stamps are the packets' µs past the hour (the sensor's clock was
    // not synchronised: its first packet says 332.917037 s past the hour, the capture
    // 2217.38 s).
    let f = assemble(
        &pk,
        VelodyneConfig {
            model: Model::Vlp16,
            time_source: TimeSource::Sensor,
            ..Default::default()
        },
    );
    assert_eq!(f[0].stamp_ns % 3_600_000_000_000, 332_917_037_000);
}

#[test]
fn hdl32_example_rotations() {
    let Some(pk) = payloads("hdl32_example.pcap") else {
        return;
    };
    let (data, pos, returns) = packet_counts(&pk);
    assert_eq!((data, pos), (876, 100));
    let f = assemble(&pk, VelodyneConfig::default());
    assert_eq!(
        summary(&f),
        vec![
            (16_282, false),
            (43_908, true),
            (44_157, true),
            (44_157, true),
            (44_596, true),
            (44_535, true),
            (14_422, false)
        ]
    );
    assert_eq!(f.iter().map(|f| f.points.len()).sum::<usize>(), returns);
    assert!(
        f[1..6]
            .iter()
            .all(|f| f.rings_seen() == 32 && f.columns == 2170)
    );
    // Lost packets: drop three in the second rotation and it is no longer whole.
    let mut lossy = pk.clone();
    let first_data = 300;
    lossy.drain(first_data..first_data + 3);
    let f = assemble(&lossy, VelodyneConfig::default());
    assert_eq!(f.iter().filter(|f| f.complete).count(), 4);
}
