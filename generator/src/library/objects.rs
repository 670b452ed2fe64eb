//! The built-in objects, one function each: geometry from [`super::build`], texture from
//! [`super::texture`], and the symmetries that hold for geometry **and** texture together.
//!
//! Symmetry rule (as BOP annotates, considering appearance): a transformation is listed only if
//! it maps the surface onto itself and every surface point onto a point of the same colour.
//! Objects meant to be symmetric therefore get textures with exactly that symmetry: the cans
//! and the bowl are painted as functions of the profile coordinate only (horizontal stripes and
//! rings), the wood block and the foam brick are painted by baking a 3D colour function that is
//! invariant under their rotation group. Everything else carries a label, logo or handle that
//! breaks every rotation, and has no symmetry.
//!
//! Never add an object here without a test in `super::tests` covering it (they iterate
//! [`NAMES`]), and never change a name: names are stable identifiers in recipes.

use std::f64::consts::{FRAC_PI_2, PI};

use bico_dataset::model::ContinuousSymmetry;
use bico_dataset::{Mesh, Pose, Symmetries};
use glam::{DMat3, DVec2, DVec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::build::{box_face_point, box_faces, box_part, revolve, tube_arc, Assembly, BOX_FACES};
use super::texture::{
    atlas, fbm3, glyph_ink, hex, in_disc, mix, paint, seed_of, shade, Region, Rgb,
};

/// Segments around every solid of revolution (divisible by 4 so the bounding box of a
/// revolved part is centred on its axis; the continuous symmetries are checked at multiples of
/// 2π / this).
pub(crate) const SEGMENTS: u32 = 48;

/// Largest grid cell on box faces, metres: boxes get vertices every centimetre so that the
/// metric points (the vertices) cover their surface.
pub(crate) const BOX_CELL: f64 = 0.01;

/// Stable names, in a fixed order.
pub(crate) const NAMES: &[&str] = &[
    "cracker_box",
    "sugar_box",
    "gelatin_box",
    "soup_can",
    "tuna_can",
    "mug",
    "bowl",
    "bottle",
    "clamp",
    "drill",
    "spatula",
    "wood_block",
    "foam_brick",
];

/// Builds the named object: mesh (origin at the bounding-box centre) and symmetries.
pub(crate) fn build(name: &str) -> Option<(Mesh, Symmetries)> {
    let none = Symmetries::default;
    Some(match name {
        "cracker_box" => (
            labelled_box(
                name,
                DVec3::new(0.158, 0.060, 0.210),
                [hex(0xc8102e), hex(0xffd100), hex(0x1a1a1a), hex(0xffffff)],
            ),
            none(),
        ),
        "sugar_box" => (
            labelled_box(
                name,
                DVec3::new(0.090, 0.038, 0.175),
                [hex(0xf6e27a), hex(0x1d4f91), hex(0x202020), hex(0xe03c31)],
            ),
            none(),
        ),
        "gelatin_box" => (
            labelled_box(
                name,
                DVec3::new(0.085, 0.073, 0.028),
                [hex(0xd81e5b), hex(0xffffff), hex(0x3b0a1f), hex(0x1f8a70)],
            ),
            none(),
        ),
        "soup_can" => (soup_can(), z_continuous()),
        "tuna_can" => (tuna_can(), z_continuous()),
        "mug" => (mug(), none()),
        "bowl" => (bowl(), z_continuous()),
        "bottle" => (bottle(), none()),
        "clamp" => (clamp(), none()),
        "drill" => (drill(), none()),
        "spatula" => (spatula(), none()),
        "wood_block" => (wood_block(), wood_block_symmetries()),
        "foam_brick" => (foam_brick(), d2_symmetries()),
        _ => return None,
    })
}

fn z_continuous() -> Symmetries {
    Symmetries {
        discrete: vec![],
        continuous: vec![ContinuousSymmetry {
            axis: DVec3::Z,
            offset: DVec3::ZERO,
        }],
    }
}

/// 180° about x, y and z (the box group D2).
fn d2_symmetries() -> Symmetries {
    Symmetries {
        discrete: [DVec3::X, DVec3::Y, DVec3::Z]
            .into_iter()
            .map(|a| Pose::from_axis_angle(a, PI))
            .collect(),
        continuous: vec![],
    }
}

/// The square-prism group D4 about z: 90°, 180°, 270° about z and 180° about x, y and the two
/// diagonals of the xy plane.
fn wood_block_symmetries() -> Symmetries {
    let mut discrete: Vec<Pose> = [FRAC_PI_2, PI, 3.0 * FRAC_PI_2]
        .into_iter()
        .map(|a| Pose::from_axis_angle(DVec3::Z, a))
        .collect();
    let s = std::f64::consts::FRAC_1_SQRT_2;
    for a in [
        DVec3::X,
        DVec3::Y,
        DVec3::new(s, s, 0.0),
        DVec3::new(s, -s, 0.0),
    ] {
        discrete.push(Pose::from_axis_angle(a, PI));
    }
    Symmetries {
        discrete,
        continuous: vec![],
    }
}

fn pts(v: &[(f64, f64)]) -> Vec<DVec2> {
    v.iter().map(|&(r, z)| DVec2::new(r, z)).collect()
}

/// `n + 1` points from `a` to `b`.
fn line(a: (f64, f64), b: (f64, f64), n: usize) -> Vec<DVec2> {
    (0..=n)
        .map(|i| {
            let w = i as f64 / n as f64;
            DVec2::new(a.0 + (b.0 - a.0) * w, a.1 + (b.1 - a.1) * w)
        })
        .collect()
}

/// The profile parameter t at the start of each run and at the very end (as in `revolve`).
fn run_breaks(runs: &[Vec<DVec2>]) -> Vec<f64> {
    let lens: Vec<f64> = runs
        .iter()
        .map(|r| r.windows(2).map(|w| (w[1] - w[0]).length()).sum())
        .collect();
    let total: f64 = lens.iter().sum();
    let mut out = vec![0.0];
    let mut acc = 0.0;
    for l in lens {
        acc += l;
        out.push(acc / total);
    }
    out
}

/// Where `t` lies within run `k`, in [0, 1].
fn within(breaks: &[f64], k: usize, t: f64) -> f64 {
    ((t - breaks[k]) / (breaks[k + 1] - breaks[k])).clamp(0.0, 1.0)
}

/// A closed cylinder about z, centred on the origin.
fn cylinder_runs(r: f64, h: f64) -> Vec<Vec<DVec2>> {
    let z = h * 0.5;
    vec![
        pts(&[(0.0, -z), (r, -z)]),
        pts(&[(r, -z), (r, z)]),
        pts(&[(r, z), (0.0, z)]),
    ]
}

/// A printed cardboard box: front with band and logo, back and sides with text rows, top and
/// bottom with flaps. `pal` = [background, band, ink, logo].
fn labelled_box(name: &str, size: DVec3, pal: [Rgb; 4]) -> Mesh {
    let seed = seed_of(name);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let [bg, band, ink, logo] = pal;
    let regions = [
        Region::new(0, 128, 64, 128),
        Region::new(64, 128, 64, 128),
        Region::new(0, 0, 128, 128),
        Region::new(128, 0, 128, 128),
        Region::new(128, 128, 64, 128),
        Region::new(192, 128, 64, 128),
    ];
    let band_t: f64 = rng.random_range(0.55..0.68);
    let band_h: f64 = rng.random_range(0.14..0.22);
    let logo_c = DVec2::new(rng.random_range(0.3..0.7), rng.random_range(0.25..0.4));
    let logo_r: f64 = rng.random_range(0.12..0.18);
    let stripe_f: f64 = rng.random_range(6.0..14.0);
    let mut img = atlas();
    let mut asm = Assembly::default();
    for (k, (face, region)) in box_faces(size, BOX_CELL)
        .into_iter()
        .zip(regions)
        .enumerate()
    {
        let (n, a, b) = BOX_FACES[k];
        let aspect = (a * size).length() / (b * size).length();
        let grain = move |st: DVec2| {
            let p = box_face_point(size * 0.5, (n, a, b), st);
            0.93 + 0.07 * fbm3(seed, p * 400.0)
        };
        match k {
            3 => paint(&mut img, region, |st| {
                let mut c = shade(bg, grain(st));
                if (st.y - band_t).abs() < band_h * 0.5 {
                    c = band;
                    let row = (band_t - band_h * 0.3, band_h * 0.6, 0.08, 0.92);
                    if glyph_ink(seed, st, row, aspect) {
                        c = ink;
                    }
                }
                if in_disc(st, logo_c, logo_r, aspect) {
                    c = if in_disc(st, logo_c, logo_r * 0.8, aspect) {
                        logo
                    } else {
                        band
                    };
                }
                if glyph_ink(seed ^ 1, st, (0.05, 0.06, 0.1, 0.9), aspect) {
                    c = ink;
                }
                c
            }),
            2 => paint(&mut img, region, |st| {
                let mut c = shade(mix(bg, hex(0xffffff), 0.6), grain(st));
                for r in 0..9 {
                    let row = (0.1 + r as f64 * 0.085, 0.05, 0.08, 0.92);
                    if glyph_ink(seed ^ 2, st, row, aspect) {
                        c = ink;
                    }
                }
                if (st.y - 0.92).abs() < 0.04 {
                    c = band;
                }
                c
            }),
            0 | 1 => paint(&mut img, region, |st| {
                let stripe = (st.y * stripe_f).fract() < 0.5;
                let mut c = shade(if stripe { bg } else { band }, grain(st));
                if glyph_ink(seed ^ (3 + k as u64), st, (0.45, 0.1, 0.1, 0.9), aspect) {
                    c = ink;
                }
                c
            }),
            _ => paint(&mut img, region, |st| {
                let flap = (st.y - 0.5).abs() < 0.01;
                if flap {
                    shade(bg, 0.6)
                } else {
                    shade(mix(bg, band, 0.15), grain(st))
                }
            }),
        }
        asm.add(face, region);
    }
    asm.finish(img).0
}

/// A food can: bevelled bottom, straight side, rolled top rim and recessed lid.
fn soup_can() -> Mesh {
    let (r, h, b) = (0.0335, 0.102, 0.003);
    let runs = vec![
        pts(&[(0.0, 0.0), (r - b, 0.0)]),
        pts(&[(r - b, 0.0), (r, b)]),
        line((r, b), (r, h - b), 8),
        pts(&[(r, h - b), (r - b, h)]),
        pts(&[(r - b, h), (r - 1.5 * b, h)]),
        pts(&[(r - 1.5 * b, h), (r - 2.0 * b, h - 0.003)]),
        pts(&[(r - 2.0 * b, h - 0.003), (0.0, h - 0.003)]),
    ];
    let br = run_breaks(&runs);
    let seed = seed_of("soup_can");
    let region = Region::new(0, 0, 256, 256);
    let mut img = atlas();
    paint(&mut img, region, |st| {
        let t = st.y;
        if t >= br[2] && t <= br[3] {
            let y = within(&br, 2, t);
            let wobble = 0.9 + 0.1 * fbm3(seed, DVec3::new(0.0, 0.0, y * 40.0));
            if (y - 0.52).abs() < 0.02 {
                hex(0xd4af37)
            } else if y > 0.52 {
                shade(hex(0xc8102e), wobble)
            } else if (y - 0.25).abs() < 0.08 {
                hex(0xd4af37)
            } else {
                shade(hex(0xf4f1ea), wobble)
            }
        } else {
            let ring = (t * 260.0).sin() * 0.5 + 0.5;
            mix(hex(0x9ea3a8), hex(0xd9dde0), ring)
        }
    });
    let mut asm = Assembly::default();
    asm.add(revolve(&runs, SEGMENTS), region);
    asm.finish(img).0
}

/// A flat can with three shallow ridges around the side.
fn tuna_can() -> Mesh {
    let (r, h, b) = (0.0425, 0.033, 0.0025);
    let side: Vec<DVec2> = (0..=12)
        .map(|i| {
            let u = i as f64 / 12.0;
            let dent = (PI * 3.0 * u).sin().powi(2);
            DVec2::new(r - 0.0012 * dent, b + (h - 2.0 * b) * u)
        })
        .collect();
    let runs = vec![
        pts(&[(0.0, 0.0), (r - b, 0.0)]),
        pts(&[(r - b, 0.0), (r, b)]),
        side,
        pts(&[(r, h - b), (r - b, h)]),
        pts(&[(r - b, h), (r - 2.0 * b, h - 0.002)]),
        pts(&[(r - 2.0 * b, h - 0.002), (0.0, h - 0.002)]),
    ];
    let br = run_breaks(&runs);
    let region = Region::new(0, 0, 256, 256);
    let mut img = atlas();
    paint(&mut img, region, |st| {
        let t = st.y;
        if t >= br[2] && t <= br[3] {
            let y = within(&br, 2, t);
            if (0.3..0.7).contains(&y) {
                if ((y - 0.3) * 25.0).fract() < 0.2 {
                    hex(0xffffff)
                } else {
                    hex(0x1d4f91)
                }
            } else {
                hex(0xf2c230)
            }
        } else {
            let ring = (t * 180.0).sin() * 0.5 + 0.5;
            mix(hex(0xa7acb1), hex(0xe3e6e8), ring)
        }
    });
    let mut asm = Assembly::default();
    asm.add(revolve(&runs, SEGMENTS), region);
    asm.finish(img).0
}

/// A mug: walls of revolution 7 mm thick with a bottom, and a torus-segment handle whose ends
/// are buried in the wall (two closed, overlapping components). The logo faces −x, opposite the
/// handle.
fn mug() -> Mesh {
    let (r, h, wall, floor, b) = (0.040, 0.095, 0.007, 0.008, 0.003);
    let runs = vec![
        pts(&[(0.0, 0.0), (r - b, 0.0)]),
        pts(&[(r - b, 0.0), (r, b)]),
        line((r, b), (r, h), 6),
        pts(&[(r, h), (r - wall, h)]),
        line((r - wall, h), (r - wall, floor), 4),
        pts(&[(r - wall, floor), (0.0, floor)]),
    ];
    let br = run_breaks(&runs);
    let seed = seed_of("mug");
    let body_region = Region::new(0, 0, 256, 192);
    let handle_region = Region::new(0, 192, 64, 64);
    let glaze = hex(0x2b6cb0);
    let inside = hex(0xf3efe6);
    let mut img = atlas();
    paint(&mut img, body_region, |st| {
        let t = st.y;
        if t >= br[2] && t <= br[3] {
            let y = within(&br, 2, t);
            // s = 0.5 is the −x side; in body units the side is 2πr wide and h tall.
            let aspect = std::f64::consts::TAU * r / h;
            let mut c = shade(
                glaze,
                0.92 + 0.08 * fbm3(seed, DVec3::new(st.x * 60.0, y * 20.0, 0.0)),
            );
            if in_disc(
                st,
                DVec2::new(0.5, br[2] + 0.6 * (br[3] - br[2])),
                0.1,
                aspect,
            ) {
                c = hex(0xffffff);
                if in_disc(
                    st,
                    DVec2::new(0.5, br[2] + 0.6 * (br[3] - br[2])),
                    0.06,
                    aspect,
                ) {
                    c = hex(0xe53e3e);
                }
            }
            let row_t = br[2] + 0.25 * (br[3] - br[2]);
            if glyph_ink(seed, st, (row_t, 0.06, 0.38, 0.62), aspect) {
                c = hex(0xffffff);
            }
            c
        } else if t < br[2] {
            hex(0x8a8f98)
        } else {
            inside
        }
    });
    paint(&mut img, handle_region, |_| glaze);
    let mut asm = Assembly::default();
    asm.add(revolve(&runs, SEGMENTS), body_region);
    let (offset, major, minor): (f64, f64, f64) = (0.010, 0.028, 0.0055);
    let end = ((-(offset + 0.003)) / major).acos();
    let handle = tube_arc(
        DVec3::new(r + offset, 0.0, h * 0.5),
        DVec3::X,
        DVec3::Z,
        major,
        minor,
        (-end, end),
        24,
        12,
    );
    asm.add(handle, handle_region);
    asm.finish(img).0
}

/// A bowl on a foot ring: outer and inner walls as elliptic arcs, a flat rim.
fn bowl() -> Mesh {
    let (r, h, rf, zf, wall, floor) = (0.080, 0.055, 0.035, 0.006, 0.005, 0.008);
    let outer: Vec<DVec2> = (0..=10)
        .map(|i| {
            let beta = FRAC_PI_2 * i as f64 / 10.0;
            DVec2::new(
                rf + 0.002 + (r - rf - 0.002) * beta.sin(),
                zf + (h - zf) * (1.0 - beta.cos()),
            )
        })
        .collect();
    let inner: Vec<DVec2> = (0..=10)
        .map(|i| {
            let alpha = FRAC_PI_2 * (10 - i) as f64 / 10.0;
            DVec2::new(
                (r - wall) * alpha.sin(),
                floor + (h - floor) * (1.0 - alpha.cos()),
            )
        })
        .collect();
    let runs = vec![
        pts(&[(0.0, 0.0), (rf, 0.0)]),
        pts(&[(rf, 0.0), (rf + 0.002, zf)]),
        outer,
        pts(&[(r, h), (r - wall, h)]),
        inner,
    ];
    let br = run_breaks(&runs);
    let seed = seed_of("bowl");
    let region = Region::new(0, 0, 256, 256);
    let mut img = atlas();
    paint(&mut img, region, |st| {
        let t = st.y;
        let speckle = 0.9 + 0.1 * fbm3(seed, DVec3::new(0.0, t * 90.0, 0.0));
        if t < br[2] {
            hex(0xb08968)
        } else if t < br[3] {
            shade(hex(0x9b2226), speckle)
        } else if t < br[4] {
            hex(0xf1e3c8)
        } else {
            let y = within(&br, 4, t);
            if (0.08..0.12).contains(&y) || (0.18..0.2).contains(&y) {
                hex(0x9b2226)
            } else {
                shade(hex(0xf1e3c8), speckle)
            }
        }
    });
    let mut asm = Assembly::default();
    asm.add(revolve(&runs, SEGMENTS), region);
    asm.finish(img).0
}

/// A squeeze bottle: rounded heel, body, shoulder into a neck, a screw cap. The printed label
/// with a logo breaks the rotational symmetry of the shape.
fn bottle() -> Mesh {
    let (r, rn, rc) = (0.035, 0.013, 0.016);
    let heel: Vec<DVec2> = (0..=4)
        .map(|i| {
            let a = FRAC_PI_2 * i as f64 / 4.0;
            DVec2::new(r - 0.006 + 0.006 * a.sin(), 0.006 - 0.006 * a.cos())
        })
        .collect();
    let mut body = line((r, 0.006), (r, 0.12), 6);
    for i in 1..=8 {
        let u = i as f64 / 8.0;
        body.push(DVec2::new(
            rn + (r - rn) * (1.0 + (PI * u).cos()) * 0.5,
            0.12 + 0.045 * u,
        ));
    }
    body.push(DVec2::new(rn, 0.178));
    let runs = vec![
        pts(&[(0.0, 0.0), (r - 0.006, 0.0)]),
        heel,
        body,
        pts(&[(rn, 0.178), (rc, 0.178)]),
        line((rc, 0.178), (rc, 0.2), 2),
        pts(&[(rc, 0.2), (0.0, 0.2)]),
    ];
    let br = run_breaks(&runs);
    let seed = seed_of("bottle");
    let region = Region::new(0, 0, 256, 256);
    let label_lo = br[2] + (0.03 - 0.006) / 0.172 * (br[3] - br[2]);
    let label_hi = br[2] + (0.105 - 0.006) / 0.172 * (br[3] - br[2]);
    let mut img = atlas();
    paint(&mut img, region, |st| {
        let t = st.y;
        if t >= br[3] {
            return hex(0xc53030);
        }
        let plastic = hex(0xe9b824);
        if t > label_lo && t < label_hi {
            let y = (t - label_lo) / (label_hi - label_lo);
            let aspect = std::f64::consts::TAU * r / 0.075;
            let label_t = |v: f64| label_lo + v * (label_hi - label_lo);
            let mut c = hex(0xfdf6e3);
            if (y - 0.8).abs() < 0.08 {
                c = hex(0x2f855a);
            }
            if in_disc(st, DVec2::new(0.25, label_t(0.45)), 0.12, aspect) {
                c = hex(0xc53030);
            }
            for k in 0..3 {
                let row = (label_t(0.1 + 0.08 * k as f64), 0.05, 0.05, 0.95);
                if glyph_ink(seed, st, row, aspect) {
                    c = hex(0x1a202c);
                }
            }
            return c;
        }
        shade(
            plastic,
            0.94 + 0.06 * fbm3(seed, DVec3::new(st.x * 50.0, t * 50.0, 1.0)),
        )
    });
    let mut asm = Assembly::default();
    asm.add(revolve(&runs, SEGMENTS), region);
    asm.finish(img).0
}

/// Paints a plain noisy colour into `region`.
fn paint_plain(img: &mut image::RgbImage, region: Region, c: Rgb, seed: u64, freq: f64) {
    paint(img, region, |st| {
        shade(
            c,
            0.85 + 0.15 * fbm3(seed, DVec3::new(st.x * freq, st.y * freq, 0.5)),
        )
    });
}

/// A C-clamp: a frame of three boxes, a screw through the upper arm with a swivel pad and a
/// T-bar handle, a jaw pad on the lower arm.
fn clamp() -> Mesh {
    let seed = seed_of("clamp");
    let frame = Region::new(0, 0, 128, 128);
    let steel = Region::new(128, 0, 128, 128);
    let pad = Region::new(0, 128, 128, 128);
    let mut img = atlas();
    paint_plain(&mut img, frame, hex(0xdd6b20), seed, 12.0);
    paint_plain(&mut img, steel, hex(0xb8bec6), seed ^ 1, 30.0);
    paint_plain(&mut img, pad, hex(0x2d3748), seed ^ 2, 20.0);
    let mut asm = Assembly::default();
    let bx = |s: (f64, f64, f64), c: (f64, f64, f64)| {
        box_part(DVec3::new(s.0, s.1, s.2), BOX_CELL).translated(DVec3::new(c.0, c.1, c.2))
    };
    asm.add(bx((0.020, 0.016, 0.130), (-0.050, 0.0, 0.0)), frame);
    asm.add(bx((0.090, 0.016, 0.020), (-0.015, 0.0, 0.055)), frame);
    asm.add(bx((0.090, 0.016, 0.020), (-0.015, 0.0, -0.055)), frame);
    asm.add(bx((0.022, 0.022, 0.008), (0.020, 0.0, -0.0405)), pad);
    let screw =
        revolve(&cylinder_runs(0.005, 0.125), SEGMENTS).translated(DVec3::new(0.020, 0.0, 0.0325));
    asm.add(screw, steel);
    let swivel =
        revolve(&cylinder_runs(0.011, 0.006), SEGMENTS).translated(DVec3::new(0.020, 0.0, -0.033));
    asm.add(swivel, pad);
    let bar = revolve(&cylinder_runs(0.004, 0.070), SEGMENTS).transformed(
        DMat3::from_rotation_x(FRAC_PI_2),
        DVec3::new(0.020, 0.0, 0.090),
    );
    asm.add(bar, steel);
    asm.finish(img).0
}

/// A cordless drill: a body of revolution along +x (domed back, chuck, bit), a tilted grip, a
/// trigger and a battery pack.
fn drill() -> Mesh {
    let seed = seed_of("drill");
    let dome: Vec<DVec2> = (0..=6)
        .map(|i| {
            let a = FRAC_PI_2 * i as f64 / 6.0;
            DVec2::new(0.032 * a.sin(), -0.060 - 0.020 * a.cos())
        })
        .collect();
    let runs = vec![
        dome,
        line((0.032, -0.060), (0.032, 0.060), 4),
        pts(&[(0.032, 0.060), (0.018, 0.060)]),
        pts(&[(0.018, 0.060), (0.018, 0.095)]),
        pts(&[(0.018, 0.095), (0.012, 0.105)]),
        pts(&[(0.012, 0.105), (0.003, 0.105)]),
        pts(&[(0.003, 0.105), (0.003, 0.150)]),
        pts(&[(0.003, 0.150), (0.0, 0.150)]),
    ];
    let br = run_breaks(&runs);
    let body_region = Region::new(0, 0, 256, 128);
    let grip = Region::new(0, 128, 128, 128);
    let battery = Region::new(128, 128, 128, 128);
    let mut img = atlas();
    paint(&mut img, body_region, |st| {
        let t = st.y;
        if t < br[2] {
            let y = within(&br, 1, t);
            let mut c = hex(0x2c7a7b);
            if t >= br[1] && (0.3..0.55).contains(&y) && (0.2..0.45).contains(&st.x) {
                c = hex(0xf6e05e);
            }
            if t >= br[1]
                && glyph_ink(
                    seed,
                    st,
                    (br[1] + 0.35 * (br[2] - br[1]), 0.04, 0.6, 0.9),
                    3.0,
                )
            {
                c = hex(0xffffff);
            }
            c
        } else if t < br[6] {
            shade(
                hex(0x1a202c),
                0.8 + 0.2 * fbm3(seed, DVec3::new(st.x * 40.0, t * 40.0, 0.0)),
            )
        } else {
            hex(0xcbd5e0)
        }
    });
    paint_plain(&mut img, grip, hex(0x1a202c), seed ^ 1, 40.0);
    paint(&mut img, battery, |st| {
        if (st.y - 0.7).abs() < 0.08 {
            hex(0xf6e05e)
        } else {
            shade(
                hex(0x2d3748),
                0.9 + 0.1 * fbm3(seed ^ 2, DVec3::new(st.x * 20.0, st.y * 20.0, 0.0)),
            )
        }
    });
    let mut asm = Assembly::default();
    let along_x = DMat3::from_rotation_y(FRAC_PI_2);
    asm.add(
        revolve(&runs, SEGMENTS).transformed(along_x, DVec3::ZERO),
        body_region,
    );
    asm.add(
        box_part(DVec3::new(0.034, 0.028, 0.110), BOX_CELL).transformed(
            DMat3::from_rotation_y(0.25),
            DVec3::new(-0.020, 0.0, -0.070),
        ),
        grip,
    );
    asm.add(
        box_part(DVec3::new(0.012, 0.012, 0.020), BOX_CELL)
            .translated(DVec3::new(0.004, 0.0, -0.040)),
        grip,
    );
    asm.add(
        box_part(DVec3::new(0.075, 0.065, 0.030), BOX_CELL)
            .translated(DVec3::new(-0.035, 0.0, -0.135)),
        battery,
    );
    asm.finish(img).0
}

/// A spatula: a thin flat blade, a steel neck and a rounded wooden handle along −x.
fn spatula() -> Mesh {
    let seed = seed_of("spatula");
    let (rho, len) = (0.012, 0.110);
    let mut handle_profile: Vec<DVec2> = (0..=5)
        .map(|i| {
            let a = FRAC_PI_2 * i as f64 / 5.0;
            DVec2::new(rho * a.sin(), -len * 0.5 + rho - rho * a.cos())
        })
        .collect();
    handle_profile.extend(
        line((rho, -len * 0.5 + rho), (rho, len * 0.5 - rho), 4)
            .into_iter()
            .skip(1),
    );
    handle_profile.extend((1..=5).map(|i| {
        let a = FRAC_PI_2 * i as f64 / 5.0;
        DVec2::new(rho * a.cos(), len * 0.5 - rho + rho * a.sin())
    }));
    let blade = Region::new(0, 0, 128, 128);
    let steel = Region::new(128, 0, 128, 128);
    let wood = Region::new(0, 128, 256, 128);
    let mut img = atlas();
    paint(&mut img, blade, |st| {
        let slot = (st.x * 5.0).fract() < 0.12 && (0.3..0.8).contains(&st.y);
        let base = shade(
            hex(0x1f1f1f),
            0.85 + 0.15 * fbm3(seed, DVec3::new(st.x * 30.0, st.y * 30.0, 0.0)),
        );
        if slot {
            shade(base, 0.5)
        } else {
            base
        }
    });
    paint_plain(&mut img, steel, hex(0xc0c6cc), seed ^ 1, 25.0);
    paint(&mut img, wood, |st| {
        let g = fbm3(seed ^ 2, DVec3::new(st.x * 4.0, st.y * 30.0, 0.0));
        let grain = ((st.y * 40.0 + g * 6.0) * PI).sin() * 0.5 + 0.5;
        mix(hex(0x9c6b3f), hex(0xc49a6c), grain)
    });
    let mut asm = Assembly::default();
    asm.add(
        box_part(DVec3::new(0.095, 0.068, 0.003), BOX_CELL).translated(DVec3::new(0.080, 0.0, 0.0)),
        blade,
    );
    asm.add(
        box_part(DVec3::new(0.085, 0.014, 0.004), BOX_CELL)
            .translated(DVec3::new(-0.0025, 0.0, 0.0)),
        steel,
    );
    asm.add(
        revolve(&[handle_profile], SEGMENTS).transformed(
            DMat3::from_rotation_y(-FRAC_PI_2),
            DVec3::new(-0.090, 0.0, 0.0),
        ),
        wood,
    );
    asm.finish(img).0
}

/// Six square atlas tiles for a box's faces (square, so the 90° face maps keep texel grids).
fn box_tiles() -> [Region; 6] {
    [
        Region::new(0, 0, 85, 85),
        Region::new(85, 0, 85, 85),
        Region::new(170, 0, 85, 85),
        Region::new(0, 85, 85, 85),
        Region::new(85, 85, 85, 85),
        Region::new(170, 85, 85, 85),
    ]
}

/// A box whose texture is a 3D colour function `g(point, face)` baked into per-face tiles.
fn baked_box(size: DVec3, g: impl Fn(DVec3, usize) -> Rgb) -> Mesh {
    let tiles = box_tiles();
    let mut img = atlas();
    let mut asm = Assembly::default();
    for (k, (face, region)) in box_faces(size, BOX_CELL).into_iter().zip(tiles).enumerate() {
        paint(&mut img, region, |st| {
            g(box_face_point(size * 0.5, BOX_FACES[k], st), k)
        });
        asm.add(face, region);
    }
    asm.finish(img).0
}

/// A square-section wood block; the grain is a function of (distance from the z axis,
/// max(|x|, |y|), min(|x|, |y|), |z|), invariant under the block's 8 rotations.
fn wood_block() -> Mesh {
    let seed = seed_of("wood_block");
    baked_box(DVec3::new(0.085, 0.085, 0.200), |p, _| {
        let (ax, ay) = (p.x.abs(), p.y.abs());
        let q = DVec3::new(ax.max(ay), ax.min(ay), p.z.abs());
        let n = fbm3(seed, q * 60.0);
        let rho = (p.x * p.x + p.y * p.y).sqrt();
        let rings = ((rho / 0.006 + 2.5 * n) * std::f64::consts::TAU).sin() * 0.5 + 0.5;
        mix(hex(0xc8a165), hex(0x9a6b3a), rings * 0.7 + 0.3 * n)
    })
}

/// A foam brick; porous noise as a function of (|x|, |y|, |z|), the ±z faces a darker tone, so
/// that only the three 180° turns are symmetries.
fn foam_brick() -> Mesh {
    let seed = seed_of("foam_brick");
    baked_box(DVec3::new(0.075, 0.050, 0.050), |p, face| {
        let q = p.abs();
        let pores = fbm3(seed, q * 500.0);
        let base = if face >= 4 {
            hex(0xb22222)
        } else {
            hex(0xe53e3e)
        };
        if pores < 0.3 {
            shade(base, 0.6)
        } else {
            shade(base, 0.85 + 0.15 * pores)
        }
    })
}
