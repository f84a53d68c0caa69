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
//! (so a curb breaks the chain only for the curb itself). With a foot trim
//! (`trim_m`), a return that is not ground but lies less than that above the last ground
//! return below it is ground as well (without continuing the chain from its height).

use super::GroundConfig;

/// atan2(y, x) for y, x ≥ 0, within 2e-5 rad (a minimax polynomial; the angles only
/// feed a smoothing filter and a threshold of several degrees).
#[inline]
pub(crate) fn atan2_positive(y: f32, x: f32) -> f32 {
    let swap = y > x;
    let (a, b) = if swap { (x, y) } else { (y, x) };
    // Without a branch (so that a loop of these vectorises): for b ≤ 0 (x = y = 0, as
    // both are ≥ 0, so no swap) t = 0 gives 0, as an early return would.
    let t = if b > 0.0 { a / b } else { 0.0 };
    atan_reduced(t, swap)
}

/// [`atan2_positive`] from `t = min / max` of its arguments (`swap`: y was the larger).
#[inline(always)]
pub(crate) fn atan_reduced(t: f32, swap: bool) -> f32 {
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

/// Columns gathered together: the image is read row by row over this many adjacent
/// columns (contiguous memory) instead of down one column at a time (one cache line
/// per cell).
const BLOCK: usize = 16;

/// Scratch buffers: the returns of [`BLOCK`] columns (cell, z, horizontal distance
/// squared, then its root; `rows` each) and one column's angles, sized to the number of
/// rings.
pub(crate) struct GroundScratch {
    rows: usize,
    cell: Vec<u32>,
    z: Vec<f32>,
    h: Vec<f32>,
    alpha: Vec<f32>,
    smooth: Vec<f32>,
}

impl GroundScratch {
    pub(crate) fn new(rows: usize) -> Self {
        Self {
            rows,
            cell: vec![0; rows * BLOCK],
            z: vec![0.0; rows * BLOCK],
            h: vec![0.0; rows * BLOCK],
            alpha: vec![0.0; rows],
            smooth: vec![0.0; rows],
        }
    }
}

/// Sets `label[cell] = ground_label` for ground cells and returns how many.
/// `label` holds, per cell (row-major, `rows × cols`), `empty_label` when empty;
/// `cell_xyzr` the cell's x, y, z and range (the horizontal distance is computed here,
/// for the cells that keep a return). Per column the valid returns
/// are gathered bottom-up, so empty cells drop out (depth_clustering repairs them).
#[allow(clippy::too_many_arguments)]
pub(crate) fn mark_ground(
    cfg: &GroundConfig,
    rows: usize,
    cols: usize,
    cell_xyzr: &[[f32; 4]],
    scratch: &mut GroundScratch,
    label: &mut [u32],
    empty_label: u32,
    ground_label: u32,
) -> usize {
    if !cfg.enabled || rows < 2 {
        return 0;
    }
    let (weights, norm) = savgol_weights(cfg.savgol_window).unwrap_or((&[1.0], 1.0));
    let half = weights.len() / 2;
    let max_angle = cfg.max_angle_deg.to_radians();
    let mut count = 0;
    let GroundScratch {
        rows: scratch_rows,
        cell: block_cells,
        z: block_z,
        h: block_h,
        alpha,
        smooth,
    } = scratch;
    let stride = *scratch_rows;
    debug_assert_eq!(stride, rows);
    let mut counts = [0usize; BLOCK];
    for c0 in (0..cols).step_by(BLOCK) {
        let width = BLOCK.min(cols - c0);
        // Gather the block's returns, per column lowest beam first.
        gather_block(
            &label[..rows * cols],
            &cell_xyzr[..rows * cols],
            (rows, cols, c0, width, stride),
            empty_label,
            (block_cells, block_z, block_h),
            &mut counts,
        );
        for (j, &m) in counts[..width].iter().enumerate() {
            if m == 0 {
                continue;
            }
            let cells = &block_cells[j * stride..j * stride + m];
            let z = &block_z[j * stride..j * stride + m];
            let h = &mut block_h[j * stride..j * stride + m];
            // Horizontal distances (a loop of square roots alone vectorises).
            for v in h.iter_mut() {
                *v = v.sqrt();
            }
            // Inclination of each return to the one below it; the lowest takes its
            // neighbour's. (Slices of one length, so that the loop vectorises.)
            for ((((a, &z1), &z0), &h1), &h0) in alpha[1..m]
                .iter_mut()
                .zip(&z[1..m])
                .zip(&z[..m - 1])
                .zip(&h[1..m])
                .zip(&h[..m - 1])
            {
                *a = atan2_positive((z1 - z0).abs(), (h1 - h0).abs());
            }
            alpha[0] = if m > 1 { alpha[1] } else { 0.0 };
            // Savitzky–Golay smoothing with mirrored borders (interior without index fixes).
            let inv_norm = 1.0 / norm;
            // The default window of 5 with its length known to the compiler (unrolled; the
            // same products summed in the same order as below).
            let interior_done = match <&[f32; 5]>::try_from(weights) {
                Ok(w5) if m > 2 * half => {
                    for (o, win) in smooth[half..m - half].iter_mut().zip(alpha[..m].windows(5)) {
                        if let Ok(win) = <&[f32; 5]>::try_from(win) {
                            *o = win.iter().zip(w5).map(|(a, w)| a * w).sum::<f32>() * inv_norm;
                        }
                    }
                    // The two border centres at each end, their mirrored indices written
                    // out (m ≥ 5; the products summed as in the general loop below).
                    let border = |r: [usize; 5]| {
                        let mut acc = 0.0;
                        for (w, &i) in w5.iter().zip(&r) {
                            acc += w * alpha[i];
                        }
                        acc * inv_norm
                    };
                    smooth[0] = border([2, 1, 0, 1, 2]);
                    smooth[1] = border([1, 0, 1, 2, 3]);
                    smooth[m - 2] = border([m - 4, m - 3, m - 2, m - 1, m - 2]);
                    smooth[m - 1] = border([m - 3, m - 2, m - 1, m - 2, m - 3]);
                    true
                }
                _ => false,
            };
            // What is left (another window, or a short column): everything, centre by
            // centre with mirrored borders.
            let (head, tail) = if interior_done {
                (0..0, m..m)
            } else {
                (0..m, m..m)
            };
            #[allow(clippy::needless_range_loop)] // `k` is the filter's centre
            for k in head.chain(tail) {
                let interior = k >= half && k + half < m;
                let acc: f32 = if interior {
                    let window = &alpha[k - half..k + half + 1];
                    window.iter().zip(weights).map(|(a, w)| a * w).sum()
                } else {
                    let mut acc = 0.0;
                    for (j, w) in weights.iter().enumerate() {
                        let off = k as isize + j as isize - half as isize;
                        let r = if off < 0 {
                            (-off) as usize
                        } else if off as usize >= m {
                            (2 * (m as isize - 1) - off).max(0) as usize
                        } else {
                            off as usize
                        };
                        acc += w * alpha[r.min(m - 1)];
                    }
                    acc
                };
                smooth[k] = acc * inv_norm;
            }
            // Chains from the bottom. `g`: the height of the last ground return, NaN
            // before the first (every comparison with it is then false, as with none);
            // the tests are combined without branches.
            let mut g = f32::NAN;
            let rescue = cfg.raw_rescue_m > 0.0;
            let trim = cfg.trim_m > 0.0;
            for (k, (((&sk, &ak), &zk), &cell)) in smooth[..m]
                .iter()
                .zip(&alpha[..m])
                .zip(&z[..m])
                .zip(&cells[..m])
                .enumerate()
            {
                let dz = (zk - g).abs();
                // The smoothed angle of a ground return next to an object's foot is raised by
                // the object's steep angles above it; its own (raw) angle to the return below
                // still says flat. Accept that when it stays close in height.
                let flat =
                    (sk < max_angle) | (rescue & (ak < max_angle) & (dz <= cfg.raw_rescue_m));
                // A chain starts at the lowest return only.
                let joins = (dz <= cfg.max_step_m) | ((k == 0) & (zk <= cfg.max_start_z_m));
                if flat & joins {
                    label[cell as usize] = ground_label;
                    count += 1;
                    g = zk;
                } else if trim & (zk - g < cfg.trim_m) {
                    // Foot trim: ground, but not a new chain height.
                    label[cell as usize] = ground_label;
                    count += 1;
                }
            }
        }
    }
    count
}

/// The returns of columns `c0..c0 + width` (at most [`BLOCK`]), per column lowest beam
/// first: column `j`'s `counts[j]` returns at `j * stride ..` of the block arrays (cell,
/// z, horizontal distance squared). Not inlined into [`mark_ground`]: on its own, fewer
/// of its pointers and lengths go to the stack (HDL-64 ground stage 4 % faster).
#[inline(never)]
fn gather_block(
    label: &[u32],
    cell_xyzr: &[[f32; 4]],
    (rows, cols, c0, width, stride): (usize, usize, usize, usize, usize),
    empty_label: u32,
    (block_cells, block_z, block_h): (&mut [u32], &mut [f32], &mut [f32]),
    counts: &mut [usize; BLOCK],
) {
    counts[..width].fill(0);
    for row in (0..rows).rev() {
        let base = row * cols + c0;
        for (j, (&l, p)) in label[base..base + width]
            .iter()
            .zip(&cell_xyzr[base..base + width])
            .enumerate()
        {
            // Written whether or not the cell has a return (no branch on a pattern that
            // is close to random); an empty cell's entry is overwritten by the next
            // return of its column or lies beyond its count. `counts[j]` is below `rows`
            // here, so the entry is inside the column's stride.
            let at = j * stride + counts[j];
            block_cells[at] = (base + j) as u32;
            block_z[at] = p[2];
            // Squared: the root is taken per column, for its returns only.
            block_h[at] = p[0] * p[0] + p[1] * p[1];
            counts[j] += usize::from(l != empty_label);
        }
    }
}

/// atan2(y, x) over all quadrants within 3e-5 rad (columns are ≥ 1.7e-3 rad wide).
#[inline]
pub(crate) fn fast_atan2(y: f32, x: f32) -> f32 {
    quadrant(atan2_positive(y.abs(), x.abs()), x < 0.0, y < 0.0)
}

/// [`fast_atan2`] from [`atan2_positive`]`(|y|, |x|)` and the signs.
#[inline(always)]
pub(crate) fn quadrant(a: f32, x_negative: bool, y_negative: bool) -> f32 {
    let a = if x_negative {
        std::f32::consts::PI - a
    } else {
        a
    };
    if y_negative { -a } else { a }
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
    fn fast_atan2_all_quadrants() {
        for i in 0..3600 {
            let t = (i as f32 * 0.1).to_radians();
            let (y, x) = (3.0 * t.sin(), 3.0 * t.cos());
            let d = (fast_atan2(y, x) - y.atan2(x)).abs();
            // Near +-pi both are right modulo 2 pi.
            let d = d.min((d - std::f32::consts::TAU).abs());
            assert!(d < 3e-5, "{t}: {d}");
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
