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

use super::lanes::has_lanes;
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
use super::lanes::{self, Lanes, MAX_LANES};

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

/// The odd polynomial of [`atan_reduced`], lowest power first: atan(t) ≈ t·Σ cₖ·t²ᵏ on
/// [0, 1].
pub(crate) const ATAN_COEFFICIENTS: [f32; 5] =
    [0.999_866, -0.330_299_5, 0.180_141, -0.085_133, 0.020_835_1];

/// [`atan2_positive`] from `t = min / max` of its arguments (`swap`: y was the larger).
#[inline(always)]
pub(crate) fn atan_reduced(t: f32, swap: bool) -> f32 {
    let [c0, c1, c2, c3, c4] = ATAN_COEFFICIENTS;
    let t2 = t * t;
    let r = t * (c0 + t2 * (c1 + t2 * (c2 + t2 * (c3 + t2 * c4))));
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
    /// Per row, the streaming form's lanes of angles, heights and returns.
    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
    lanes: Vec<[[f32; MAX_LANES]; 3]>,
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
            #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
            lanes: vec![[[0.0; MAX_LANES]; 3]; rows],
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
    if let Some(count) = mark_ground_lanes(
        cfg,
        (rows, cols),
        cell_xyzr,
        scratch,
        (weights, norm),
        label,
        (empty_label, ground_label),
    ) {
        return count;
    }
    mark_ground_compacted(
        cfg,
        (rows, cols),
        cell_xyzr,
        scratch,
        (weights, norm),
        label,
        (empty_label, ground_label),
    )
}

/// [`mark_ground`] for any window: each column's returns gathered (compacted) first, then
/// angles, smoothing and chains column by column. The reference for
/// [`mark_ground_streaming`], which gives the same labels for the windows of 5 to 11.
pub(crate) fn mark_ground_compacted(
    cfg: &GroundConfig,
    (rows, cols): (usize, usize),
    cell_xyzr: &[[f32; 4]],
    scratch: &mut GroundScratch,
    (weights, norm): (&[f32], f32),
    label: &mut [u32],
    (empty_label, ground_label): (u32, u32),
) -> usize {
    let half = weights.len() / 2;
    let chain = Chain::new(cfg);
    let mut count = 0;
    let GroundScratch {
        rows: scratch_rows,
        cell: block_cells,
        z: block_z,
        h: block_h,
        alpha,
        smooth,
        ..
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
                        acc += w * alpha[mirrored(off, m)];
                    }
                    acc
                };
                smooth[k] = acc * inv_norm;
            }
            // Chains from the bottom. `g`: the height of the last ground return, NaN
            // before the first (every comparison with it is then false, as with none).
            let mut g = f32::NAN;
            for (k, (((&sk, &ak), &zk), &cell)) in smooth[..m]
                .iter()
                .zip(&alpha[..m])
                .zip(&z[..m])
                .zip(&cells[..m])
                .enumerate()
            {
                let ground;
                (ground, g) = chain.step(sk, ak, zk, k == 0, g);
                if ground {
                    label[cell as usize] = ground_label;
                    count += 1;
                }
            }
        }
    }
    count
}

/// Index `off` of a column of `m` ≥ 1 angles, mirrored at both ends (the smoothing
/// window's borders), within the column.
#[inline]
fn mirrored(off: isize, m: usize) -> usize {
    let r = if off < 0 {
        (-off) as usize
    } else if off as usize >= m {
        (2 * (m as isize - 1) - off).max(0) as usize
    } else {
        off as usize
    };
    r.min(m - 1)
}

/// The thresholds of the ground chain (see [`GroundConfig`]).
struct Chain {
    max_angle: f32,
    /// `raw_rescue_m`, or −∞ when off (no height difference is at most that).
    rescue_m: f32,
    max_step_m: f32,
    max_start_z_m: f32,
    /// `trim_m`, or −∞ when off (`z − g` is finite or NaN, never below it).
    trim_m: f32,
}

impl Chain {
    fn new(cfg: &GroundConfig) -> Self {
        let off = f32::NEG_INFINITY;
        Self {
            max_angle: cfg.max_angle_deg.to_radians(),
            rescue_m: if cfg.raw_rescue_m > 0.0 {
                cfg.raw_rescue_m
            } else {
                off
            },
            max_step_m: cfg.max_step_m,
            max_start_z_m: cfg.max_start_z_m,
            trim_m: if cfg.trim_m > 0.0 { cfg.trim_m } else { off },
        }
    }

    /// A column's return with smoothed angle `s`, own angle `a` and height `z`, `first`
    /// when it is the column's lowest, after a last ground return at height `g`: whether
    /// it is ground, and the chain's height after it. It is flat when its smoothed angle
    /// is below the threshold, or (the rescue) its own angle is and it stays within
    /// `rescue_m` of the chain: the smoothed angle of a ground return next to an object's
    /// foot is raised by the object's steep angles above it. It joins the chain within
    /// `max_step_m` of it, or, the column's lowest, below `max_start_z_m`. Otherwise the
    /// foot trim makes it ground without moving the chain. Without branches.
    fn step(&self, s: f32, a: f32, z: f32, first: bool, g: f32) -> (bool, f32) {
        let dz = (z - g).abs();
        let flat = (s < self.max_angle) | ((a < self.max_angle) & (dz <= self.rescue_m));
        let joins = (dz <= self.max_step_m) | (first & (z <= self.max_start_z_m));
        let chain = flat & joins;
        let trimmed = z - g < self.trim_m;
        (chain | trimmed, if chain { z } else { g })
    }
}

/// [`mark_ground`] for a window of `W` (5, 7, 9 or 11) angles, streamed over the columns
/// of one register
/// ([`Lanes`]: eight with AVX2, four with NEON), without gathering each column's returns
/// first: the image is read row by row (lowest beam first) over adjacent columns at
/// once, one lane per column, in two passes per block of columns:
///
/// 1. each return's angle to the last return below it in its column (the square roots,
///    division and polynomial, which take most of the time and, in a pass of their own,
///    overlap from row to row);
/// 2. each lane keeps the last `W` angles, the last `H = W / 2` returns' heights and
///    cells, and its chain's height. A return's smoothed angle needs the `W / 2` returns above it, so it is
///    judged when the last of them arrives, and a column's top `W / 2` returns after its
///    last row.
///
/// The arithmetic is that of [`mark_ground_compacted`] in the same order, with no fused
/// multiply-adds, so the labels are the same bit for bit (`ground::tests`).
///
/// # Safety
/// The CPU must have `L`'s features.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
#[inline(always)]
unsafe fn mark_ground_streaming<L: Lanes, const W: usize, const H: usize>(
    cfg: &GroundConfig,
    (rows, cols): (usize, usize),
    cell_xyzr: &[[f32; 4]],
    scratch: &mut GroundScratch,
    (w, norm): (&[f32; W], f32),
    label: &mut [u32],
    (empty_label, ground_label): (u32, u32),
) -> usize {
    // The window's half: a return is judged when the `H`-th return above it arrives.
    const { assert!(W % 2 == 1 && H == W / 2 && H >= 1) };
    let chain = Chain::new(cfg);
    let inv_norm = 1.0 / norm;
    let label = &mut label[..rows * cols];
    let cell_xyzr = &cell_xyzr[..rows * cols];
    // Per row of a block, bottom-up: the angles, heights and returns (all bits set) of
    // the lanes.
    let row_lanes = &mut scratch.lanes[..rows];
    let mut count = 0;
    // The last block's missing columns: empty lanes.
    let (mut pad_xyzr, mut pad_label) = ([[0.0f32; 4]; MAX_LANES], [empty_label; MAX_LANES]);
    // Cells judged ground and not yet labelled.
    let (mut pending, mut pending_len) = ([0u32; 16 * MAX_LANES], 0usize);
    // SAFETY: every `L::` call below needs `L`'s features, which the caller guarantees.
    unsafe {
        let ps = |v: f32| L::splat(v);
        let zero = ps(0.0);
        let (max_angle, rescue_m, max_step_m, max_start_z_m, trim_m) = (
            ps(chain.max_angle),
            ps(chain.rescue_m),
            ps(chain.max_step_m),
            ps(chain.max_start_z_m),
            ps(chain.trim_m),
        );
        let wv = w.map(|v| L::splat(v));
        let inv_norm_v = ps(inv_norm);
        let poly = [
            ps(0.999_866),
            ps(-0.330_299_5),
            ps(0.180_141),
            ps(-0.085_133),
            ps(0.020_835_1),
        ];
        let half_pi = ps(std::f32::consts::FRAC_PI_2);
        let empty_v = L::splat_u(empty_label);
        let iota = L::iota();
        for c0 in (0..cols).step_by(L::N) {
            let width = L::N.min(cols - c0);
            // (1) Angles. Per lane: whether a return was seen, and the last one's height
            // and horizontal distance.
            let no = L::lt(zero, zero);
            let (mut seen, mut z_last, mut h_last) = (no, zero, zero);
            for (row, out) in (0..rows).rev().zip(row_lanes.iter_mut()) {
                let base = row * cols + c0;
                let (p, l) = if width == L::N {
                    (&cell_xyzr[base..base + L::N], &label[base..base + L::N])
                } else {
                    pad_xyzr[..width].copy_from_slice(&cell_xyzr[base..base + width]);
                    pad_label[..width].copy_from_slice(&label[base..base + width]);
                    (&pad_xyzr[..], &pad_label[..])
                };
                let (x, y, zn, valid) = L::load_cells(p, l, empty_v);
                let h = L::sqrt(L::add(L::mul(x, x), L::mul(y, y)));
                // `atan2_positive(|Δz|, |Δh|)`; the lowest return has no angle.
                let dy = L::abs(L::sub(zn, z_last));
                let dx = L::abs(L::sub(h, h_last));
                let swap = L::gt(dy, dx);
                let (num, den) = (L::select(swap, dx, dy), L::select(swap, dy, dx));
                let t = L::keep(L::gt(den, zero), L::div(num, den));
                let t2 = L::mul(t, t);
                let mut r = L::add(poly[3], L::mul(t2, poly[4]));
                r = L::add(poly[2], L::mul(t2, r));
                r = L::add(poly[1], L::mul(t2, r));
                r = L::mul(t, L::add(poly[0], L::mul(t2, r)));
                let angle = L::keep(seen, L::select(swap, L::sub(half_pi, r), r));
                L::store(angle, &mut out[0]);
                L::store(zn, &mut out[1]);
                L::store_m(valid, &mut out[2]);
                seen = L::or(seen, valid);
                z_last = L::select(valid, zn, z_last);
                h_last = L::select(valid, h, h_last);
            }
            // (2) Smoothing and chains. Per lane: returns so far, the last `W` returns'
            // angles and the last `H` returns' heights and cells (oldest first: entry `i`
            // of `a` is return `n − W + i`, of `z` and `cell` return `n − H + i`), and the
            // chain's last ground height (NaN before the first). Only what is read is
            // carried: with `W` heights and cells (some never read) the window of 5's
            // ground stage measured 10–18 % slower, the chain's height kept on the stack.
            let mut n = L::splat_u(0);
            let mut a = [zero; W];
            let mut z = [zero; H];
            let mut cell = [n; H];
            let mut g = ps(f32::NAN);
            for (row, lanes_in) in (0..rows).rev().zip(row_lanes.iter()) {
                let (a_new, zn, valid) = (
                    L::load(&lanes_in[0]),
                    L::load(&lanes_in[1]),
                    L::load_m(&lanes_in[2]),
                );
                let is = |k: usize| L::eq_u(n, L::splat_u(k as u32));
                // The angles shifted by the new one; the second return's angle is the
                // lowest's too (`alpha[0] = alpha[1]`).
                let mut na = [zero; W];
                na[..W - 1].copy_from_slice(&a[1..]);
                na[W - 1] = a_new;
                na[W - 2] = L::select(is(1), a_new, a[W - 1]);
                // Return `c = n − H` is judged, with its window (slot `j` holds return
                // `c + j − H`): mirrored at the bottom for returns 0 to H − 1, where slot `j`
                // of a return below 0 takes slot `2H − 2c − j`.
                let mut win = na;
                for c in (0..H).rev() {
                    let at = is(c + H);
                    for j in 0..H - c {
                        win[j] = L::select(at, na[2 * H - 2 * c - j], win[j]);
                    }
                }
                let mut sm = L::mul(wv[0], win[0]);
                for j in 1..W {
                    sm = L::add(sm, L::mul(wv[j], win[j]));
                }
                sm = L::mul(sm, inv_norm_v);
                let first = is(H);
                // `Chain::step` on the lanes.
                let zc = z[0];
                let d = L::sub(zc, g);
                let dz = L::abs(d);
                let flat = L::or(
                    L::lt(sm, max_angle),
                    L::and(L::lt(na[H], max_angle), L::le(dz, rescue_m)),
                );
                let joins = L::or(
                    L::le(dz, max_step_m),
                    L::and(first, L::le(zc, max_start_z_m)),
                );
                let on_chain = L::and(flat, joins);
                let ground = L::or(on_chain, L::lt(d, trim_m));
                let judged = L::and_not(valid, L::lt_u(n, L::splat_u(H as u32)));
                // The cells judged ground join a list without a branch (a branch on the
                // lanes' verdicts mispredicts often); the list is written out every few
                // rows.
                let mark = L::bits(L::and(judged, ground));
                if pending_len + L::N > pending.len() {
                    count += pending_len;
                    for &c in &pending[..pending_len] {
                        label[c as usize] = ground_label;
                    }
                    pending_len = 0;
                }
                // The marked lanes' cells moved to the front and stored at the list's
                // end; the list grows by their number.
                L::pack(mark, cell[0], &mut pending[pending_len..pending_len + L::N]);
                pending_len += mark.count_ones() as usize;
                g = L::select(L::and(on_chain, judged), zc, g);
                // A lane's state moves on only with a return.
                for (reg, new) in a.iter_mut().zip(na) {
                    *reg = L::select(valid, new, *reg);
                }
                let here = L::add_u(L::splat_u((row * cols + c0) as u32), iota);
                for i in 0..H - 1 {
                    z[i] = L::select(valid, z[i + 1], z[i]);
                    cell[i] = L::select_u(valid, cell[i + 1], cell[i]);
                }
                z[H - 1] = L::select(valid, zn, z[H - 1]);
                cell[H - 1] = L::select_u(valid, here, cell[H - 1]);
                n = L::inc_where(n, valid);
            }
            count += pending_len;
            for &c in &pending[..pending_len] {
                label[c as usize] = ground_label;
            }
            pending_len = 0;
            // Each column's top `H` returns (or fewer): their windows mirrored at the top.
            let (n_l, g_l) = (L::u32s(n), L::f32s(g));
            let a_l = a.map(|v| L::f32s(v));
            let z_l = z.map(|v| L::f32s(v));
            let cell_l = cell.map(|v| L::u32s(v));
            for j in 0..width {
                count += flush_column(
                    &chain,
                    (w, inv_norm),
                    n_l[j] as usize,
                    a_l.map(|r| r[j]),
                    (z_l.map(|r| r[j]), cell_l.map(|r| r[j])),
                    g_l[j],
                    label,
                    ground_label,
                );
            }
        }
    }
    count
}

/// [`mark_ground_streaming`] with AVX2 (eight lanes).
///
/// # Safety
/// The CPU must support AVX2 and POPCNT.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
unsafe fn mark_ground_avx2<const W: usize, const H: usize>(
    cfg: &GroundConfig,
    dims: (usize, usize),
    cell_xyzr: &[[f32; 4]],
    scratch: &mut GroundScratch,
    weights: (&[f32; W], f32),
    label: &mut [u32],
    labels: (u32, u32),
) -> usize {
    // SAFETY: this function enables AVX2 and POPCNT, and its caller guarantees them.
    unsafe {
        mark_ground_streaming::<lanes::Avx2, W, H>(
            cfg, dims, cell_xyzr, scratch, weights, label, labels,
        )
    }
}

/// [`mark_ground_streaming`] with this CPU's lanes (AVX2's eight, NEON's four) for the
/// windows of 5, 7, 9 and 11, or `None` where the CPU has none ([`has_lanes`]) or for
/// another window (then the compacted form serves).
fn mark_ground_lanes(
    cfg: &GroundConfig,
    dims: (usize, usize),
    cell_xyzr: &[[f32; 4]],
    scratch: &mut GroundScratch,
    weights: (&[f32], f32),
    label: &mut [u32],
    labels: (u32, u32),
) -> Option<usize> {
    if !has_lanes() {
        return None;
    }
    let job = (cfg, dims, cell_xyzr, scratch, weights, label, labels);
    // SAFETY: the CPU has the lanes (checked above).
    unsafe {
        match weights.0.len() {
            5 => lanes_of_window::<5, 2>(job),
            7 => lanes_of_window::<7, 3>(job),
            9 => lanes_of_window::<9, 4>(job),
            11 => lanes_of_window::<11, 5>(job),
            _ => None,
        }
    }
}

/// The arguments of [`mark_ground_lanes`].
type GroundJob<'a> = (
    &'a GroundConfig,
    (usize, usize),
    &'a [[f32; 4]],
    &'a mut GroundScratch,
    (&'a [f32], f32),
    &'a mut [u32],
    (u32, u32),
);

/// [`mark_ground_lanes`] for `W` weights (`None` for another number).
///
/// # Safety
/// The CPU has the lanes ([`has_lanes`]).
unsafe fn lanes_of_window<const W: usize, const H: usize>(
    (cfg, dims, cell_xyzr, scratch, (weights, norm), label, labels): GroundJob<'_>,
) -> Option<usize> {
    let w = <&[f32; W]>::try_from(weights).ok()?;
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the CPU has AVX2 and POPCNT (the caller's `has_lanes`).
    let count = unsafe {
        mark_ground_avx2::<W, H>(cfg, dims, cell_xyzr, scratch, (w, norm), label, labels)
    };
    #[cfg(target_arch = "aarch64")]
    // SAFETY: NEON is part of the aarch64 baseline (the `neon` target feature is on for
    // every aarch64 target Rust builds for Linux).
    let count = unsafe {
        mark_ground_streaming::<lanes::Neon, W, H>(
            cfg,
            dims,
            cell_xyzr,
            scratch,
            (w, norm),
            label,
            labels,
        )
    };
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    let count = {
        let _ = (cfg, dims, cell_xyzr, scratch, w, norm, label, labels);
        0
    };
    Some(count)
}

/// The top `H = W / 2` returns of a column of `m` (or fewer) for the streaming form: their
/// windows mirrored at the top as in [`mark_ground_compacted`]. `last_alpha` holds the
/// column's last `W` returns' angles and `last_z`, `last_cell` its last `H` returns'
/// heights and cells, oldest first; `g` is the chain's height before them. Returns how
/// many were marked ground.
#[cfg_attr(
    not(any(target_arch = "x86_64", target_arch = "aarch64")),
    allow(dead_code)
)]
#[allow(clippy::too_many_arguments)]
fn flush_column<const W: usize, const H: usize>(
    chain: &Chain,
    (w, inv_norm): (&[f32; W], f32),
    m: usize,
    last_alpha: [f32; W],
    (last_z, last_cell): ([f32; H], [u32; H]),
    mut g: f32,
    label: &mut [u32],
    ground_label: u32,
) -> usize {
    // Return `r` of the column (one of its last `W`; every index the windows of the top
    // `H` take is).
    let alpha = |r: usize| last_alpha[W - 1 - (m - 1 - r)];
    let mut count = 0;
    for c in m.saturating_sub(H)..m {
        let mut acc = 0.0;
        for (i, wi) in w.iter().enumerate() {
            acc += wi * alpha(mirrored(c as isize + i as isize - H as isize, m));
        }
        let at_z = H - 1 - (m - 1 - c);
        let (zc, cell) = (last_z[at_z], last_cell[at_z]);
        let ground;
        (ground, g) = chain.step(acc * inv_norm, alpha(c), zc, c == 0, g);
        if ground {
            label[cell as usize] = ground_label;
            count += 1;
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

    /// Random range images: a ground plane with kerbs and slopes, objects standing on
    /// it and clutter, holes of every density (columns with no, one, two... returns).
    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
    fn random_image(
        rows: usize,
        cols: usize,
        seed: u64,
        hole_share: f32,
    ) -> (Vec<[f32; 4]>, Vec<u32>) {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut u = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut xyzr = vec![[0.0f32; 4]; rows * cols];
        let mut label = vec![0u32; rows * cols];
        for c in 0..cols {
            let az = c as f32 * 0.01;
            let object_from = (u() * rows as f32) as usize;
            let object_m = 2.0 + 20.0 * u();
            let kerb_m = if u() < 0.3 { 0.15 } else { 0.0 };
            let column_holes = if u() < 0.2 { 0.9 } else { hole_share };
            for r in 0..rows {
                let i = r * cols + c;
                // Elevations from +2° (row 0) to −25° (the last row).
                let el = (2.0 - 27.0 * r as f32 / (rows - 1).max(1) as f32).to_radians();
                let (mut d, mut z);
                if el < -0.02 {
                    d = (1.73 / -el.tan()).min(80.0);
                    z = -1.73 + if d > 8.0 { kerb_m } else { 0.0 } + 0.02 * (u() - 0.5);
                } else {
                    d = 30.0;
                    z = d * el.tan();
                }
                if r <= object_from && d > object_m {
                    // An object's face: the same distance, rising.
                    d = object_m;
                    z = d * el.tan();
                }
                if u() < 0.05 {
                    d *= 0.3 + 0.7 * u();
                    z = d * el.tan() + 0.3 * (u() - 0.5);
                }
                xyzr[i] = [d * az.cos(), d * az.sin(), z, (d * d + z * z).sqrt()];
                label[i] = if u() < column_holes {
                    // Empty: what an old frame left in the cell, or nothing.
                    xyzr[i] = if u() < 0.5 {
                        [0.0; 4]
                    } else {
                        [40.0 * u(), -3.0 * u(), 9.0 * u(), 1.0]
                    };
                    u32::MAX
                } else {
                    u32::MAX - 1
                };
            }
        }
        (xyzr, label)
    }

    /// The streaming stage (AVX2's eight lanes or NEON's four) labels exactly the cells
    /// the compacted one does, for every chain setting, on images of several shapes
    /// (blocks of lanes and a partial one; columns of 0 to 64 returns).
    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
    #[test]
    fn streaming_ground_gives_the_compacted_labels() {
        if !has_lanes() {
            eprintln!("skipped: this CPU has no AVX2, so the streaming stage is not used");
            return;
        }
        let configs = [
            GroundConfig::default(),
            GroundConfig {
                trim_m: 0.25,
                ..GroundConfig::default()
            },
            GroundConfig {
                raw_rescue_m: 0.0,
                max_step_m: 0.1,
                ..GroundConfig::default()
            },
            GroundConfig {
                max_angle_deg: 4.0,
                max_start_z_m: 0.5,
                trim_m: 0.05,
                ..GroundConfig::default()
            },
        ];
        let windows = [5, 7, 9, 11];
        let (mut compared, mut ground_seen, mut differ_between_configs) = (0, 0, 0);
        for (window, (rows, cols)) in windows.into_iter().flat_map(|w| {
            [
                (2, 9),
                (3, 8),
                (5, 17),
                (16, 37),
                (64, 203),
                (64, 8),
                (4, 3),
                (3, 1),
            ]
            .map(|shape| (w, shape))
        }) {
            let (w, norm) = savgol_weights(window).expect("a window the config accepts");
            for (seed, holes) in [(1, 0.0), (2, 0.08), (3, 0.5), (4, 0.85)] {
                let (xyzr, label) = random_image(rows, cols, seed * 1000 + rows as u64, holes);
                let mut previous: Option<Vec<u32>> = None;
                for cfg in &configs {
                    let cfg = &GroundConfig {
                        savgol_window: window,
                        ..cfg.clone()
                    };
                    let mut scratch = GroundScratch::new(rows);
                    let mut want = label.clone();
                    let n_want = mark_ground_compacted(
                        cfg,
                        (rows, cols),
                        &xyzr,
                        &mut scratch,
                        (w, norm),
                        &mut want,
                        (u32::MAX, 7),
                    );
                    let mut got = label.clone();
                    let n_got = mark_ground_lanes(
                        cfg,
                        (rows, cols),
                        &xyzr,
                        &mut scratch,
                        (w, norm),
                        &mut got,
                        (u32::MAX, 7),
                    )
                    .expect("this CPU has the lanes");
                    assert_eq!(got, want, "{rows}x{cols} seed {seed} {cfg:?}");
                    assert_eq!(n_got, n_want, "{rows}x{cols} seed {seed} {cfg:?}");
                    assert_eq!(n_got, got.iter().filter(|&&l| l == 7).count());
                    // `mark_ground` takes the streaming stage for these windows.
                    let mut via = label.clone();
                    let n_via =
                        mark_ground(cfg, rows, cols, &xyzr, &mut scratch, &mut via, u32::MAX, 7);
                    assert_eq!((via, n_via), (got.clone(), n_got));
                    compared += 1;
                    ground_seen += n_got;
                    if previous.as_ref().is_some_and(|p| *p != got) {
                        differ_between_configs += 1;
                    }
                    previous = Some(got);
                }
            }
        }
        assert_eq!(compared, windows.len() * 8 * 4 * configs.len());
        // The images have ground, and the settings change the verdicts.
        assert!(ground_seen > 40_000, "{ground_seen}");
        assert!(differ_between_configs > 120, "{differ_between_configs}");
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
