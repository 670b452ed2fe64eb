//! Uniform random points on a mesh surface, with normals, for point-cloud training data and
//! metrics.
//!
//! Triangles are drawn with probability ∝ area (cumulative f64 areas and a binary search), points
//! inside a triangle with uniform barycentric coordinates (the fold `u + v > 1 → 1-u, 1-v`).
//! This module must never depend on thread count or global state: one ChaCha8 stream per call,
//! seeded by the caller.

use glam::Vec3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{triangle_area_f64, Mesh};

/// A point on the surface (metres, model frame) and its unit normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceSample {
    /// Position, metres.
    pub p: Vec3,
    /// Unit normal.
    pub n: Vec3,
}

pub(crate) fn sample_surface(mesh: &Mesh, n: usize, seed: u64) -> Vec<SurfaceSample> {
    let m = mesh.indices.len();
    if n == 0 || m == 0 {
        return Vec::new();
    }
    let mut cum = Vec::with_capacity(m);
    let mut total = 0.0f64;
    for t in &mesh.indices {
        total += triangle_area_f64(&mesh.positions, t);
        cum.push(total);
    }
    if !(total > 0.0 && total.is_finite()) {
        return Vec::new();
    }
    let normals = mesh
        .normals
        .as_ref()
        .filter(|ns| ns.len() == mesh.positions.len());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let r = rng.random::<f64>() * total;
        // First triangle whose cumulative area exceeds r: zero-area triangles are never chosen.
        let k = cum.partition_point(|&c| c <= r).min(m - 1);
        let t = mesh.indices[k];
        let (a, b, c) = (
            mesh.positions[t[0] as usize],
            mesh.positions[t[1] as usize],
            mesh.positions[t[2] as usize],
        );
        let mut u = rng.random::<f32>();
        let mut v = rng.random::<f32>();
        if u + v > 1.0 {
            u = 1.0 - u;
            v = 1.0 - v;
        }
        let w = (1.0 - u - v).max(0.0);
        let p = a * w + b * u + c * v;
        let face_n = (b - a).cross(c - a).normalize_or(Vec3::Z);
        let nrm = match normals {
            Some(ns) => (ns[t[0] as usize] * w + ns[t[1] as usize] * u + ns[t[2] as usize] * v)
                .normalize_or(face_n),
            None => face_n,
        };
        out.push(SurfaceSample { p, n: nrm });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::test_util::unit_cube;
    use super::*;

    #[test]
    fn cube_samples_lie_on_faces_in_proportion_with_outward_normals() {
        let m = unit_cube();
        let n = 60_000;
        let s = m.sample_surface(n, 7);
        assert_eq!(s.len(), n);
        let mut per_face = [0usize; 6];
        for smp in &s {
            let p = smp.p;
            assert!(
                p.min_element() >= -1e-6 && p.max_element() <= 1.0 + 1e-6,
                "{p}"
            );
            assert!((smp.n.length() - 1.0).abs() < 1e-5);
            // The normal is an axis; the point lies on the matching face.
            let k = (0..3)
                .find(|&k| smp.n[k].abs() > 0.999)
                .expect("axis normal");
            let face_coord = if smp.n[k] > 0.0 { 1.0 } else { 0.0 };
            assert!(
                (p[k] - face_coord).abs() < 1e-6,
                "{p} with normal {}",
                smp.n
            );
            per_face[2 * k + (smp.n[k] > 0.0) as usize] += 1;
        }
        for c in per_face {
            let frac = c as f64 / n as f64;
            // Binomial sd = sqrt(p(1-p)/n) ≈ 0.0015; allow > 5 sd.
            assert!((frac - 1.0 / 6.0).abs() < 0.008, "{per_face:?}");
        }
    }

    #[test]
    fn unequal_triangles_are_chosen_by_area_and_interpolated_normals_are_unit() {
        // Two triangles with areas 0.5 and 1.5 (in the z = 0 plane, disjoint x ranges).
        let mut m = Mesh {
            positions: vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(0.0, 1.0, 0.0),
                Vec3::new(2.0, 0.0, 0.0),
                Vec3::new(5.0, 0.0, 0.0),
                Vec3::new(2.0, 1.0, 0.0),
            ],
            indices: vec![[0, 1, 2], [3, 4, 5]],
            ..Default::default()
        };
        m.normals = Some(vec![
            Vec3::new(1.0, 0.0, 1.0).normalize(),
            Vec3::Z,
            Vec3::new(0.0, -1.0, 1.0).normalize(),
            Vec3::Z,
            Vec3::Z,
            Vec3::Z,
        ]);
        let n = 40_000;
        let s = m.sample_surface(n, 3);
        let big = s.iter().filter(|x| x.p.x >= 2.0 - 1e-6).count() as f64 / n as f64;
        assert!((big - 0.75).abs() < 0.01, "{big}");
        for x in &s {
            assert!(x.p.z.abs() < 1e-6);
            assert!((x.n.length() - 1.0).abs() < 1e-5);
        }
        // Interpolation really happens on the first triangle: normals vary there.
        let tilted = s.iter().filter(|x| x.p.x < 1.5 && x.n.z < 0.99).count();
        assert!(tilted > 0);
    }

    #[test]
    fn deterministic_per_seed() {
        let m = unit_cube();
        assert_eq!(m.sample_surface(100, 42), m.sample_surface(100, 42));
        assert_ne!(m.sample_surface(100, 42), m.sample_surface(100, 43));
    }

    #[test]
    fn empty_and_zero_area_meshes_give_no_samples() {
        assert!(Mesh::default().sample_surface(10, 1).is_empty());
        let flat = Mesh {
            positions: vec![Vec3::ZERO, Vec3::X, Vec3::X * 2.0],
            indices: vec![[0, 1, 2]],
            ..Default::default()
        };
        assert!(flat.sample_surface(10, 1).is_empty());
        assert!(unit_cube().sample_surface(0, 1).is_empty());
    }
}
