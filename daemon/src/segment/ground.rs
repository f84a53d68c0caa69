//! Ground removal on the range image by column-wise angles smoothed with a
//! Savitzky–Golay filter (Bogoslavskyi & Stachniss, depth_clustering).
//!
//! For every column, walking from the lowest beam upwards, the inclination
//! α = atan2(|Δz|, |Δxy|) between each return and the next valid return below it is
//! computed, gaps are repaired with the nearest valid angle, and the column of angles is
//! smoothed with a quadratic Savitzky–Golay filter. A return is ground when its smoothed
//! angle is below `max_angle_deg` and it continues a ground chain: the lowest valid
//! return of a column starts a chain when its height is below `max_start_z_m`; later
//! returns join when their height is within `max_step_m` of the last ground return
//! (so a curb breaks the chain only for the curb itself).

use super::GroundConfig;

/// atan2(y, x) for y, x ≥ 0, within 2e-5 rad (a minimax polynomial; the angles only
/// feed a smoothing filter and a threshold of several degrees).
#[inline]
pub(crate) fn atan2_positive(y: f32, x: f32) -> f32 {
    let (a, b, swap) = if y > x { (x, y, true) } else { (y, x, false) };
    if b <= 0.0 {
        return 0.0;
    }
    let t = a / b;
    let t2 = t * t;
    let r = t
        * (0.999_866
            + t2 * (-0.330_299_5 + t2 * (0.180_141 + t2 * (-0.085_133 + t2 * 0.020_835_1))));
    if swap {
        std::f32::consts::FRAC_PI_2 - r
    } else {
        r
    }
}

/// Quadratic/cubic Savitzky–Golay smoothing weights (numerators) and normaliser.
pub(crate) fn savgol_weights(window: usize) -> Option<(&'static [f32], f32)> {
    match window {
        1 => Some((&[1.0], 1.0)),
        5 => Some((&[-3.0, 12.0, 17.0, 12.0, -3.0], 35.0)),
        7 => Some((&[-2.0, 3.0, 6.0, 7.0, 6.0, 3.0, -2.0], 21.0)),
        9 => Some((
            &[-21.0, 14.0, 39.0, 54.0, 59.0, 54.0, 39.0, 14.0, -21.0],
            231.0,
        )),
        11 => Some((
            &[
                -36.0, 9.0, 44.0, 69.0, 84.0, 89.0, 84.0, 69.0, 44.0, 9.0, -36.0,
            ],
            429.0,
        )),
        _ => None,
    }
}

/// Scratch buffers for one column, sized to the number of rings.
pub(crate) struct GroundScratch {
    alpha: Vec<f32>,
    smooth: Vec<f32>,
}

impl GroundScratch {
    pub(crate) fn new(rows: usize) -> Self {
        Self {
            alpha: vec![f32::NAN; rows],
            smooth: vec![0.0; rows],
        }
    }
}

/// Marks ground cells: `is_ground[cell] = true`. `cell_point` holds, per cell
/// (row-major, `rows × cols`), the index into `points` of its return or `u32::MAX`.
pub(crate) fn mark_ground(
    cfg: &GroundConfig,
    rows: usize,
    cols: usize,
    cell_point: &[u32],
    cell_xyzh: &[[f32; 4]],
    scratch: &mut GroundScratch,
    is_ground: &mut [bool],
) {
    is_ground.fill(false);
    if !cfg.enabled || rows < 2 {
        return;
    }
    let (weights, norm) = savgol_weights(cfg.savgol_window).unwrap_or((&[1.0], 1.0));
    let half = weights.len() / 2;
    let max_angle = cfg.max_angle_deg.to_radians();
    let get = |row: usize, col: usize| -> Option<&[f32; 4]> {
        let cell = row * cols + col;
        if cell_point[cell] == u32::MAX {
            None
        } else {
            cell_xyzh.get(cell)
        }
    };
    for col in 0..cols {
        // Raw angles, bottom row (rows-1) upwards; alpha[row] relates row to the next
        // valid row below it.
        let alpha = &mut scratch.alpha;
        alpha.fill(f32::NAN);
        let mut below: Option<&[f32; 4]> = None;
        let mut any = false;
        for row in (0..rows).rev() {
            if let Some(p) = get(row, col) {
                if let Some(b) = below {
                    let dz = (p[2] - b[2]).abs();
                    let dxy = (p[3] - b[3]).abs();
                    alpha[row] = atan2_positive(dz, dxy);
                    any = true;
                }
                below = Some(p);
            }
        }
        if !any {
            continue;
        }
        // Repair: invalid entries take the nearest valid value below them (or above for
        // the bottom ones).
        let mut last = f32::NAN;
        for row in (0..rows).rev() {
            if alpha[row].is_nan() {
                alpha[row] = last;
            } else {
                last = alpha[row];
            }
        }
        let mut first = f32::NAN;
        for a in alpha.iter_mut() {
            if a.is_nan() {
                *a = first;
            } else {
                first = *a;
            }
        }
        let first_valid_from_bottom = (0..rows).rev().find(|&r| !alpha[r].is_nan());
        if let Some(r0) = first_valid_from_bottom {
            for row in (0..rows).rev() {
                if alpha[row].is_nan() {
                    alpha[row] = alpha[r0];
                }
            }
        }
        // Savitzky–Golay smoothing with mirrored borders.
        let smooth = &mut scratch.smooth;
        #[allow(clippy::needless_range_loop)] // the row is also the filter's centre
        for row in 0..rows {
            let mut acc = 0.0;
            for (k, w) in weights.iter().enumerate() {
                let off = row as isize + k as isize - half as isize;
                let r = if off < 0 {
                    (-off) as usize
                } else if off as usize >= rows {
                    2 * (rows - 1) - off as usize
                } else {
                    off as usize
                };
                acc += w * alpha[r.min(rows - 1)];
            }
            smooth[row] = acc / norm;
        }
        // Chains from the bottom.
        let mut last_ground_z: Option<f32> = None;
        let mut first_point = true;
        for row in (0..rows).rev() {
            let Some(p) = get(row, col) else { continue };
            // The smoothed angle of a ground return next to an object's foot is raised by
            // the object's steep angles above it; its own (raw) angle to the return below
            // still says flat. Accept that when it stays close in height.
            let flat = smooth[row] < max_angle
                || (cfg.raw_rescue_m > 0.0
                    && alpha[row] < max_angle
                    && last_ground_z.is_some_and(|z| (p[2] - z).abs() <= cfg.raw_rescue_m));
            let joins = match last_ground_z {
                Some(z) => (p[2] - z).abs() <= cfg.max_step_m,
                None => first_point && p[2] <= cfg.max_start_z_m,
            };
            first_point = false;
            if flat && joins {
                is_ground[row * cols + col] = true;
                last_ground_z = Some(p[2]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_atan_matches_atan2() {
        for i in 0..=200 {
            for j in 0..=20 {
                let (y, x) = (i as f32 * 0.05, j as f32 * 0.5);
                let d = (atan2_positive(y, x) - y.atan2(x)).abs();
                assert!(d < 3e-5, "{y} {x}: {d}");
            }
        }
    }

    #[test]
    fn savgol_weights_sum_to_norm_and_keep_a_parabola() {
        for w in [5, 7, 9, 11] {
            let (c, n) = savgol_weights(w).expect("window");
            let s: f32 = c.iter().sum();
            assert!((s - n).abs() < 1e-4, "window {w}");
            // A quadratic is reproduced exactly at the centre.
            let h = (w / 2) as f32;
            let v: f32 = c
                .iter()
                .enumerate()
                .map(|(k, &ck)| ck * (k as f32 - h).powi(2))
                .sum();
            assert!(v.abs() < 1e-3, "window {w}: {v}");
        }
        assert!(savgol_weights(4).is_none());
    }
}
