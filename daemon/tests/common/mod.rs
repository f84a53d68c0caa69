//! Helpers shared by the integration tests that run the `oneshot` binary (each test file
//! is its own crate and uses some of them).
#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

/// The `oneshot` binary of this build.
pub fn oneshot() -> Command {
    Command::new(env!("CARGO_BIN_EXE_oneshot"))
}

/// Runs `cmd`, asserts that it succeeded (its stderr in the message) and returns stderr.
pub fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().expect("run oneshot");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{cmd:?}: {stderr}");
    stderr
}

/// `oneshot sim --preset PRESET --seed SEED --scale SCALE --out OUT` (add more arguments
/// before running it).
pub fn sim(preset: &str, seed: u64, scale: &str, out: &Path) -> Command {
    let mut c = oneshot();
    c.args(["sim", "--preset", preset, "--seed", &seed.to_string()])
        .args(["--scale", scale, "--out"])
        .arg(out);
    c
}
