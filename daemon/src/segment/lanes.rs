//! The register operations of the streaming ground stage
//! ([`super::ground::mark_ground_streaming`], one column per lane) and of the projection
//! of unordered clouds ([`super::cells_by_lanes`], one point per lane): [`Avx2`] (eight
//! lanes, x86_64) and [`Neon`] (four lanes, aarch64). Each method is one or two
//! instructions (a gather a few); each stage is written once over them, so both backends
//! run the same arithmetic in the same order (the scalar form's, without fused
//! multiply-adds).

/// Whether this CPU has the lanes: AVX2 and POPCNT on x86-64 (detected), NEON on aarch64
/// (every aarch64 CPU has it).
pub(super) fn has_lanes() -> bool {
    #[cfg(target_arch = "x86_64")]
    let has = std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("popcnt");
    #[cfg(target_arch = "aarch64")]
    let has = true;
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    let has = false;
    has
}

/// The most lanes of any backend: the scratch rows and lists are sized for it.
pub(super) const MAX_LANES: usize = 8;

/// A register of [`Lanes::N`] lanes of `f32` ([`Lanes::F`]), of lane masks (all bits set
/// or clear, [`Lanes::M`]) or of `u32` ([`Lanes::U`]).
///
/// # Safety
/// Every method needs the backend's CPU features ([`Avx2`]: AVX2 and POPCNT; [`Neon`]:
/// NEON, which every aarch64 CPU has); the caller guarantees them. The methods are
/// `#[inline(always)]`, so that they are inlined into the function that enables the
/// features, and the intrinsics with them.
pub(super) trait Lanes {
    /// Lanes per register (at most [`MAX_LANES`]).
    const N: usize;
    type F: Copy;
    type M: Copy;
    type U: Copy;
    unsafe fn splat(v: f32) -> Self::F;
    unsafe fn splat_u(v: u32) -> Self::U;
    /// 0, 1, …, N − 1.
    unsafe fn iota() -> Self::U;
    /// The x, y and z of records `p[..N]` (cells or points: x, y, z and a fourth value).
    unsafe fn load_xyz(p: &[[f32; 4]]) -> (Self::F, Self::F, Self::F);
    /// The x, y and z of cells `p[..N]`, and where `l[..N]` is not `empty` (a return).
    #[inline(always)]
    unsafe fn load_cells(
        p: &[[f32; 4]],
        l: &[u32],
        empty: Self::U,
    ) -> (Self::F, Self::F, Self::F, Self::M) {
        // SAFETY: the caller guarantees the backend's features.
        unsafe {
            let (x, y, z) = Self::load_xyz(p);
            let l = Self::load_u(&l[..Self::N]);
            (x, y, z, Self::not(Self::eq_u(l, empty)))
        }
    }
    /// `u32`s `v[..N]`.
    unsafe fn load_u(v: &[u32]) -> Self::U;
    unsafe fn not(m: Self::M) -> Self::M;
    /// Truncated toward zero, for values in `0..2³¹`.
    unsafe fn trunc_u(a: Self::F) -> Self::U;
    /// Each lane's entry `table[i]` (an index past the end reads the last entry), as its
    /// first and second values. `table` is not empty.
    unsafe fn gather2(table: &[[f32; 2]], i: Self::U) -> (Self::F, Self::F);
    /// Each lane's entry `table[i]` (an index past the end reads the last entry).
    /// `table` is not empty.
    unsafe fn gather_u(table: &[u32], i: Self::U) -> Self::U;
    unsafe fn add(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn sub(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn mul(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn div(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn sqrt(a: Self::F) -> Self::F;
    unsafe fn abs(a: Self::F) -> Self::F;
    /// `a < b` (false where either is NaN).
    unsafe fn lt(a: Self::F, b: Self::F) -> Self::M;
    /// `a <= b` (false where either is NaN).
    unsafe fn le(a: Self::F, b: Self::F) -> Self::M;
    /// `a > b` (false where either is NaN).
    unsafe fn gt(a: Self::F, b: Self::F) -> Self::M;
    unsafe fn and(a: Self::M, b: Self::M) -> Self::M;
    unsafe fn or(a: Self::M, b: Self::M) -> Self::M;
    /// `a & !b`.
    unsafe fn and_not(a: Self::M, b: Self::M) -> Self::M;
    /// `v` in the lanes of `m`, +0 elsewhere.
    unsafe fn keep(m: Self::M, v: Self::F) -> Self::F;
    /// `t` in the lanes of `m`, `f` elsewhere.
    unsafe fn select(m: Self::M, t: Self::F, f: Self::F) -> Self::F;
    /// `t` in the lanes of `m`, `f` elsewhere.
    unsafe fn select_u(m: Self::M, t: Self::U, f: Self::U) -> Self::U;
    unsafe fn eq_u(a: Self::U, b: Self::U) -> Self::M;
    /// `a < b`, for values below 2³¹.
    unsafe fn lt_u(a: Self::U, b: Self::U) -> Self::M;
    unsafe fn add_u(a: Self::U, b: Self::U) -> Self::U;
    /// The low 32 bits of `a · b`.
    unsafe fn mul_u(a: Self::U, b: Self::U) -> Self::U;
    /// `n + 1` in the lanes of `m`, `n` elsewhere.
    unsafe fn inc_where(n: Self::U, m: Self::M) -> Self::U;
    /// The lanes to `out[..N]`.
    unsafe fn store(v: Self::F, out: &mut [f32; MAX_LANES]);
    unsafe fn load(v: &[f32; MAX_LANES]) -> Self::F;
    /// A mask's bits to `out[..N]`, as f32 bit patterns.
    unsafe fn store_m(m: Self::M, out: &mut [f32; MAX_LANES]);
    unsafe fn load_m(v: &[f32; MAX_LANES]) -> Self::M;
    /// Bit `i` set where lane `i` of `m` is.
    unsafe fn bits(m: Self::M) -> u32;
    /// The lanes of `v` whose bit is set in `bits` to the front of `out[..N]`, in order
    /// (what follows them there is unspecified).
    unsafe fn pack(bits: u32, v: Self::U, out: &mut [u32]);
    #[inline(always)]
    unsafe fn f32s(v: Self::F) -> [f32; MAX_LANES] {
        let mut out = [0.0; MAX_LANES];
        // SAFETY: the caller guarantees the backend's features.
        unsafe { Self::store(v, &mut out) };
        out
    }
    unsafe fn u32s(v: Self::U) -> [u32; MAX_LANES];
}

/// Eight lanes of AVX2 (x86_64 with AVX2 and POPCNT). Masks live in float registers, as
/// the compares and blends that make and use them do.
#[cfg(target_arch = "x86_64")]
pub(super) struct Avx2;

/// For each mask of eight lanes, the indices of its set lanes in order, then zeros: a
/// permutation that moves the set lanes to the front.
#[cfg(target_arch = "x86_64")]
static LEFT_PACK: [[u32; 8]; 256] = {
    let mut table = [[0u32; 8]; 256];
    let mut mask = 0;
    while mask < 256 {
        let (mut lane, mut at) = (0, 0);
        while lane < 8 {
            if mask & (1 << lane) != 0 {
                table[mask][at] = lane as u32;
                at += 1;
            }
            lane += 1;
        }
        mask += 1;
    }
    table
};

#[cfg(target_arch = "x86_64")]
impl Lanes for Avx2 {
    const N: usize = 8;
    type F = std::arch::x86_64::__m256;
    type M = std::arch::x86_64::__m256;
    type U = std::arch::x86_64::__m256i;

    #[inline(always)]
    unsafe fn splat(v: f32) -> Self::F {
        // SAFETY (here and below): the caller guarantees AVX2 and POPCNT; the loads and
        // stores are of slices checked to hold the lanes.
        unsafe { std::arch::x86_64::_mm256_set1_ps(v) }
    }
    #[inline(always)]
    unsafe fn splat_u(v: u32) -> Self::U {
        unsafe { std::arch::x86_64::_mm256_set1_epi32(v as i32) }
    }
    #[inline(always)]
    unsafe fn iota() -> Self::U {
        unsafe { std::arch::x86_64::_mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7) }
    }
    #[inline(always)]
    unsafe fn load_xyz(p: &[[f32; 4]]) -> (Self::F, Self::F, Self::F) {
        use std::arch::x86_64::*;
        let p = &p[..8];
        unsafe {
            let q = |i: usize| _mm_loadu_ps(p[i].as_ptr());
            let v0 = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(q(0)), q(4));
            let v1 = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(q(1)), q(5));
            let v2 = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(q(2)), q(6));
            let v3 = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(q(3)), q(7));
            // Lanes of x, y and z (records 0–3 in the low half, 4–7 in the high half).
            let (t0, t1) = (_mm256_unpacklo_ps(v0, v1), _mm256_unpacklo_ps(v2, v3));
            let t2 = _mm256_unpackhi_ps(v0, v1);
            let t3 = _mm256_unpackhi_ps(v2, v3);
            let x = _mm256_shuffle_ps::<0x44>(t0, t1);
            let y = _mm256_shuffle_ps::<0xEE>(t0, t1);
            let z = _mm256_shuffle_ps::<0x44>(t2, t3);
            (x, y, z)
        }
    }
    #[inline(always)]
    unsafe fn load_u(v: &[u32]) -> Self::U {
        let v = &v[..8];
        unsafe { std::arch::x86_64::_mm256_loadu_si256(v.as_ptr().cast()) }
    }
    #[inline(always)]
    unsafe fn not(m: Self::M) -> Self::M {
        use std::arch::x86_64::*;
        unsafe { _mm256_xor_ps(m, _mm256_castsi256_ps(_mm256_set1_epi32(-1))) }
    }
    #[inline(always)]
    unsafe fn trunc_u(a: Self::F) -> Self::U {
        unsafe { std::arch::x86_64::_mm256_cvttps_epi32(a) }
    }
    #[inline(always)]
    unsafe fn gather2(table: &[[f32; 2]], i: Self::U) -> (Self::F, Self::F) {
        use std::arch::x86_64::*;
        assert!(!table.is_empty() && table.len() <= i32::MAX as usize);
        unsafe {
            // In bounds: the index is clamped to the last entry (an unsigned minimum).
            let i = _mm256_min_epu32(i, _mm256_set1_epi32((table.len() - 1) as i32));
            let base = table.as_ptr().cast::<f32>();
            (
                _mm256_i32gather_ps::<8>(base, i),
                _mm256_i32gather_ps::<8>(base.add(1), i),
            )
        }
    }
    #[inline(always)]
    unsafe fn gather_u(table: &[u32], i: Self::U) -> Self::U {
        use std::arch::x86_64::*;
        assert!(!table.is_empty() && table.len() <= i32::MAX as usize);
        unsafe {
            // In bounds: the index is clamped to the last entry (an unsigned minimum).
            let i = _mm256_min_epu32(i, _mm256_set1_epi32((table.len() - 1) as i32));
            _mm256_i32gather_epi32::<4>(table.as_ptr().cast(), i)
        }
    }
    #[inline(always)]
    unsafe fn add(a: Self::F, b: Self::F) -> Self::F {
        unsafe { std::arch::x86_64::_mm256_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn sub(a: Self::F, b: Self::F) -> Self::F {
        unsafe { std::arch::x86_64::_mm256_sub_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mul(a: Self::F, b: Self::F) -> Self::F {
        unsafe { std::arch::x86_64::_mm256_mul_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn div(a: Self::F, b: Self::F) -> Self::F {
        unsafe { std::arch::x86_64::_mm256_div_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn sqrt(a: Self::F) -> Self::F {
        unsafe { std::arch::x86_64::_mm256_sqrt_ps(a) }
    }
    #[inline(always)]
    unsafe fn abs(a: Self::F) -> Self::F {
        use std::arch::x86_64::*;
        unsafe { _mm256_andnot_ps(_mm256_set1_ps(-0.0), a) }
    }
    #[inline(always)]
    unsafe fn lt(a: Self::F, b: Self::F) -> Self::M {
        use std::arch::x86_64::*;
        unsafe { _mm256_cmp_ps::<_CMP_LT_OQ>(a, b) }
    }
    #[inline(always)]
    unsafe fn le(a: Self::F, b: Self::F) -> Self::M {
        use std::arch::x86_64::*;
        unsafe { _mm256_cmp_ps::<_CMP_LE_OQ>(a, b) }
    }
    #[inline(always)]
    unsafe fn gt(a: Self::F, b: Self::F) -> Self::M {
        use std::arch::x86_64::*;
        unsafe { _mm256_cmp_ps::<_CMP_GT_OQ>(a, b) }
    }
    #[inline(always)]
    unsafe fn and(a: Self::M, b: Self::M) -> Self::M {
        unsafe { std::arch::x86_64::_mm256_and_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn or(a: Self::M, b: Self::M) -> Self::M {
        unsafe { std::arch::x86_64::_mm256_or_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn and_not(a: Self::M, b: Self::M) -> Self::M {
        unsafe { std::arch::x86_64::_mm256_andnot_ps(b, a) }
    }
    #[inline(always)]
    unsafe fn keep(m: Self::M, v: Self::F) -> Self::F {
        unsafe { std::arch::x86_64::_mm256_and_ps(m, v) }
    }
    #[inline(always)]
    unsafe fn select(m: Self::M, t: Self::F, f: Self::F) -> Self::F {
        unsafe { std::arch::x86_64::_mm256_blendv_ps(f, t, m) }
    }
    #[inline(always)]
    unsafe fn select_u(m: Self::M, t: Self::U, f: Self::U) -> Self::U {
        use std::arch::x86_64::*;
        unsafe {
            _mm256_castps_si256(_mm256_blendv_ps(
                _mm256_castsi256_ps(f),
                _mm256_castsi256_ps(t),
                m,
            ))
        }
    }
    #[inline(always)]
    unsafe fn eq_u(a: Self::U, b: Self::U) -> Self::M {
        use std::arch::x86_64::*;
        unsafe { _mm256_castsi256_ps(_mm256_cmpeq_epi32(a, b)) }
    }
    #[inline(always)]
    unsafe fn lt_u(a: Self::U, b: Self::U) -> Self::M {
        use std::arch::x86_64::*;
        // Signed, as AVX2 compares: the same for values below 2³¹.
        unsafe { _mm256_castsi256_ps(_mm256_cmpgt_epi32(b, a)) }
    }
    #[inline(always)]
    unsafe fn add_u(a: Self::U, b: Self::U) -> Self::U {
        unsafe { std::arch::x86_64::_mm256_add_epi32(a, b) }
    }
    #[inline(always)]
    unsafe fn mul_u(a: Self::U, b: Self::U) -> Self::U {
        unsafe { std::arch::x86_64::_mm256_mullo_epi32(a, b) }
    }
    #[inline(always)]
    unsafe fn inc_where(n: Self::U, m: Self::M) -> Self::U {
        use std::arch::x86_64::*;
        // A set lane is −1 as an integer.
        unsafe { _mm256_sub_epi32(n, _mm256_castps_si256(m)) }
    }
    #[inline(always)]
    unsafe fn store(v: Self::F, out: &mut [f32; MAX_LANES]) {
        unsafe { std::arch::x86_64::_mm256_storeu_ps(out.as_mut_ptr(), v) }
    }
    #[inline(always)]
    unsafe fn load(v: &[f32; MAX_LANES]) -> Self::F {
        unsafe { std::arch::x86_64::_mm256_loadu_ps(v.as_ptr()) }
    }
    #[inline(always)]
    unsafe fn store_m(m: Self::M, out: &mut [f32; MAX_LANES]) {
        unsafe { Self::store(m, out) }
    }
    #[inline(always)]
    unsafe fn load_m(v: &[f32; MAX_LANES]) -> Self::M {
        unsafe { Self::load(v) }
    }
    #[inline(always)]
    unsafe fn bits(m: Self::M) -> u32 {
        unsafe { std::arch::x86_64::_mm256_movemask_ps(m) as u32 }
    }
    #[inline(always)]
    unsafe fn pack(bits: u32, v: Self::U, out: &mut [u32]) {
        use std::arch::x86_64::*;
        let out = &mut out[..8];
        unsafe {
            let order = _mm256_loadu_si256(LEFT_PACK[bits as usize & 0xff].as_ptr().cast());
            _mm256_storeu_si256(
                out.as_mut_ptr().cast(),
                _mm256_permutevar8x32_epi32(v, order),
            );
        }
    }
    #[inline(always)]
    unsafe fn u32s(v: Self::U) -> [u32; MAX_LANES] {
        let mut out = [0u32; MAX_LANES];
        unsafe { std::arch::x86_64::_mm256_storeu_si256(out.as_mut_ptr().cast(), v) };
        out
    }
}

/// Four lanes of NEON (aarch64, whose every CPU has it). Masks are `u32` lanes, as the
/// compares give them.
#[cfg(target_arch = "aarch64")]
pub(super) struct Neon;

/// For each mask of four lanes, the bytes of its set lanes in order, then of lane 0: a
/// byte shuffle (`tbl`) that moves the set lanes to the front.
#[cfg(target_arch = "aarch64")]
static LEFT_PACK_4: [[u8; 16]; 16] = {
    let mut table = [[0u8; 16]; 16];
    let mut mask = 0;
    while mask < 16 {
        let (mut lane, mut at) = (0, 0);
        while lane < 4 {
            if mask & (1 << lane) != 0 {
                let mut b = 0;
                while b < 4 {
                    table[mask][at * 4 + b] = (lane * 4 + b) as u8;
                    b += 1;
                }
                at += 1;
            }
            lane += 1;
        }
        mask += 1;
    }
    table
};

#[cfg(target_arch = "aarch64")]
impl Lanes for Neon {
    const N: usize = 4;
    type F = std::arch::aarch64::float32x4_t;
    type M = std::arch::aarch64::uint32x4_t;
    type U = std::arch::aarch64::uint32x4_t;

    #[inline(always)]
    unsafe fn splat(v: f32) -> Self::F {
        // SAFETY (here and below): NEON is present; the loads and stores are of slices
        // checked to hold the lanes.
        unsafe { std::arch::aarch64::vdupq_n_f32(v) }
    }
    #[inline(always)]
    unsafe fn splat_u(v: u32) -> Self::U {
        unsafe { std::arch::aarch64::vdupq_n_u32(v) }
    }
    #[inline(always)]
    unsafe fn iota() -> Self::U {
        unsafe { std::arch::aarch64::vld1q_u32([0u32, 1, 2, 3].as_ptr()) }
    }
    #[inline(always)]
    unsafe fn load_xyz(p: &[[f32; 4]]) -> (Self::F, Self::F, Self::F) {
        let p = &p[..4];
        // Four records of x, y, z and a fourth value, deinterleaved.
        let v = unsafe { std::arch::aarch64::vld4q_f32(p.as_ptr().cast()) };
        (v.0, v.1, v.2)
    }
    #[inline(always)]
    unsafe fn load_u(v: &[u32]) -> Self::U {
        let v = &v[..4];
        unsafe { std::arch::aarch64::vld1q_u32(v.as_ptr()) }
    }
    #[inline(always)]
    unsafe fn not(m: Self::M) -> Self::M {
        unsafe { std::arch::aarch64::vmvnq_u32(m) }
    }
    #[inline(always)]
    unsafe fn trunc_u(a: Self::F) -> Self::U {
        unsafe { std::arch::aarch64::vcvtq_u32_f32(a) }
    }
    #[inline(always)]
    unsafe fn gather2(table: &[[f32; 2]], i: Self::U) -> (Self::F, Self::F) {
        // No gather instruction: four loads (bounds-checked, clamped to the last entry).
        let i = unsafe { Self::u32s(i) };
        let last = table.len() - 1;
        let e = |j: usize| table[(i[j] as usize).min(last)];
        let (e0, e1, e2, e3) = (e(0), e(1), e(2), e(3));
        unsafe {
            (
                std::arch::aarch64::vld1q_f32([e0[0], e1[0], e2[0], e3[0]].as_ptr()),
                std::arch::aarch64::vld1q_f32([e0[1], e1[1], e2[1], e3[1]].as_ptr()),
            )
        }
    }
    #[inline(always)]
    unsafe fn gather_u(table: &[u32], i: Self::U) -> Self::U {
        let i = unsafe { Self::u32s(i) };
        let last = table.len() - 1;
        let e = |j: usize| table[(i[j] as usize).min(last)];
        unsafe { std::arch::aarch64::vld1q_u32([e(0), e(1), e(2), e(3)].as_ptr()) }
    }
    #[inline(always)]
    unsafe fn add(a: Self::F, b: Self::F) -> Self::F {
        unsafe { std::arch::aarch64::vaddq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn sub(a: Self::F, b: Self::F) -> Self::F {
        unsafe { std::arch::aarch64::vsubq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn mul(a: Self::F, b: Self::F) -> Self::F {
        unsafe { std::arch::aarch64::vmulq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn div(a: Self::F, b: Self::F) -> Self::F {
        unsafe { std::arch::aarch64::vdivq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn sqrt(a: Self::F) -> Self::F {
        unsafe { std::arch::aarch64::vsqrtq_f32(a) }
    }
    #[inline(always)]
    unsafe fn abs(a: Self::F) -> Self::F {
        unsafe { std::arch::aarch64::vabsq_f32(a) }
    }
    #[inline(always)]
    unsafe fn lt(a: Self::F, b: Self::F) -> Self::M {
        unsafe { std::arch::aarch64::vcltq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn le(a: Self::F, b: Self::F) -> Self::M {
        unsafe { std::arch::aarch64::vcleq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn gt(a: Self::F, b: Self::F) -> Self::M {
        unsafe { std::arch::aarch64::vcgtq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn and(a: Self::M, b: Self::M) -> Self::M {
        unsafe { std::arch::aarch64::vandq_u32(a, b) }
    }
    #[inline(always)]
    unsafe fn or(a: Self::M, b: Self::M) -> Self::M {
        unsafe { std::arch::aarch64::vorrq_u32(a, b) }
    }
    #[inline(always)]
    unsafe fn and_not(a: Self::M, b: Self::M) -> Self::M {
        unsafe { std::arch::aarch64::vbicq_u32(a, b) }
    }
    #[inline(always)]
    unsafe fn keep(m: Self::M, v: Self::F) -> Self::F {
        use std::arch::aarch64::*;
        unsafe { vreinterpretq_f32_u32(vandq_u32(m, vreinterpretq_u32_f32(v))) }
    }
    #[inline(always)]
    unsafe fn select(m: Self::M, t: Self::F, f: Self::F) -> Self::F {
        unsafe { std::arch::aarch64::vbslq_f32(m, t, f) }
    }
    #[inline(always)]
    unsafe fn select_u(m: Self::M, t: Self::U, f: Self::U) -> Self::U {
        unsafe { std::arch::aarch64::vbslq_u32(m, t, f) }
    }
    #[inline(always)]
    unsafe fn eq_u(a: Self::U, b: Self::U) -> Self::M {
        unsafe { std::arch::aarch64::vceqq_u32(a, b) }
    }
    #[inline(always)]
    unsafe fn lt_u(a: Self::U, b: Self::U) -> Self::M {
        unsafe { std::arch::aarch64::vcltq_u32(a, b) }
    }
    #[inline(always)]
    unsafe fn add_u(a: Self::U, b: Self::U) -> Self::U {
        unsafe { std::arch::aarch64::vaddq_u32(a, b) }
    }
    #[inline(always)]
    unsafe fn mul_u(a: Self::U, b: Self::U) -> Self::U {
        unsafe { std::arch::aarch64::vmulq_u32(a, b) }
    }
    #[inline(always)]
    unsafe fn inc_where(n: Self::U, m: Self::M) -> Self::U {
        // A set lane is u32::MAX: subtracting it adds one.
        unsafe { std::arch::aarch64::vsubq_u32(n, m) }
    }
    #[inline(always)]
    unsafe fn store(v: Self::F, out: &mut [f32; MAX_LANES]) {
        unsafe { std::arch::aarch64::vst1q_f32(out.as_mut_ptr(), v) }
    }
    #[inline(always)]
    unsafe fn load(v: &[f32; MAX_LANES]) -> Self::F {
        unsafe { std::arch::aarch64::vld1q_f32(v.as_ptr()) }
    }
    #[inline(always)]
    unsafe fn store_m(m: Self::M, out: &mut [f32; MAX_LANES]) {
        unsafe { Self::store(std::arch::aarch64::vreinterpretq_f32_u32(m), out) }
    }
    #[inline(always)]
    unsafe fn load_m(v: &[f32; MAX_LANES]) -> Self::M {
        unsafe { std::arch::aarch64::vreinterpretq_u32_f32(Self::load(v)) }
    }
    #[inline(always)]
    unsafe fn bits(m: Self::M) -> u32 {
        use std::arch::aarch64::*;
        unsafe { vaddvq_u32(vandq_u32(m, vld1q_u32([1u32, 2, 4, 8].as_ptr()))) }
    }
    #[inline(always)]
    unsafe fn pack(bits: u32, v: Self::U, out: &mut [u32]) {
        use std::arch::aarch64::*;
        let out = &mut out[..4];
        unsafe {
            let order = vld1q_u8(LEFT_PACK_4[bits as usize & 0xf].as_ptr());
            let packed = vqtbl1q_u8(vreinterpretq_u8_u32(v), order);
            vst1q_u32(out.as_mut_ptr(), vreinterpretq_u32_u8(packed));
        }
    }
    #[inline(always)]
    unsafe fn u32s(v: Self::U) -> [u32; MAX_LANES] {
        let mut out = [0u32; MAX_LANES];
        unsafe { std::arch::aarch64::vst1q_u32(out.as_mut_ptr(), v) };
        out
    }
}
