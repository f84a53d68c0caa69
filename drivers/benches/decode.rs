//! Decoder throughput, one core: packets per second through decode + assembly, on the
//! shared captures (`../shared/data/pcap`; skipped with a message when absent).
//! Prints `BENCH<TAB>name<TAB>value<TAB>unit<TAB>note` lines.

use std::path::Path;
use std::time::Instant;

use oneshot_drivers::net::{PcapSource, udp_payload};
use oneshot_drivers::ouster::{Metadata, OusterAssembler, OusterConfig};
use oneshot_drivers::velodyne::{Model, VelodyneAssembler, VelodyneConfig};

fn payloads(path: &Path) -> Vec<(u64, Vec<u8>)> {
    let mut src = PcapSource::open(path).expect("pcap");
    let mut v = Vec::new();
    while let Some(Ok(p)) = src.next_packet() {
        if let Ok(u) = udp_payload(src.linktype(), &p.data) {
            v.push((p.stamp_ns, u.payload.to_vec()));
        }
    }
    v
}

/// Runs `push` over the packets for about `secs` seconds; returns (packets/s, points/s).
/// `push` gets each payload, its time and whether it ends a pass over the capture (the
/// frame in progress is then closed, so that a one-frame capture is counted each pass).
fn measure(
    pk: &[(u64, Vec<u8>)],
    secs: f64,
    mut push: impl FnMut(&[u8], u64, bool) -> usize,
) -> (f64, f64) {
    let start = Instant::now();
    let (mut packets, mut points) = (0u64, 0u64);
    while start.elapsed().as_secs_f64() < secs {
        for (i, (t, p)) in pk.iter().enumerate() {
            points += push(p, *t, i + 1 == pk.len()) as u64;
            packets += 1;
        }
    }
    let s = start.elapsed().as_secs_f64();
    (packets as f64 / s, points as f64 / s)
}

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/pcap");
    if !dir.is_dir() {
        eprintln!("skipping: {} is absent", dir.display());
        return;
    }
    let secs = 3.0;
    for (file, model, name, rate) in [
        (
            "velodyne_example.pcap",
            Model::Vlp16,
            "velodyne_vlp16_decode",
            754.0,
        ),
        (
            "hdl32_example.pcap",
            Model::Hdl32,
            "velodyne_hdl32_decode",
            1808.0,
        ),
    ] {
        let pk = payloads(&dir.join(file));
        let mut asm = VelodyneAssembler::new(VelodyneConfig {
            model,
            ..Default::default()
        })
        .expect("config");
        let mut out = Vec::new();
        let (pps, ptps) = measure(&pk, secs, |p, t, end| {
            let _ = asm.push(p, t, &mut out);
            if end {
                out.extend(asm.finish());
            }
            let n = out.iter().map(|f| f.points.len()).sum();
            out.clear();
            n
        });
        println!(
            "BENCH\t{name}\t{pps:.0}\tpackets/s\t{file}, decode + rotation assembly, 1 core; the sensor sends {rate} packets/s"
        );
        println!(
            "BENCH\t{name}_points\t{:.1}\tMpoints/s\t{file}",
            ptps * 1e-6
        );
    }
    for (file, json, name, rate) in [
        (
            "ouster_example.pcap",
            "ouster_example.json",
            "ouster_legacy_os1_64_decode",
            640.0,
        ),
        (
            "OS-0-32-U1_v2.2.0_1024x10.pcap",
            "OS-0-32-U1_v2.2.0_1024x10.json",
            "ouster_rng19_dual_os0_32_decode",
            640.0,
        ),
    ] {
        let pk = payloads(&dir.join(file));
        let meta = Metadata::parse(&std::fs::read_to_string(dir.join(json)).expect("json"))
            .expect("metadata");
        let mut asm = OusterAssembler::new(meta, OusterConfig::default());
        let mut out = Vec::new();
        let (pps, ptps) = measure(&pk, secs, |p, t, end| {
            let _ = asm.push(p, t, &mut out);
            if end {
                out.extend(asm.finish());
            }
            let n = out.iter().map(|f| f.points.len()).sum();
            out.clear();
            n
        });
        println!(
            "BENCH\t{name}\t{pps:.0}\tpackets/s\t{file}, decode + frame assembly, 1 core; the sensor sends {rate} lidar packets/s at 1024x10"
        );
        println!(
            "BENCH\t{name}_points\t{:.1}\tMpoints/s\t{file}",
            ptps * 1e-6
        );
    }
}
