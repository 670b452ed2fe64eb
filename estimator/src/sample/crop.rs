//! The crop window of an instance (docs/estimator.md §2.3) and the pixel ↔ crop-index mapping.
//!
//! `Paper` reproduces `get_bbox`: box sides rounded up to a multiple of 40 px, re-centred,
//! shifted (not shrunk) into the image, no resize. `Fixed(s)` takes a square around the box and
//! resizes it to s × s so that instances can be batched. This module works in pixels only; it
//! never reads files and never touches depth or poses.

use super::CropMode;

/// A box `[x, y, w, h]` in pixels with an exclusive right/bottom edge (`x + w`, `y + h`).
pub type PixelBox = [i64; 4];

/// Where the crop comes from in the source image and its output size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// Source row of the crop's top edge (may be < 0 in fixed mode for boxes at the border).
    pub top: i64,
    /// Source column of the crop's left edge.
    pub left: i64,
    /// Source rows covered.
    pub src_h: i64,
    /// Source columns covered.
    pub src_w: i64,
    /// Output rows (a multiple of 8).
    pub out_h: usize,
    /// Output columns (a multiple of 8).
    pub out_w: usize,
}

impl Window {
    /// The output (row-major) index of source pixel `(u, v)`, or `None` outside the window.
    pub fn index_of(&self, u: i64, v: i64) -> Option<usize> {
        let (dy, dx) = (v - self.top, u - self.left);
        if dy < 0 || dx < 0 || dy >= self.src_h || dx >= self.src_w {
            return None;
        }
        let r = ((dy as usize * self.out_h) / self.src_h as usize).min(self.out_h - 1);
        let c = ((dx as usize * self.out_w) / self.src_w as usize).min(self.out_w - 1);
        Some(r * self.out_w + c)
    }

    /// The source position (fractional pixel, pixel centres at integers) sampled by output
    /// pixel `(r, c)`.
    pub fn source_of(&self, r: usize, c: usize) -> (f32, f32) {
        let sy = self.src_h as f32 / self.out_h as f32;
        let sx = self.src_w as f32 / self.out_w as f32;
        (
            self.left as f32 + (c as f32 + 0.5) * sx - 0.5,
            self.top as f32 + (r as f32 + 0.5) * sy - 0.5,
        )
    }

    /// True when output and source sizes agree (paper mode): no resampling.
    pub fn is_identity_scale(&self) -> bool {
        self.src_h as usize == self.out_h && self.src_w as usize == self.out_w
    }
}

/// The tight box `[x, y, w, h]` (exclusive edges) of the non-zero pixels of a row-major mask of
/// `width` columns, or `None` when it is empty.
pub fn mask_box(mask: &[u8], width: usize) -> Option<PixelBox> {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for (i, &m) in mask.iter().enumerate() {
        if m != 0 {
            let (x, y) = (i % width, i / width);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x + 1);
            y1 = y1.max(y + 1);
        }
    }
    (x0 != usize::MAX).then(|| [x0 as i64, y0 as i64, (x1 - x0) as i64, (y1 - y0) as i64])
}

/// The reference's size rounding: a side strictly between two consecutive entries of
/// [−1, 40, 80, …, 680] becomes the upper one; multiples of 40 and sides above 680 stay.
pub fn round_side_40(side: i64) -> i64 {
    if side > 680 || side % 40 == 0 && side > 0 {
        return side;
    }
    ((side.max(0) / 40) + 1) * 40
}

/// Largest multiple of 8 not above `n` (at least 8).
fn floor8(n: i64) -> i64 {
    ((n / 8) * 8).max(8)
}

/// Centres an interval of length `len` at `centre` and shifts it into `[0, limit)` (not
/// shrunk) when it fits.
fn place(centre: i64, len: i64, limit: i64) -> i64 {
    let mut lo = centre - len / 2;
    if lo + len > limit {
        lo = limit - len;
    }
    lo.max(0)
}

/// The crop window for box `b` (`[x, y, w, h]`, exclusive edges) in an image of
/// `img_w × img_h` pixels.
///
/// Paper: each side rounded by [`round_side_40`], re-centred at the box centre (integer
/// division), shifted back into the image; a side larger than the image is cut to the largest
/// multiple of 8 that fits (never the case at 640×480 for real boxes). Fixed(s): a square of
/// side max(w, h) (at least 8) around the box centre, shifted into the image when it fits,
/// resized to s × s (s rounded down to a multiple of 8, at least 8).
pub fn window(mode: &CropMode, b: PixelBox, img_w: u32, img_h: u32) -> Window {
    let (iw, ih) = (img_w as i64, img_h as i64);
    let [x, y, w, h] = b;
    let (w, h) = (w.max(1), h.max(1));
    let (cx, cy) = ((2 * x + w) / 2, (2 * y + h) / 2);
    match *mode {
        CropMode::Paper => {
            let side_h = round_side_40(h).min(floor8(ih));
            let side_w = round_side_40(w).min(floor8(iw));
            Window {
                top: place(cy, side_h, ih),
                left: place(cx, side_w, iw),
                src_h: side_h,
                src_w: side_w,
                out_h: side_h as usize,
                out_w: side_w as usize,
            }
        }
        CropMode::Fixed(s) => {
            let side = w.max(h).max(8);
            let out = ((s as usize / 8) * 8).max(8);
            let top = if side <= ih {
                place(cy, side, ih)
            } else {
                cy - side / 2
            };
            let left = if side <= iw {
                place(cx, side, iw)
            } else {
                cx - side / 2
            };
            Window {
                top,
                left,
                src_h: side,
                src_w: side,
                out_h: out,
                out_w: out,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn rounding_follows_the_border_list() {
        assert_eq!(round_side_40(1), 40);
        assert_eq!(round_side_40(39), 40);
        assert_eq!(round_side_40(40), 40);
        assert_eq!(round_side_40(41), 80);
        assert_eq!(round_side_40(679), 680);
        assert_eq!(round_side_40(700), 700);
    }

    #[test]
    fn mask_box_is_tight() {
        let mut m = vec![0u8; 10 * 6];
        m[2 * 10 + 3] = 255;
        m[4 * 10 + 7] = 1;
        assert_eq!(mask_box(&m, 10), Some([3, 2, 5, 3]));
        assert_eq!(mask_box(&[0; 12], 4), None);
    }

    proptest! {
        #[test]
        fn paper_window_is_inside_and_multiple_of_40(x in 0i64..600, y in 0i64..440,
                                                     w in 1i64..200, h in 1i64..200) {
            let (w, h) = (w.min(640 - x), h.min(480 - y));
            let win = window(&CropMode::Paper, [x, y, w, h], 640, 480);
            prop_assert_eq!(win.out_h % 40, 0);
            prop_assert_eq!(win.out_w % 40, 0);
            prop_assert!(win.top >= 0 && win.top + win.src_h <= 480);
            prop_assert!(win.left >= 0 && win.left + win.src_w <= 640);
            prop_assert!(win.src_h >= h && win.src_w >= w);
            // Every pixel of the box maps into the crop, at its plain offset (no resize).
            for (u, v) in [(x, y), (x + w - 1, y + h - 1)] {
                let i = win.index_of(u, v).unwrap();
                prop_assert_eq!(i, ((v - win.top) * win.src_w + (u - win.left)) as usize);
            }
        }

        #[test]
        fn fixed_window_maps_box_pixels_into_range(x in 0i64..600, y in 0i64..440,
                                                   w in 1i64..300, h in 1i64..300,
                                                   s in 1u32..20) {
            let s = s * 8;
            let (w, h) = (w.min(640 - x), h.min(480 - y));
            let win = window(&CropMode::Fixed(s), [x, y, w, h], 640, 480);
            prop_assert_eq!(win.out_h, s as usize);
            prop_assert_eq!(win.out_w, s as usize);
            for (u, v) in [(x, y), (x + w - 1, y), (x, y + h - 1), (x + w - 1, y + h - 1)] {
                let i = win.index_of(u, v);
                prop_assert!(i.is_some());
                prop_assert!(i.unwrap() < (s * s) as usize);
            }
        }
    }
}
