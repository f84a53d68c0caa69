//! Simulator speed on one core: VLP-16 and HDL-64 scans per second, camera images per
//! second. Prints `BENCH<TAB>name<TAB>value<TAB>unit<TAB>note` lines.

use oneshot::sim::{Sim, SimConfig, camera::Camera, world::Scratch};
use std::time::Instant;

fn scans_per_s(sensor: &str, frames: usize) -> (f64, f64) {
    let mut c = SimConfig::new("urban-loop", 1, 0.1);
    c.sensor = sensor.to_string();
    let s = Sim::new(c).expect("sim");
    let mut scratch = Scratch::default();
    let n = frames.min(s.frames(0));
    // Warm-up.
    let _ = s.scan(0, 0, &mut scratch);
    let t = Instant::now();
    let mut points = 0usize;
    for f in 0..n {
        points += s.scan(0, f, &mut scratch).points.len();
    }
    let dt = t.elapsed().as_secs_f64();
    (n as f64 / dt, points as f64 / n as f64)
}

fn main() {
    let t = Instant::now();
    let s = Sim::new(SimConfig::new("urban-loop", 1, 1.0)).expect("sim");
    println!(
        "BENCH\tsim_world_build_urban_loop\t{:.3}\ts\tfull preset: {} objects, {} primitives, {}+{} frames",
        t.elapsed().as_secs_f64(),
        s.static_objects,
        s.world.prims.len(),
        s.frames(0),
        s.frames(1)
    );
    let (r, p) = scans_per_s("vlp16", 100);
    println!(
        "BENCH\tsim_scans_vlp16\t{r:.1}\tscans/s\tone thread, urban-loop, {p:.0} points/scan (target >= 20)"
    );
    let (r, p) = scans_per_s("hdl64", 20);
    println!("BENCH\tsim_scans_hdl64\t{r:.1}\tscans/s\tone thread, urban-loop, {p:.0} points/scan");
    let s = Sim::new(SimConfig::new("urban-loop", 1, 0.1)).expect("sim");
    let cam = Camera::kitti_left_colour();
    let mut scratch = Scratch::default();
    let n = 5.min(s.frames(0));
    let t = Instant::now();
    for f in 0..n {
        let _ = s.render(0, f * 10 % s.frames(0), &cam, &mut scratch);
    }
    println!(
        "BENCH\tsim_camera_images\t{:.2}\timages/s\tone thread, 1241x376",
        n as f64 / t.elapsed().as_secs_f64()
    );
}
