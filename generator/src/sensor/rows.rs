//! The row kernels the depth models share: the reading test and sanitising ([`valid`],
//! [`where_valid`], [`sanitize`]), the parallel frame copy ([`par_map_copy`]), per-pixel
//! noise ([`per_pixel`]), a lateral shift by bilinear/nearest resampling followed by noise
//! ([`shift_then_noise`], with [`sample_row`] and its AVX2 gather loop), and the dropout of
//! depth discontinuities ([`drop_discontinuities`], [`drop_discontinuities_or`]). Rows run in
//! parallel, each inside `simd::widest`; random numbers come from row `v`'s stream of the
//! seed, so the result does not depend on the thread count. The AVX2 and baseline paths give
//! the same bits (see `simd`).

use bico_dataset::DepthMap;

use super::{simd, RowNormals};

/// `f` of every element of `src` into a new vector, in parallel blocks (the copy and the page
/// faults of a fresh frame-sized buffer then use every core).
pub(crate) fn par_map_copy<T, F>(src: &[T], f: F) -> Vec<T>
where
    T: Copy + Default + Send + Sync,
    F: Fn(T) -> T + Sync,
{
    use rayon::prelude::*;
    const BLOCK: usize = 1 << 14;
    let mut out = vec![T::default(); src.len()];
    out.par_chunks_mut(BLOCK)
        .zip(src.par_chunks(BLOCK))
        .for_each(|(o, s)| {
            for (o, s) in o.iter_mut().zip(s) {
                *o = f(*s);
            }
        });
    out
}

/// True for a depth reading (finite and > 0): the bit patterns 1 ..= 0x7F7F_FFFF. One integer
/// compare and no branch, so loops over rows vectorise.
#[inline(always)]
pub(crate) fn valid(z: f32) -> bool {
    z.to_bits().wrapping_sub(1) < 0x7F7F_FFFF
}

/// `value` where `z` is a reading ([`valid`]), else 0, as a bit mask (no branch).
#[inline(always)]
pub(crate) fn where_valid(z: f32, value: f32) -> f32 {
    let keep = (valid(z) as u32).wrapping_neg();
    f32::from_bits(value.to_bits() & keep)
}

/// `z` if it is a valid reading, else 0 (noise never produces NaN or negative depth).
#[inline(always)]
pub(crate) fn sanitize(z: f32) -> f32 {
    where_valid(z, z)
}

/// Samples `src` at the sub-pixel positions `(u + dx[u], v + dy[u])` of row `v`, clamped to
/// the image, into `out`: bilinear when all four neighbours hold readings, otherwise the
/// nearest pixel (so resampling never blends a surface with "no reading" and never invents a
/// reading between holes). A vectorised pass first turns the positions into the top-left
/// index, the right and lower neighbours' indices (in `idx`, three rows of scratch) and the
/// fractions (written over `dx`, `dy`); the loads then run as a scalar loop. `dx`, `dy`, `out`
/// have the row's length.
#[inline(always)]
#[allow(unsafe_code)] // the AVX2 gather loop, behind a runtime check
pub(crate) fn sample_row(
    src: &DepthMap,
    v: usize,
    dx: &mut [f32],
    dy: &mut [f32],
    idx: &mut [u32],
    out: &mut [f32],
) {
    let (w, h) = (src.width as usize, src.height as usize);
    let (i00, rest) = idx.split_at_mut(w);
    let (i01, i10) = rest.split_at_mut(w);
    let (wm, hm) = ((w - 1) as f32, (h - 1) as f32);
    let (wi, hi) = ((w - 1) as u32, (h - 1) as u32);
    let vf = v as f32;
    // Clamped to the image (`max`/`min`, so a NaN shift samples the border instead of
    // propagating), split into the integer part and the fraction. `floor` gives ⌊x⌋ as a
    // float and an integer for x ≥ 0; the pass is written with float and integer operations
    // that have vector forms, so that it vectorises.
    #[inline(always)]
    fn pass(
        dx: &mut [f32],
        dy: &mut [f32],
        idx: (&mut [u32], &mut [u32], &mut [u32]),
        (w, wm, hm, wi, hi, vf): (u32, f32, f32, u32, u32, f32),
        floor: impl Fn(f32) -> (f32, u32),
    ) {
        let (i00, i01, i10) = idx;
        for (u, ((fx, fy), (a, (b, c)))) in dx
            .iter_mut()
            .zip(dy.iter_mut())
            .zip(i00.iter_mut().zip(i01.iter_mut().zip(i10.iter_mut())))
            .enumerate()
        {
            let x = ((u as i32) as f32 + *fx).max(0.0).min(wm);
            let y = (vf + *fy).max(0.0).min(hm);
            let ((xf, x0), (yf, y0)) = (floor(x), floor(y));
            let (x1, y1) = ((x0 + 1).min(wi), (y0 + 1).min(hi));
            *fx = x - xf;
            *fy = y - yf;
            *a = y0 * w + x0;
            *b = y0 * w + x1;
            *c = y1 * w + x0;
        }
    }
    let geometry = (w as u32, wm, hm, wi, hi, vf);
    if w.max(h) < 1 << 22 {
        // Round to nearest by adding and subtracting 2²³ (exact for 0 ≤ x < 2²²), then step
        // down where that rounded up; the integer is read off the bits of ⌊x⌋ + 2²³. No libm
        // call on baseline x86-64, and no saturating float-to-int conversion (which the
        // compiler leaves scalar).
        const M: f32 = 8_388_608.0;
        let floor = |x: f32| {
            let r = (x + M) - M;
            let f = if r > x { r - 1.0 } else { r };
            (f, (f + M).to_bits() - M.to_bits())
        };
        pass(dx, dy, (i00, i01, i10), geometry, floor);
    } else {
        // Truncation is floor for x ≥ 0.
        pass(dx, dy, (i00, i01, i10), geometry, |x| {
            let i = x as i32 as u32;
            (i as f32, i)
        });
    }
    let d = &src.data[..w * h];
    // Every index is below w·h by construction; the `min`s say so to the compiler, which then
    // drops the bounds checks and (with AVX2, see `simd`) turns the loads into gathers.
    let last = w * h - 1;
    #[allow(unused_mut)]
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    {
        if bico_dataset::simd::avx2() {
            // SAFETY: `bico_dataset::simd::avx2()` returned true just above, so the CPU supports
            // AVX2, the only requirement of the `target_feature(enable = "avx2")` function.
            done = unsafe { sample_loads_avx2(d, dx, dy, i00, i01, i10, out) };
        }
    }
    for ((o, (fx, fy)), (a, (b, c))) in out[done..]
        .iter_mut()
        .zip(dx[done..].iter().zip(dy[done..].iter()))
        .zip(
            i00[done..]
                .iter()
                .zip(i01[done..].iter().zip(i10[done..].iter())),
        )
    {
        let (a, b, c) = (*a as usize, *b as usize, *c as usize);
        let e = (c + b - a).min(last);
        let (za, zb, zc, ze) = (d[a.min(last)], d[b.min(last)], d[c.min(last)], d[e]);
        let (fx, fy) = (*fx, *fy);
        let top = za + (zb - za) * fx;
        let bot = zc + (ze - zc) * fx;
        let bilinear = top + (bot - top) * fy;
        let top_near = if fx < 0.5 { za } else { zb };
        let bot_near = if fx < 0.5 { zc } else { ze };
        let nearest = if fy < 0.5 { top_near } else { bot_near };
        // `> 0` is enough here: a non-finite value that slips through is sanitised by callers.
        // Non-short-circuit `&`: a select, not a branch.
        let all = (za > 0.0) & (zb > 0.0) & (zc > 0.0) & (ze > 0.0);
        *o = if all { bilinear } else { nearest };
    }
}

/// The loads and the blend of [`sample_row`] eight pixels at a time with AVX2 gathers (the
/// compiler does not emit gathers for the plain loop on a generic x86-64 target): the same
/// operations in the same order, so the same bits. Returns how many leading pixels it did (a
/// multiple of 8; 0 when the frame is too large for 32-bit gather offsets).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)] // unaligned loads and gathers inside the slices' bounds
fn sample_loads_avx2(
    d: &[f32],
    fx: &[f32],
    fy: &[f32],
    i00: &[u32],
    i01: &[u32],
    i10: &[u32],
    out: &mut [f32],
) -> usize {
    use std::arch::x86_64::*;
    // `c + b − a` must fit in an i32 lane.
    if d.is_empty() || d.len() > 1 << 30 {
        return 0;
    }
    let n = out
        .len()
        .min(fx.len())
        .min(fy.len())
        .min(i00.len())
        .min(i01.len())
        .min(i10.len());
    let full = n / 8 * 8;
    let last = _mm256_set1_epi32(d.len() as i32 - 1);
    let (zero, half) = (_mm256_setzero_ps(), _mm256_set1_ps(0.5));
    let mut k = 0;
    while k < full {
        // SAFETY: k + 8 ≤ full ≤ every slice's length, so the unaligned loads and the store stay
        // inside their slices; every gathered index is clamped to [0, d.len() − 1] (the indices
        // are below 2³⁰, so they are non-negative as i32 and c + b − a does not overflow).
        unsafe {
            let ld = |s: &[u32]| _mm256_loadu_si256(s.as_ptr().add(k) as *const __m256i);
            let (a, b, c) = (ld(i00), ld(i01), ld(i10));
            let e = _mm256_min_epi32(_mm256_sub_epi32(_mm256_add_epi32(c, b), a), last);
            let g = |i: __m256i| _mm256_i32gather_ps::<4>(d.as_ptr(), _mm256_min_epi32(i, last));
            let (za, zb, zc, ze) = (g(a), g(b), g(c), g(e));
            let fxv = _mm256_loadu_ps(fx.as_ptr().add(k));
            let fyv = _mm256_loadu_ps(fy.as_ptr().add(k));
            let top = _mm256_add_ps(za, _mm256_mul_ps(_mm256_sub_ps(zb, za), fxv));
            let bot = _mm256_add_ps(zc, _mm256_mul_ps(_mm256_sub_ps(ze, zc), fxv));
            let bilinear = _mm256_add_ps(top, _mm256_mul_ps(_mm256_sub_ps(bot, top), fyv));
            // blendv(x, y, m) = m ? y : x.
            let left = _mm256_cmp_ps::<_CMP_LT_OQ>(fxv, half);
            let top_near = _mm256_blendv_ps(zb, za, left);
            let bot_near = _mm256_blendv_ps(ze, zc, left);
            let upper = _mm256_cmp_ps::<_CMP_LT_OQ>(fyv, half);
            let nearest = _mm256_blendv_ps(bot_near, top_near, upper);
            let pos = |z: __m256| _mm256_cmp_ps::<_CMP_GT_OQ>(z, zero);
            let all = _mm256_and_ps(
                _mm256_and_ps(pos(za), pos(zb)),
                _mm256_and_ps(pos(zc), pos(ze)),
            );
            let z = _mm256_blendv_ps(nearest, bilinear, all);
            _mm256_storeu_ps(out.as_mut_ptr().add(k), z);
        }
        k += 8;
    }
    full
}

/// Per-pixel Gaussian lateral shift followed by per-pixel noise, in one sweep: output pixel
/// `(u, v)` first takes the value of the current depth at `(u + σ·n_u, v + σ·n_v)` (see
/// [`sample_row`]) with `σ = sigma_px(q)` pixels and `n_u, n_v ~ N(0, 1)`, then, if that is
/// a reading `z`, becomes `noise(q, z, g)` (sanitised) with `g ~ N(0, 1)`. `q` is a per-pixel
/// quantity (e.g. the incidence angle) that `row_setup(v, buf)` writes for the `width` pixels
/// of row `v` before the row is processed. All draws come from row `v`'s stream of `seed`: a
/// pair per pixel for the shift, then one normal per pixel for the noise (pixels without a
/// reading draw theirs too, so every draw sits at a fixed place). Reads a snapshot of the
/// depth, so shifts do not cascade. Each stage of a row is its own loop over row buffers; all
/// but the resampling vectorise.
pub(crate) fn shift_then_noise<R, S, N>(
    depth: &mut DepthMap,
    seed: u64,
    row_setup: R,
    sigma_px: S,
    noise: N,
) where
    R: Fn(usize, &mut [f32]) + Sync,
    S: Fn(f32) -> f32 + Sync + Clone,
    N: Fn(f32, f32, f32) -> f32 + Sync + Clone,
{
    use rayon::prelude::*;
    let w = depth.width as usize;
    if w == 0 || depth.height == 0 {
        return;
    }
    // The snapshot buffer is the calling thread's, kept between calls (taken out of the cell,
    // so a nested call on this thread, e.g. from a stolen rayon task, just allocates its own).
    let mut data = SNAPSHOT.take();
    if data.len() != depth.data.len() {
        data.clear();
        data.resize(depth.data.len(), 0.0);
    }
    data.par_chunks_mut(1 << 14)
        .zip(depth.data.par_chunks(1 << 14))
        .for_each(|(o, s)| o.copy_from_slice(s));
    let src = DepthMap {
        width: depth.width,
        height: depth.height,
        data,
    };
    depth.data.par_chunks_mut(w).enumerate().for_each_init(
        || (vec![0.0f32; 4 * w], vec![0u32; 3 * w]),
        |(buf, idx), (v, row)| {
            // Local copies: what they capture then lives in registers, not behind a pointer
            // the row stores might alias, and the loops vectorise.
            let (sigma_px, noise) = (sigma_px.clone(), noise.clone());
            let (aux, rest) = buf.split_at_mut(w);
            let (du, rest) = rest.split_at_mut(w);
            let (dv, g) = rest.split_at_mut(w);
            simd::widest(
                #[inline(always)]
                || {
                    row_setup(v, aux);
                    let mut n = RowNormals::for_row(seed, v as u32);
                    n.fill_pairs(du, dv);
                    for (q, (a, b)) in aux.iter().zip(du.iter_mut().zip(dv.iter_mut())) {
                        let s = sigma_px(*q);
                        *a *= s;
                        *b *= s;
                    }
                    sample_row(&src, v, du, dv, idx, row);
                    n.fill(g);
                    for (out, (q, g)) in row.iter_mut().zip(aux.iter().zip(g.iter())) {
                        let z = *out;
                        *out = where_valid(z, sanitize(noise(*q, z, *g)));
                    }
                },
            )
        },
    );
    SNAPSHOT.set(src.data);
}

thread_local! {
    /// [`shift_then_noise`]'s copy of the frame, reused by the next call on the same thread so
    /// that a run does not fault in a fresh frame-sized buffer per model and frame.
    static SNAPSHOT: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// Replaces every valid pixel `z` by `f(z, g)` (sanitised: ≤ 0 or NaN becomes 0), `g ~ N(0, 1)`
/// from row `v`'s stream of `seed`, one per pixel (at its column's place in the stream, whether
/// or not the pixel holds a reading), in parallel over rows. Pixels without a reading become 0.
/// `f` should be branch-free arithmetic: the row loop then vectorises.
pub(crate) fn per_pixel<F>(depth: &mut DepthMap, seed: u64, f: F)
where
    F: Fn(f32, f32) -> f32 + Sync + Clone,
{
    use rayon::prelude::*;
    let w = depth.width as usize;
    if w == 0 {
        return;
    }
    depth.data.par_chunks_mut(w).enumerate().for_each_init(
        || vec![0.0f32; w],
        |g, (v, row)| {
            let f = f.clone(); // see shift_then_noise
            simd::widest(
                #[inline(always)]
                || {
                    RowNormals::for_row(seed, v as u32).fill(g);
                    for (z, g) in row.iter_mut().zip(g.iter()) {
                        *z = where_valid(*z, sanitize(f(*z, *g)));
                    }
                },
            )
        },
    );
}

/// Sets to 0 every valid pixel whose 3×3 neighbourhood (valid readings only, centre included,
/// clamped at the border) spans more than `threshold_m` metres (max − min), judged on the
/// depth as it is before any pixel is dropped.
pub(crate) fn drop_discontinuities(depth: &mut DepthMap, threshold_m: f32) {
    drop_discontinuities_or(depth, threshold_m, |_, _| {});
}

/// Rows per parallel task of [`drop_discontinuities_or`].
const EDGE_BLOCK_ROWS: usize = 16;

/// [`drop_discontinuities`], then `extra(v, row)` on each output row `v` (it may set more
/// pixels to 0). In place, without a copy of the frame: rows go in blocks of
/// [`EDGE_BLOCK_ROWS`] to parallel tasks, each task walks its rows top to bottom keeping the
/// untouched copy of the row above, and the rows just outside each block are copied before any
/// task starts. Per row a vertical then a horizontal 3-tap min/max, branch-free so it
/// vectorises.
pub(crate) fn drop_discontinuities_or<F>(depth: &mut DepthMap, threshold_m: f32, extra: F)
where
    F: Fn(usize, &mut [f32]) + Sync,
{
    use rayon::prelude::*;
    let (w, h) = (depth.width as usize, depth.height as usize);
    if w == 0 || h == 0 || depth.data.len() != w * h {
        return;
    }
    let block = EDGE_BLOCK_ROWS;
    // halo[2b] / halo[2b + 1]: the untouched rows just above / below block b (clamped).
    let blocks = h.div_ceil(block);
    let mut halo = vec![0.0f32; 2 * blocks * w];
    for (b, two) in halo.chunks_exact_mut(2 * w).enumerate() {
        let above = (b * block).saturating_sub(1);
        let below = ((b + 1) * block).min(h - 1);
        two[..w].copy_from_slice(&depth.data[above * w..][..w]);
        two[w..].copy_from_slice(&depth.data[below * w..][..w]);
    }
    depth
        .data
        .par_chunks_mut(block * w)
        .zip(halo.par_chunks(2 * w))
        .enumerate()
        .for_each_init(
            || vec![0.0f32; 4 * w],
            |buf, (b, (rows, two))| {
                simd::widest(
                    #[inline(always)]
                    || {
                        let thr = threshold_m; // a register, not a load per pixel
                        let (prev, rest) = buf.split_at_mut(w);
                        let (cur, rest) = rest.split_at_mut(w);
                        let (lo, hi) = rest.split_at_mut(w);
                        prev.copy_from_slice(&two[..w]);
                        let n = rows.len() / w;
                        for r in 0..n {
                            let v = b * block + r;
                            let (this, below) = rows[r * w..].split_at_mut(w);
                            cur.copy_from_slice(this);
                            // The row below: untouched yet inside the block, else the halo copy (the
                            // last image row is its own neighbour).
                            let next: &[f32] = if r + 1 < n {
                                &below[..w]
                            } else if v + 1 < h {
                                &two[w..]
                            } else {
                                &cur[..]
                            };
                            let above: &[f32] = if v == 0 { &cur[..] } else { &prev[..] };
                            discontinuity_row(above, cur, next, lo, hi, thr, this);
                            extra(v, &mut rows[r * w..][..w]);
                            prev.copy_from_slice(cur);
                        }
                    },
                )
            },
        );
}

/// One output row of [`drop_discontinuities_or`] from the untouched rows above (`r0`), at
/// (`r1`) and below (`r2`), with scratch rows `lo`, `hi`.
#[inline(always)]
fn discontinuity_row(
    r0: &[f32],
    r1: &[f32],
    r2: &[f32],
    lo: &mut [f32],
    hi: &mut [f32],
    threshold_m: f32,
    out: &mut [f32],
) {
    let w = r1.len();
    let low = |z: f32| if valid(z) { z } else { f32::INFINITY };
    let high = |z: f32| if valid(z) { z } else { f32::NEG_INFINITY };
    for (((l, hv), a), (b, c)) in lo
        .iter_mut()
        .zip(hi.iter_mut())
        .zip(r0)
        .zip(r1.iter().zip(r2))
    {
        *l = low(*a).min(low(*b)).min(low(*c));
        *hv = high(*a).max(high(*b)).max(high(*c));
    }
    let judge = |z: f32, mn: f32, mx: f32| {
        let keep = (!(valid(z) & (mx - mn > threshold_m)) as u32).wrapping_neg();
        f32::from_bits(z.to_bits() & keep)
    };
    // Column u spans u − 1 ..= u + 1, clamped: the ends by hand, the interior by three shifted
    // slices.
    if w == 1 {
        out[0] = judge(r1[0], lo[0], hi[0]);
        return;
    }
    out[0] = judge(r1[0], lo[0].min(lo[1]), hi[0].max(hi[1]));
    out[w - 1] = judge(
        r1[w - 1],
        lo[w - 2].min(lo[w - 1]),
        hi[w - 2].max(hi[w - 1]),
    );
    let n = w - 2;
    let (l0, l1, l2) = (&lo[..n], &lo[1..n + 1], &lo[2..]);
    let (h0, h1, h2) = (&hi[..n], &hi[1..n + 1], &hi[2..]);
    for (u, o) in out[1..w - 1].iter_mut().enumerate() {
        *o = judge(
            r1[u + 1],
            l0[u].min(l1[u]).min(l2[u]),
            h0[u].max(h1[u]).max(h2[u]),
        );
    }
}
