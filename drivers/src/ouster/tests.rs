use super::*;
use crate::net::{PcapSource, shared_pcap_dir, udp_payload};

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

fn meta(name: &str) -> Option<Metadata> {
    let dir = shared_pcap_dir()?;
    let text = std::fs::read_to_string(dir.join(name)).expect("json");
    Some(Metadata::parse(&text).expect("metadata"))
}

/// Frames (points, complete) and the error kinds seen.
fn run(asm: &mut OusterAssembler, pk: &[(u64, Vec<u8>)]) -> (Vec<ScanFrame>, Vec<&'static str>) {
    let mut out = Vec::new();
    let mut errors = Vec::new();
    for (t, p) in pk {
        if let Err(e) = asm.push(p, *t, &mut out) {
            errors.push(e.kind());
        }
    }
    out.extend(asm.finish());
    (out, errors)
}

fn summary(frames: &[ScanFrame]) -> Vec<(usize, bool)> {
    frames
        .iter()
        .map(|f| (f.points.len(), f.complete))
        .collect()
}

// Counts checked against the raw bytes with a separate script: a point is a pixel of a
// valid column (legacy status 0xFFFFFFFF, or status bit 0) with a nonzero range.
#[test]
fn legacy_os1_64_frames() {
    let (Some(pk), Some(m)) = (payloads("ouster_example.pcap"), meta("ouster_example.json")) else {
        return;
    };
    assert_eq!(m.profile, Profile::Legacy);
    assert_eq!(
        (m.columns_per_frame, m.pixels_per_column, m.packet_bytes()),
        (1024, 64, 12_608)
    );
    assert_eq!(m.model_code(), SensorModelCode::Os1_64);
    let mut asm = OusterAssembler::new(m, OusterConfig::default());
    let (f, errors) = run(&mut asm, &pk);
    assert!(errors.is_empty(), "{errors:?}");
    // Frame 12072 from column 800 (224 columns), 12073 whole, 12074 up to column 351.
    assert_eq!(
        summary(&f),
        vec![(12_783, false), (58_797, true), (20_690, false)]
    );
    let full = &f[1];
    assert_eq!(
        (full.rings, full.columns, full.rings_seen()),
        (64, 1024, 64)
    );
    let alt = &asm.metadata().beam_altitude_angles;
    for p in &full.points {
        let d = (p.x * p.x + p.y * p.y + p.z * p.z).sqrt();
        assert!(d > 0.0 && d < 200.0, "{p:?}");
        // Elevation of the point matches its beam's altitude (beams are sorted
        // descending in this json, so ring = beam index) once far from the origin.
        if d > 5.0 {
            let el = (p.z / d).asin().to_degrees() as f64;
            assert!((el - alt[usize::from(p.ring)]).abs() < 0.6, "{p:?} {el}");
        }
        assert!(p.column < 1024);
    }
    // A frame spans 0.1 s at 10 Hz.
    let last = full
        .points
        .iter()
        .map(|p| p.time_offset_ns)
        .max()
        .unwrap_or(0);
    assert!((95_000_000..100_000_000).contains(&last), "{last}");
}

#[test]
fn os0_32_rng19_dual_frame() {
    let (Some(pk), Some(m)) = (
        payloads("OS-0-32-U1_v2.2.0_1024x10.pcap"),
        meta("OS-0-32-U1_v2.2.0_1024x10.json"),
    ) else {
        return;
    };
    assert_eq!(m.profile, Profile::Dual);
    assert_eq!(
        (m.columns_per_frame, m.pixels_per_column, m.packet_bytes()),
        (1024, 32, 8_448)
    );
    assert_eq!(m.initialization_id, Some(9_599_938));
    assert_eq!(m.model_code(), SensorModelCode::Os0_32);
    let mut asm = OusterAssembler::new(m.clone(), OusterConfig::default());
    let mut out = Vec::new();
    let mut imu = 0;
    for (t, p) in &pk {
        if asm.push(p, *t, &mut out).expect("valid packet") == OusterPushed::Imu {
            imu += 1;
        }
    }
    out.extend(asm.finish());
    assert_eq!(imu, 10);
    // One whole frame (id 1453): 21,631 first returns, 172 second returns.
    assert_eq!(summary(&out), vec![(21_631, true)]);
    assert_eq!((out[0].rings, out[0].columns), (32, 1024));
    let mut both = OusterAssembler::new(
        m,
        OusterConfig {
            returns: OusterReturns::Both,
            ..Default::default()
        },
    );
    let (f, errors) = run(&mut both, &pk);
    assert!(errors.is_empty());
    assert_eq!(summary(&f), vec![(21_803, true)]);
    // The 90° field of view: top ring near +44°, bottom near -45°.
    let el = |ring: u16| {
        let p = f[0]
            .points
            .iter()
            .find(|p| p.ring == ring && (p.x * p.x + p.y * p.y + p.z * p.z).sqrt() > 1.5)
            .expect("point");
        (p.z / (p.x * p.x + p.y * p.y + p.z * p.z).sqrt())
            .asin()
            .to_degrees()
    };
    assert!(
        (el(0) - 43.88).abs() < 1.5 && (el(31) + 45.4).abs() < 1.5,
        "{} {}",
        el(0),
        el(31)
    );
}

#[test]
fn mismatched_metadata_is_counted_not_decoded() {
    let (Some(legacy), Some(os0), Some(m_legacy), Some(m_os0)) = (
        payloads("ouster_example.pcap"),
        payloads("OS-0-32-U1_v2.2.0_1024x10.pcap"),
        meta("ouster_example.json"),
        meta("OS-0-32-U1_v2.2.0_1024x10.json"),
    ) else {
        return;
    };
    // The OS-0 packets with the OS-1 json: 64 size mismatches, 10 IMU packets, no frame.
    let mut asm = OusterAssembler::new(m_legacy, OusterConfig::default());
    let (f, errors) = run(&mut asm, &os0);
    assert!(f.is_empty());
    assert_eq!(errors.len(), 64);
    assert!(errors.iter().all(|&k| k == "size_mismatch"));
    // The OS-1 packets with the OS-0 json.
    let mut asm = OusterAssembler::new(m_os0.clone(), OusterConfig::default());
    let (f, errors) = run(&mut asm, &legacy);
    assert!(f.is_empty());
    assert_eq!(errors.len(), 100);
    // The OS-0 json of another power-up (initialisation id) or sensor.
    let mut other = m_os0;
    other.initialization_id = Some(1);
    let mut asm = OusterAssembler::new(other, OusterConfig::default());
    let (f, errors) = run(&mut asm, &os0);
    assert!(f.is_empty());
    assert_eq!(errors, vec!["init_id_mismatch"; 64]);
}

#[test]
fn bad_packets_and_metadata_are_typed_errors() {
    let meta_json = r#"{"beam_altitude_angles": [10.0, 0.0, -10.0, 5.0], "beam_azimuth_angles": [0, 0, 0, 0],
        "lidar_mode": "512x10", "data_format": {"columns_per_packet": 16, "udp_profile_lidar": "RNG19_RFL8_SIG16_NIR16"}}"#;
    let m = Metadata::parse(meta_json).expect("metadata");
    assert_eq!(m.packet_bytes(), 64 + 16 * (12 + 4 * 12));
    assert_eq!(m.model_code(), SensorModelCode::Custom);
    let mut asm = OusterAssembler::new(m.clone(), OusterConfig::default());
    let mut pkt = vec![0u8; m.packet_bytes()];
    pkt[0] = 1;
    pkt[2] = 7; // frame id 7
    for c in 0..16 {
        let base = 32 + c * 60;
        pkt[base + 8..base + 10].copy_from_slice(&(c as u16 * 2).to_le_bytes());
        pkt[base + 10] = 1;
        for u in 0..4 {
            let px = base + 12 + u * 12;
            pkt[px..px + 4].copy_from_slice(&(1000u32 * (u as u32 + 1)).to_le_bytes());
            pkt[px + 4] = 9;
        }
    }
    let mut out = Vec::new();
    assert_eq!(
        asm.push(&pkt, 5, &mut out),
        Ok(OusterPushed::Lidar {
            columns: 16,
            points: 64
        })
    );
    let f = asm.finish().expect("frame");
    assert!(!f.complete); // 16 of 512 columns
    assert_eq!((f.rings, f.columns, f.stamp_ns), (4, 512, 5));
    // Rings by altitude: beams 10°, 0°, -10°, 5° are rings 0, 2, 3, 1.
    let rings: Vec<u16> = f.points[..4].iter().map(|p| p.ring).collect();
    assert_eq!(rings, vec![0, 2, 3, 1]);
    // Measurement id 0, beam azimuth 0: the lidar's +x, which the default
    // lidar-to-sensor half turn puts behind the sensor, column 0 (the first column).
    let p = f.points[1];
    assert!((p.x + 2.0).abs() < 0.02 && p.y.abs() < 0.01, "{p:?}");
    assert_eq!(p.column, 0);
    assert_eq!(p.intensity, 9.0);

    for len in [0, 1, 100, pkt.len() - 1] {
        assert_eq!(
            asm.push(&pkt[..len], 0, &mut out).err().map(|e| e.kind()),
            Some("size_mismatch"),
            "{len}"
        );
    }
    let mut longer = pkt.clone();
    longer.push(0);
    assert_eq!(
        asm.push(&longer, 0, &mut out).err().map(|e| e.kind()),
        Some("size_mismatch")
    );
    let mut bad = pkt.clone();
    bad[0] = 2;
    assert_eq!(
        asm.push(&bad, 0, &mut out).err().map(|e| e.kind()),
        Some("bad_packet_type")
    );
    let mut bad = pkt.clone();
    bad[32 + 3 * 60 + 8..32 + 3 * 60 + 10].copy_from_slice(&512u16.to_le_bytes());
    assert_eq!(
        asm.push(&bad, 0, &mut out).err().map(|e| e.kind()),
        Some("bad_measurement_id")
    );
    // A rejected packet adds nothing.
    assert!(asm.finish().is_none());

    for (json, key) in [
        ("{", None),
        (
            r#"{"beam_azimuth_angles": [0]}"#,
            Some("beam_altitude_angles"),
        ),
        (
            r#"{"beam_altitude_angles": [1, 2], "beam_azimuth_angles": [0], "lidar_mode": "1024x10"}"#,
            Some("beam_azimuth_angles"),
        ),
        (
            r#"{"beam_altitude_angles": [1], "beam_azimuth_angles": [0]}"#,
            Some("columns_per_frame"),
        ),
        (
            r#"{"beam_altitude_angles": [1], "beam_azimuth_angles": [0], "lidar_mode": "fast"}"#,
            Some("lidar_mode"),
        ),
        (
            r#"{"beam_altitude_angles": [1], "beam_azimuth_angles": [0], "lidar_mode": "1024x10", "data_format": {"udp_profile_lidar": "FUSA"}}"#,
            Some("udp_profile_lidar"),
        ),
        (
            r#"{"beam_altitude_angles": [1], "beam_azimuth_angles": [0], "lidar_mode": "1024x10", "data_format": {"column_window": [0, 5000]}}"#,
            Some("column_window"),
        ),
        (
            r#"{"beam_altitude_angles": [1], "beam_azimuth_angles": [0], "lidar_mode": "1024x10", "lidar_to_sensor_transform": [1, 0]}"#,
            Some("lidar_to_sensor_transform"),
        ),
        (
            r#"{"beam_altitude_angles": ["x"], "beam_azimuth_angles": [0], "lidar_mode": "1024x10"}"#,
            Some("beam_altitude_angles"),
        ),
    ] {
        match Metadata::parse(json) {
            Err(MetadataError::Json(_)) => assert_eq!(key, None),
            Err(MetadataError::Key { key: k, .. }) => assert_eq!(Some(k), key, "{json}"),
            Ok(_) => panic!("accepted {json}"),
        }
    }
}
