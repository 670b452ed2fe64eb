//! Tests of the built-in objects: well-formed, closed, outward, real-sized, centred, textured,
//! deterministic, and every annotated symmetry maps geometry, normals and texture onto
//! themselves.
//!
//! A continuous symmetry can only be checked exactly at the mesh's own angles (multiples of
//! 2π / [`SEGMENTS`]): there every vertex must land on a vertex with the same normal and colour.
//! At arbitrary angles a proptest checks that rotated surface points stay within the chord
//! sagitta of the faceted surface.

use std::collections::HashMap;

use bico_dataset::{Mesh, Pose};
use glam::{DMat3, DVec3};
use proptest::prelude::*;

use super::objects::SEGMENTS;
use super::*;
use crate::render::sample_texture;

fn all() -> Vec<BuiltinObject> {
    builtin_names()
        .iter()
        .map(|n| builtin(n).expect("every listed name builds"))
        .collect()
}

fn bbox(m: &Mesh) -> (DVec3, DVec3) {
    m.positions.iter().fold(
        (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN)),
        |(a, b), p| (a.min(p.as_dvec3()), b.max(p.as_dvec3())),
    )
}

fn vertex_colour(m: &Mesh, i: usize) -> [f32; 3] {
    sample_texture(m.texture.as_ref().unwrap(), m.uvs.as_ref().unwrap()[i])
}

fn colour_at(m: &Mesh, tri: usize, bary: [f64; 3]) -> [f32; 3] {
    let uvs = m.uvs.as_ref().unwrap();
    let t = m.indices[tri];
    let uv = uvs[t[0] as usize] * bary[0] as f32
        + uvs[t[1] as usize] * bary[1] as f32
        + uvs[t[2] as usize] * bary[2] as f32;
    sample_texture(m.texture.as_ref().unwrap(), uv)
}

fn colour_diff(a: [f32; 3], b: [f32; 3]) -> f32 {
    (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max)
}

fn corners(m: &Mesh, tri: usize) -> [DVec3; 3] {
    m.indices[tri].map(|i| m.positions[i as usize].as_dvec3())
}

/// Closest point of triangle (a, b, c) to p, as barycentric weights (Ericson, RTCD 5.1.5).
fn closest_bary(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> [f64; 3] {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return [0.0, 1.0, 0.0];
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return [1.0 - v, v, 0.0];
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return [0.0, 0.0, 1.0];
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return [1.0 - w, 0.0, w];
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return [0.0, 1.0 - w, w];
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    [1.0 - v - w, v, w]
}

/// Nearest surface point of `m` to `p` within `reach` (bounding-box prefilter): (distance,
/// triangle, barycentric), or None when no triangle is that close.
fn locate(m: &Mesh, p: DVec3, reach: f64) -> Option<(f64, usize, [f64; 3])> {
    let mut best: Option<(f64, usize, [f64; 3])> = None;
    for tri in 0..m.indices.len() {
        let [a, b, c] = corners(m, tri);
        let lo = a.min(b).min(c) - DVec3::splat(reach);
        let hi = a.max(b).max(c) + DVec3::splat(reach);
        if p.cmplt(lo).any() || p.cmpgt(hi).any() {
            continue;
        }
        let w = closest_bary(p, a, b, c);
        let d = (a * w[0] + b * w[1] + c * w[2]).distance(p);
        if d <= reach && best.is_none_or(|(bd, _, _)| d < bd) {
            best = Some((d, tri, w));
        }
    }
    best
}

/// How far a transform is from being a symmetry of mesh and texture.
#[derive(Debug, Clone, Copy, Default)]
struct Defect {
    /// Largest distance from a mapped vertex to the nearest vertex, or from a mapped surface
    /// sample to the surface, metres (1.0 when nothing is near).
    geom: f64,
    /// Largest normal mismatch at matching vertices.
    normal: f64,
    /// Largest colour mismatch (linear RGB) at matching vertices and surface samples.
    colour: f32,
}

const CELL: f64 = 1e-4;
const GEOM_TOL: f64 = 1e-5;

fn cell(p: DVec3) -> (i64, i64, i64) {
    let q = (p / CELL).floor();
    (q.x as i64, q.y as i64, q.z as i64)
}

fn defect(m: &Mesh, s: &Pose) -> Defect {
    let mut grid: HashMap<(i64, i64, i64), Vec<usize>> = HashMap::new();
    for (i, p) in m.positions.iter().enumerate() {
        grid.entry(cell(p.as_dvec3())).or_default().push(i);
    }
    let normals = m.normals.as_ref().unwrap();
    let mut out = Defect::default();
    for (i, p) in m.positions.iter().enumerate() {
        let q = s.apply(p.as_dvec3());
        let rn = s.r * normals[i].as_dvec3();
        let c = vertex_colour(m, i);
        let (cx, cy, cz) = cell(q);
        let (mut dist, mut ndiff, mut cdiff) = (1.0f64, f64::INFINITY, f32::INFINITY);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    for &w in grid.get(&(cx + dx, cy + dy, cz + dz)).into_iter().flatten() {
                        let d = m.positions[w].as_dvec3().distance(q);
                        dist = dist.min(d);
                        if d < GEOM_TOL {
                            let nd = (normals[w].as_dvec3() - rn).length();
                            ndiff = ndiff.min(nd);
                            if nd < 1e-3 {
                                cdiff = cdiff.min(colour_diff(c, vertex_colour(m, w)));
                            }
                        }
                    }
                }
            }
        }
        out.geom = out.geom.max(dist);
        out.normal = out.normal.max(ndiff);
        out.colour = out.colour.max(cdiff);
    }
    // Interior surface samples of (up to) 120 triangles: colour is checked away from vertices.
    let stride = (m.indices.len() / 120).max(1);
    for tri in (0..m.indices.len()).step_by(stride) {
        let [a, b, c] = corners(m, tri);
        for w in [
            [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
            [0.6, 0.2, 0.2],
            [0.2, 0.6, 0.2],
            [0.2, 0.2, 0.6],
        ] {
            let p = a * w[0] + b * w[1] + c * w[2];
            match locate(m, s.apply(p), GEOM_TOL) {
                Some((d, t2, w2)) => {
                    out.geom = out.geom.max(d);
                    out.colour = out
                        .colour
                        .max(colour_diff(colour_at(m, tri, w), colour_at(m, t2, w2)));
                }
                None => out.geom = 1.0,
            }
        }
    }
    out
}

/// The annotated symmetries of an object, continuous ones at the mesh's own angles.
fn checked_transforms(o: &BuiltinObject) -> Vec<Pose> {
    let mut out = o.symmetries.discrete.clone();
    for c in &o.symmetries.continuous {
        for k in 1..SEGMENTS {
            let r =
                DMat3::from_axis_angle(c.axis, std::f64::consts::TAU * k as f64 / SEGMENTS as f64);
            out.push(Pose::new(r, c.offset - r * c.offset));
        }
    }
    out
}

#[test]
fn names_are_unique_and_all_build() {
    let names = builtin_names();
    assert!(names.len() >= 12, "only {} built-in objects", names.len());
    let mut seen = std::collections::HashSet::new();
    for n in names {
        assert!(seen.insert(*n), "duplicate name {n}");
        assert!(
            n.chars().all(|c| c.is_ascii_lowercase() || c == '_'),
            "{n} is not snake_case"
        );
        assert_eq!(builtin(n).unwrap().name, *n);
    }
    assert!(builtin("no_such_object").is_none());
}

#[test]
fn meshes_are_well_formed() {
    for o in all() {
        let m = &o.mesh;
        let n = m.positions.len();
        assert!(n > 0 && !m.indices.is_empty(), "{}: empty", o.name);
        assert!(n <= 5000, "{}: {n} vertices", o.name);
        assert!(m.positions.iter().all(|p| p.is_finite()), "{}", o.name);
        assert!(
            m.indices.iter().flatten().all(|&i| (i as usize) < n),
            "{}: index out of range",
            o.name
        );
        let normals = m.normals.as_ref().expect("normals");
        assert_eq!(normals.len(), n);
        for v in normals {
            assert!((v.length() - 1.0).abs() < 1e-5, "{}: normal {v}", o.name);
        }
        let uvs = m.uvs.as_ref().expect("uvs");
        assert_eq!(uvs.len(), n);
        assert!(uvs
            .iter()
            .all(|uv| (0.0..=1.0).contains(&uv.x) && (0.0..=1.0).contains(&uv.y)));
        let tex = m.texture.as_ref().expect("texture");
        assert!((128..=256).contains(&tex.width()) && (128..=256).contains(&tex.height()));
        // Not a flat colour: the RGB branch must have something to see.
        let first = tex.get_pixel(0, 0);
        let distinct = tex.pixels().filter(|p| *p != first).count();
        assert!(distinct > 1000, "{}: texture nearly uniform", o.name);
        for t in 0..m.indices.len() {
            let [a, b, c] = corners(m, t);
            assert!(
                (b - a).cross(c - a).length() > 1e-12,
                "{}: degenerate triangle {t}",
                o.name
            );
        }
    }
}

#[test]
fn meshes_are_closed_and_outward() {
    for o in all() {
        let m = &o.mesh;
        // Weld by position: every directed edge must be matched by as many reversed ones.
        let key = |i: u32| {
            let p = m.positions[i as usize].as_dvec3() * 1e7;
            (p.x.round() as i64, p.y.round() as i64, p.z.round() as i64)
        };
        let mut edges: HashMap<_, i64> = HashMap::new();
        for t in &m.indices {
            for k in 0..3 {
                let (a, b) = (key(t[k]), key(t[(k + 1) % 3]));
                *edges.entry((a, b)).or_default() += 1;
                *edges.entry((b, a)).or_default() -= 1;
            }
        }
        let open = edges.values().filter(|&&v| v != 0).count();
        assert_eq!(open, 0, "{}: {open} unbalanced edges", o.name);
        let volume: f64 = (0..m.indices.len())
            .map(|t| {
                let [a, b, c] = corners(m, t);
                a.dot(b.cross(c)) / 6.0
            })
            .sum();
        assert!(volume > 1e-6, "{}: signed volume {volume}", o.name);
        let normals = m.normals.as_ref().unwrap();
        for (ti, t) in m.indices.iter().enumerate() {
            let [a, b, c] = corners(m, ti);
            let face = (b - a).cross(c - a);
            let vn: DVec3 = t.iter().map(|&i| normals[i as usize].as_dvec3()).sum();
            assert!(
                face.dot(vn) > 0.0,
                "{}: triangle {ti} faces inwards",
                o.name
            );
        }
    }
}

#[test]
fn sizes_are_real_and_origin_is_bbox_centre() {
    for o in all() {
        let (lo, hi) = bbox(&o.mesh);
        let ext = hi - lo;
        assert!(
            (0.04..=0.30).contains(&ext.max_element()) && ext.min_element() >= 0.002,
            "{}: extent {ext}",
            o.name
        );
        let centre = (lo + hi) * 0.5;
        assert!(centre.length() < 1e-6, "{}: bbox centre {centre}", o.name);
    }
}

#[test]
fn there_are_continuous_and_discrete_symmetries() {
    let objs = all();
    assert!(objs.iter().any(|o| !o.symmetries.continuous.is_empty()));
    assert!(objs.iter().any(|o| !o.symmetries.discrete.is_empty()));
    let by = |n: &str| {
        objs.iter()
            .find(|o| o.name == n)
            .unwrap()
            .symmetries
            .clone()
    };
    assert_eq!(by("soup_can").continuous.len(), 1);
    assert_eq!(by("wood_block").discrete.len(), 7);
    assert_eq!(by("foam_brick").discrete.len(), 3);
    assert!(by("mug").is_empty() && by("bottle").is_empty());
}

#[test]
fn annotated_symmetries_map_mesh_and_texture_onto_themselves() {
    for o in all() {
        for (k, s) in checked_transforms(&o).iter().enumerate() {
            let d = defect(&o.mesh, s);
            assert!(
                d.geom < GEOM_TOL,
                "{} transform {k}: geometry off by {}",
                o.name,
                d.geom
            );
            assert!(
                d.normal < 1e-3,
                "{} transform {k}: normals off by {}",
                o.name,
                d.normal
            );
            assert!(
                d.colour < 0.02,
                "{} transform {k}: colour off by {}",
                o.name,
                d.colour
            );
        }
    }
}

#[test]
fn the_symmetry_check_rejects_what_is_not_a_symmetry() {
    let quarter = Pose::from_axis_angle(DVec3::Z, std::f64::consts::FRAC_PI_2);
    // The bottle's shape is a solid of revolution but its label is not: colour must fail.
    let bottle = builtin("bottle").unwrap();
    let d = defect(&bottle.mesh, &quarter);
    assert!(
        d.geom < GEOM_TOL,
        "bottle shape should be revolution: {}",
        d.geom
    );
    assert!(d.colour > 0.1, "label not detected: {}", d.colour);
    // The mug's handle breaks the shape.
    assert!(defect(&builtin("mug").unwrap().mesh, &quarter).geom > 1e-3);
    // The foam brick is not square in section: 90° about x fails (texture: darker ±z faces).
    let foam = builtin("foam_brick").unwrap();
    let d = defect(
        &foam.mesh,
        &Pose::from_axis_angle(DVec3::X, std::f64::consts::FRAC_PI_2),
    );
    assert!(d.geom > 1e-3 || d.colour > 0.05);
    // The wood block's 90° about x swaps a long and a short side.
    let wood = builtin("wood_block").unwrap();
    assert!(
        defect(
            &wood.mesh,
            &Pose::from_axis_angle(DVec3::X, std::f64::consts::FRAC_PI_2)
        )
        .geom
            > 1e-3
    );
}

#[test]
fn objects_are_deterministic_and_distinct() {
    for n in builtin_names() {
        let (a, b) = (builtin(n).unwrap(), builtin(n).unwrap());
        assert_eq!(a.mesh, b.mesh, "{n}");
        assert_eq!(
            a.mesh.texture.as_ref().unwrap().as_raw(),
            b.mesh.texture.as_ref().unwrap().as_raw()
        );
        assert_eq!(a.symmetries, b.symmetries);
    }
    let t1 = builtin("cracker_box").unwrap().mesh.texture.unwrap();
    let t2 = builtin("sugar_box").unwrap().mesh.texture.unwrap();
    assert_ne!(t1.as_raw(), t2.as_raw());
}

#[test]
fn models_have_exact_diameters() {
    let m = builtin_model("soup_can", 7).unwrap();
    assert_eq!(m.obj_id, 7);
    assert_eq!(m.points.len(), m.mesh.positions.len());
    // Can (r 33.5 mm, h 102 mm, 3 mm bevels): the widest chord is between opposite rim
    // vertices at r − 3 mm across the full height, or full radius across h − 6 mm.
    let expect = (0.061f64.hypot(0.102)).max(0.067f64.hypot(0.096));
    assert!(
        (m.diameter - expect).abs() < 1e-6,
        "{} vs {expect}",
        m.diameter
    );
    for n in builtin_names() {
        let m = builtin_model(n, 1).unwrap();
        let (lo, hi) = bbox(&m.mesh);
        let ext = hi - lo;
        assert!(
            m.diameter >= ext.max_element() - 1e-9 && m.diameter <= ext.length() + 1e-9,
            "{n}"
        );
    }
    let w = builtin_model("wood_block", 1).unwrap();
    let expect = (0.085f64.powi(2) * 2.0 + 0.2f64.powi(2)).sqrt();
    assert!((w.diameter - expect).abs() < 1e-6);
    assert!(matches!(
        builtin_model("unknown", 1),
        Err(LibraryError::UnknownObject { .. })
    ));
}

#[test]
fn load_object_scales_and_rejects() {
    let a = load_object("mug", 1.0).unwrap();
    let b = load_object("mug", 0.5).unwrap();
    let (ea, eb) = (bbox(&a.mesh), bbox(&b.mesh));
    assert!(((ea.1 - ea.0) * 0.5 - (eb.1 - eb.0)).length() < 1e-7);
    assert!(matches!(
        load_object("mug", 0.0),
        Err(LibraryError::BadScale { .. })
    ));
    assert!(matches!(
        load_object("mug", f64::NAN),
        Err(LibraryError::BadScale { .. })
    ));
    let e = load_object("models/obj_000001.ply", 1.0).unwrap_err();
    assert!(e.to_string().contains("obj_000001.ply"));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// At any angle, a continuous symmetry moves surface points by at most the chord sagitta
    /// r (1 − cos(π / SEGMENTS)) off the faceted surface.
    #[test]
    fn continuous_symmetry_holds_at_any_angle(
        obj in prop::sample::select(vec!["soup_can", "tuna_can", "bowl"]),
        angle in 0.0f64..std::f64::consts::TAU,
        tri_pick in 0.0f64..1.0,
        (w0, w1) in (0.0f64..1.0, 0.0f64..1.0),
    ) {
        let o = builtin(obj).unwrap();
        let m = &o.mesh;
        let c = o.symmetries.continuous[0];
        let (lo, hi) = bbox(m);
        let r_max = ((hi - lo) * 0.5).x.max(((hi - lo) * 0.5).y);
        let sagitta = r_max * (1.0 - (std::f64::consts::PI / SEGMENTS as f64).cos());
        let tri = ((tri_pick * m.indices.len() as f64) as usize).min(m.indices.len() - 1);
        let (w0, w1) = if w0 + w1 > 1.0 { (1.0 - w0, 1.0 - w1) } else { (w0, w1) };
        let [a, b, cc] = corners(m, tri);
        let p = a * w0 + b * w1 + cc * (1.0 - w0 - w1);
        let r = DMat3::from_axis_angle(c.axis, angle);
        let q = r * (p - c.offset) + c.offset;
        let hit = locate(m, q, 2.0 * sagitta + 1e-6);
        prop_assert!(hit.is_some(), "{obj}: rotated point left the surface");
        prop_assert!(hit.unwrap().0 <= sagitta + 1e-6);
    }
}
