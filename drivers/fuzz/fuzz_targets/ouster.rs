//! Arbitrary bytes into the Ouster metadata parser and packet decoder: no panic, no
//! out-of-bounds read, frames within their declared rings and columns.
#![no_main]

use libfuzzer_sys::fuzz_target;
use oneshot_drivers::ouster::{Metadata, OusterAssembler, OusterConfig, OusterReturns};

const PROFILES: [&str; 4] = ["LEGACY", "RNG19_RFL8_SIG16_NIR16", "RNG19_RFL8_SIG16_NIR16_DUAL", "RNG15_RFL8_NIR8"];

fuzz_target!(|data: &[u8]| {
    let Some((&sel, rest)) = data.split_first() else {
        return;
    };
    // Arbitrary text as a metadata json.
    if let Ok(text) = std::str::from_utf8(rest) {
        let _ = Metadata::parse(text);
    }
    // A small sensor (4 or 8 beams, 2 or 4 columns per packet, 64 columns, a window
    // that may wrap) so that short inputs are whole packets.
    let beams = if sel & 1 == 0 { 4 } else { 8 };
    let cpp = if sel & 2 == 0 { 2 } else { 4 };
    let alt: Vec<String> = (0..beams).map(|i| format!("{}", 10.0 - 3.0 * i as f64)).collect();
    let az: Vec<String> = (0..beams).map(|i| format!("{}", (i % 4) as f64 - 1.5)).collect();
    let window = if sel & 4 == 0 { "[0, 63]" } else { "[48, 15]" };
    let json = format!(
        r#"{{"beam_altitude_angles": [{}], "beam_azimuth_angles": [{}], "lidar_mode": "64x10",
        "data_format": {{"columns_per_packet": {cpp}, "column_window": {window}, "udp_profile_lidar": "{}"}}}}"#,
        alt.join(","),
        az.join(","),
        PROFILES[usize::from(sel >> 3 & 3)]
    );
    let Ok(meta) = Metadata::parse(&json) else {
        return;
    };
    let size = meta.packet_bytes();
    let cfg = OusterConfig {
        returns: if sel & 32 == 0 { OusterReturns::First } else { OusterReturns::Both },
        ..Default::default()
    };
    let mut asm = OusterAssembler::new(meta, cfg);
    let mut out = Vec::new();
    let _ = asm.push(rest, 0, &mut out);
    for (i, chunk) in rest.chunks(size).enumerate() {
        let _ = asm.push(chunk, i as u64, &mut out);
    }
    out.extend(asm.finish());
    for f in &out {
        for p in &f.points {
            assert!(p.ring < f.rings && p.column < f.columns);
            assert!(p.x.is_finite() && p.y.is_finite() && p.z.is_finite());
        }
    }
});
