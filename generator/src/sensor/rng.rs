//! Seeded random streams for the sensor models: uniforms and standard normals, one stream per
//! image row, drawn a whole row at a time so that the loops vectorise. It never keeps global
//! state and never reads the clock: a stream is a pure function of its seed (and row), whatever
//! thread draws it.
//!
//! [`Normals`] is the scalar stream: draw `j` (counting from 1) of a stream with key `k` is the
//! SplitMix64 finaliser (Steele, Lea & Flood 2014; passes BigCrush) of `k + j·φ` (φ the 64-bit
//! golden ratio). [`RowNormals`] is the bulk stream of one row: sixteen interleaved xoshiro128**
//! generators (Blackman & Vigna 2018; shifts, rotations, xors and additions only, which SSE2
//! runs four lanes at a time) seeded from the row's SplitMix64 stream. Both turn 63 random bits
//! into a pair of normals by the Box–Muller transform (Box & Muller 1958), with branch-free f32
//! logarithm (an atanh series), sine and cosine (Cephes' minimax polynomials), relative error
//! about 1e-7: no
//! table and no rejection, so the compiler turns the loops into SIMD code. The radius takes 31
//! random bits (|x| ≤ 6.66, a cut of the tail at probability 3e-11), the angle 32.

use std::f32::consts::FRAC_PI_4;

/// Weyl increment of SplitMix64 (the golden ratio in 64 bits).
const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64 of `seed` combined with `salt`: decorrelated sub-seeds.
pub(crate) fn mix_seed(seed: u64, salt: u64) -> u64 {
    finalise(seed ^ salt.wrapping_mul(GOLDEN), 1)
}

/// SplitMix64's output for Weyl state `key + j·φ`.
#[inline(always)]
fn finalise(key: u64, j: u64) -> u64 {
    let mut z = key.wrapping_add(j.wrapping_mul(GOLDEN));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// One seeded stream of uniforms and standard normals (see the module doc).
pub(crate) struct Normals {
    key: u64,
    /// Draws taken so far.
    drawn: u64,
}

impl Normals {
    /// The stream started from `seed` (any value).
    pub(crate) fn from_seed(seed: u64) -> Self {
        Self {
            key: mix_seed(seed, 0x5EED),
            drawn: 0,
        }
    }

    /// The stream of image row `row` under `seed`.
    pub(crate) fn for_row(seed: u64, row: u32) -> Self {
        Self {
            key: mix_seed(seed, 0x1_0000_0000 + row as u64),
            drawn: 0,
        }
    }

    /// The next 64 random bits.
    #[inline(always)]
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.drawn += 1;
        finalise(self.key, self.drawn)
    }

    /// Uniform in `[0, 1)`, 53 bits.
    #[inline]
    pub(crate) fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// One N(0, 1) sample (the first of a Box–Muller pair; the second is not kept).
    #[inline]
    pub(crate) fn normal(&mut self) -> f32 {
        self.normal_pair().0
    }

    /// Two independent N(0, 1) samples from one 64-bit draw.
    #[inline]
    pub(crate) fn normal_pair(&mut self) -> (f32, f32) {
        box_muller(self.next_u64())
    }
}

/// Lanes of [`RowNormals`].
const LANES: usize = 16;

/// The bulk normal stream of one image row (see the module doc): blocks of [`LANES`] pairs.
pub(crate) struct RowNormals {
    /// xoshiro128** state, word-major: `s[w][lane]`.
    s: [[u32; LANES]; 4],
}

impl RowNormals {
    /// The stream of image row `row` under `seed`.
    pub(crate) fn for_row(seed: u64, row: u32) -> Self {
        let mut n = Normals::for_row(seed, row);
        let mut s = [[0u32; LANES]; 4];
        for word in s.iter_mut() {
            for two in word.chunks_exact_mut(2) {
                let x = n.next_u64();
                two[0] = x as u32;
                two[1] = (x >> 32) as u32;
            }
        }
        // An all-zero lane would stay zero (probability 2⁻¹²⁸).
        for l in 0..LANES {
            if s.iter().all(|w| w[l] == 0) {
                s[0][l] = 1;
            }
        }
        Self { s }
    }

    /// The next 32 bits of every lane of state `s` (xoshiro128**; the multiplications by 5
    /// and 9 written as shifts and adds, so that the lanes become SIMD code).
    #[inline(always)]
    fn next(s: &mut [[u32; LANES]; 4]) -> [u32; LANES] {
        let [s0, s1, s2, s3] = s;
        let mut out = [0u32; LANES];
        for l in 0..LANES {
            let x = (s1[l] << 2).wrapping_add(s1[l]); // ·5
            let x = x.rotate_left(7);
            out[l] = (x << 3).wrapping_add(x); // ·9
            let t = s1[l] << 9;
            s2[l] ^= s0[l];
            s3[l] ^= s1[l];
            s1[l] ^= s2[l];
            s0[l] ^= s3[l];
            s2[l] ^= t;
            s3[l] = s3[l].rotate_left(11);
        }
        out
    }

    /// The next block: [`LANES`] pairs, cosine halves and sine halves.
    #[inline(always)]
    fn block(&mut self) -> ([f32; LANES], [f32; LANES]) {
        let mut s = self.s;
        let hi = Self::next(&mut s);
        let lo = Self::next(&mut s);
        self.s = s;
        let (mut c, mut s) = ([0.0f32; LANES], [0.0f32; LANES]);
        for l in 0..LANES {
            (c[l], s[l]) = box_muller_words(hi[l] >> 1, lo[l]);
        }
        (c, s)
    }

    /// Fills `a` and `b` (the shorter length of the two) with independent N(0, 1) samples,
    /// `(a[j], b[j])` one Box–Muller pair, block after block (a partial last block is drawn
    /// whole and its rest dropped).
    #[inline(always)]
    pub(crate) fn fill_pairs(&mut self, a: &mut [f32], b: &mut [f32]) {
        let n = a.len().min(b.len());
        let mut ac = a[..n].chunks_exact_mut(LANES);
        let mut bc = b[..n].chunks_exact_mut(LANES);
        for (x, y) in (&mut ac).zip(&mut bc) {
            let (c, s) = self.block();
            x.copy_from_slice(&c);
            y.copy_from_slice(&s);
        }
        let (x, y) = (ac.into_remainder(), bc.into_remainder());
        if !x.is_empty() {
            let (c, s) = self.block();
            x.copy_from_slice(&c[..x.len()]);
            y.copy_from_slice(&s[..y.len()]);
        }
    }

    /// Fills `out` with independent N(0, 1) samples: per block of `2·LANES` values the cosine
    /// halves, then the sine halves (a partial last block takes them in that order).
    #[inline(always)]
    pub(crate) fn fill(&mut self, out: &mut [f32]) {
        let mut chunks = out.chunks_exact_mut(2 * LANES);
        for o in &mut chunks {
            let (c, s) = self.block();
            o[..LANES].copy_from_slice(&c);
            o[LANES..].copy_from_slice(&s);
        }
        let rest = chunks.into_remainder();
        if !rest.is_empty() {
            let (c, s) = self.block();
            for (o, x) in rest.iter_mut().zip(c.iter().chain(&s)) {
                *o = *x;
            }
        }
    }
}

/// Two independent N(0, 1) from 64 random bits: radius √(−2 ln u) from the high 31 bits
/// (u in (0, 1], never 0), angle 2π·(low 32 bits)/2³², reduced to a quarter turn and an offset
/// in [−π/4, π/4) so the polynomials stay in their accurate range. Branch-free.
#[inline(always)]
fn box_muller(bits: u64) -> (f32, f32) {
    box_muller_words((bits >> 33) as u32, bits as u32)
}

/// [`box_muller`] of a 31-bit radius word `hi` (`< 2³¹`) and a 32-bit angle word `lo`.
#[inline(always)]
fn box_muller_words(hi: u32, lo: u32) -> (f32, f32) {
    let hi = hi as i32;
    // (k + 0.5)/2³¹ rounded to f32: in [2⁻³², 1].
    let u = (hi as f32 + 0.5) * (1.0 / 2_147_483_648.0);
    let r = (-2.0 * ln_unit(u)).sqrt();
    // Nearest quarter turn q and the signed rest, exactly in integers.
    let q = lo.wrapping_add(1 << 29) >> 30;
    let rest = lo.wrapping_sub(q << 30) as i32; // in [−2²⁹, 2²⁹)
    let y = rest as f32 * (FRAC_PI_4 / 536_870_912.0);
    let (s, c) = sin_cos_quarter(y);
    // (cos, sin) of q·π/2 + y: swap on odd q, then the quadrant's signs.
    let odd = q & 1 == 1;
    let (x0, y0) = if odd { (s, c) } else { (c, s) };
    let neg_cos = (q.wrapping_add(1) & 2) << 30;
    let neg_sin = (q & 2) << 30;
    let cos = f32::from_bits(x0.to_bits() ^ neg_cos);
    let sin = f32::from_bits(y0.to_bits() ^ neg_sin);
    (r * cos, r * sin)
}

/// ln x for x in (0, 1] (a normal f32): x = m·2^e with m in [√½, √2), then
/// ln m = 2·atanh(s) = 2s + 2s·(s²/3 + s⁴/5 + s⁶/7 + s⁸/9 + …) with s = (m − 1)/(m + 1),
/// |s| ≤ 0.172 (the first omitted term is below 1e-8 of the sum), and e·ln 2 in two parts
/// (Cephes' split). Branch-free.
#[inline(always)]
fn ln_unit(x: f32) -> f32 {
    let bits = x.to_bits();
    // x = m·2^e with m in [0.5, 1).
    let e = ((bits >> 23) & 0xFF) as i32 - 126;
    let m = f32::from_bits((bits & 0x007F_FFFF) | 0x3F00_0000);
    let small = m < std::f32::consts::FRAC_1_SQRT_2;
    let e = (e - small as i32) as f32;
    let m = if small { m + m } else { m };
    let s = (m - 1.0) / (m + 1.0);
    let z = s * s;
    let p = (((1.0 / 9.0) * z + 1.0 / 7.0) * z + 1.0 / 5.0) * z + 1.0 / 3.0;
    let t = s + s;
    let y = t * z * p - 2.121_944_4e-4 * e;
    t + y + 0.693_359_4 * e
}

/// (sin y, cos y) for |y| ≤ π/4, Cephes `sinf`/`cosf` polynomials.
#[inline(always)]
fn sin_cos_quarter(y: f32) -> (f32, f32) {
    let z = y * y;
    let s = ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * y + y;
    let c = ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0;
    (s, c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn elementary_functions_match_libm() {
        let mut worst_ln = 0.0f64;
        for i in 1..=100_000u32 {
            let x = i as f32 / 100_000.0;
            for x in [x, x * 1e-7, x * 1e-3] {
                let want = (x as f64).ln();
                let err = (ln_unit(x) as f64 - want).abs() / want.abs().max(1e-3);
                worst_ln = worst_ln.max(err);
            }
        }
        assert!(worst_ln < 1e-6, "ln relative error {worst_ln}");
        assert_eq!(ln_unit(1.0), 0.0);
        for i in -10_000..=10_000 {
            let y = i as f32 / 10_000.0 * FRAC_PI_4;
            let (s, c) = sin_cos_quarter(y);
            assert!((s as f64 - (y as f64).sin()).abs() < 2e-7, "sin {y}");
            assert!((c as f64 - (y as f64).cos()).abs() < 2e-7, "cos {y}");
        }
    }

    /// The four quadrants of the angle: each pair lies on the circle of its radius at the
    /// angle the low 32 bits say.
    #[test]
    fn box_muller_angle_covers_the_circle() {
        for k in 0..64u64 {
            let lo = (k << 26) as u32 | 12345;
            let hi = 1_000_000_000u64;
            let (a, b) = box_muller((hi << 33) | lo as u64);
            let r = (-2.0 * ((hi as f64 + 0.5) / 2_147_483_648.0).ln()).sqrt();
            let theta = std::f64::consts::TAU * lo as f64 / 4_294_967_296.0;
            assert!((a as f64 - r * theta.cos()).abs() < 1e-5, "{k}: {a}");
            assert!((b as f64 - r * theta.sin()).abs() < 1e-5, "{k}: {b}");
        }
    }

    /// The row stream depends on (seed, row) only; `fill` and `fill_pairs` cut the same
    /// blocks; partial blocks are drawn whole.
    #[test]
    fn row_streams_are_keyed_and_blocked() {
        const L: usize = LANES;
        let take = |seed, row, len| {
            let mut n = RowNormals::for_row(seed, row);
            let mut out = vec![0.0f32; len];
            n.fill(&mut out);
            out
        };
        assert_eq!(take(9, 3, 5 * L), take(9, 3, 5 * L));
        assert_ne!(take(9, 3, 5 * L), take(9, 4, 5 * L));
        assert_ne!(take(9, 3, 5 * L), take(10, 3, 5 * L));
        let mut p = RowNormals::for_row(9, 3);
        let (mut a, mut b) = (vec![0.0f32; 2 * L + 5], vec![0.0f32; 2 * L + 5]);
        p.fill_pairs(&mut a, &mut b);
        let all = take(9, 3, 6 * L);
        for blk in 0..3 {
            let n = if blk < 2 { L } else { 5 };
            let (x, y) = (blk * L, 2 * blk * L);
            assert_eq!(a[x..x + n], all[y..y + n]);
            assert_eq!(b[x..x + n], all[y + L..y + L + n]);
        }
        // The partial third block was drawn whole: the next block is the fourth.
        let mut next = vec![0.0f32; 2 * L];
        p.fill(&mut next);
        assert_eq!(next, take(9, 3, 8 * L)[6 * L..]);
        // A partial `fill` takes the cosine half first.
        let odd = take(9, 3, L + 3);
        assert_eq!(odd[..L], all[..L]);
        assert_eq!(odd[L..], all[L..L + 3]);
    }
}
