//! Arbitrary bytes into the Velodyne decoder and rotation assembler: no panic, no
//! out-of-bounds read, and every frame stays within its declared rings and columns.
#![no_main]

use libfuzzer_sys::fuzz_target;
use oneshot_drivers::velodyne::{self, Model, ReturnSelect, VelodyneAssembler, VelodyneConfig};

fuzz_target!(|data: &[u8]| {
    let Some((&sel, rest)) = data.split_first() else {
        return;
    };
    let cfg = VelodyneConfig {
        model: [Model::Auto, Model::Vlp16, Model::Hdl32][usize::from(sel % 3)],
        returns: [ReturnSelect::Strongest, ReturnSelect::Last, ReturnSelect::Both][usize::from(sel / 3 % 3)],
        cut_azimuth_deg: f32::from(sel) * 1.4,
        ..Default::default()
    };
    let Ok(mut asm) = VelodyneAssembler::new(cfg) else {
        return;
    };
    let mut out = Vec::new();
    // The input as one packet, then as a stream of data-packet-sized chunks (which is
    // how sequences of valid packets, and rotations, are reached).
    let _ = velodyne::parse(rest);
    let _ = asm.push(rest, 0, &mut out);
    for (i, chunk) in rest.chunks(velodyne::DATA_PACKET_BYTES).enumerate() {
        let _ = asm.push(chunk, i as u64 * 1_000_000, &mut out);
    }
    out.extend(asm.finish());
    for f in &out {
        for p in &f.points {
            assert!(p.ring < f.rings && p.column < f.columns);
            assert!(p.x.is_finite() && p.y.is_finite() && p.z.is_finite());
        }
    }
});
