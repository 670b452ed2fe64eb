//! Convex hulls and quasi-static stable resting poses of a mesh.
//!
//! The hull's triangles are merged into planar faces. A face is stable when the centre of mass,
//! projected along the face normal, falls inside it. The probability of resting on a stable
//! face is estimated quasi-statically: a fixed Fibonacci set of directions from the centre of
//! mass picks the face it first drops onto; an unstable face tips over the edge the projected
//! centre of mass lies beyond, onto the neighbouring face, until a stable face is reached.
//! Everything here is deterministic (no randomness at all) and never panics on a degenerate
//! mesh: it returns `None` instead.

use glam::{DQuat, DVec3, Vec3};
use parry3d::shape::ConvexPolyhedron;
use std::collections::HashMap;

/// One stable resting face of a hull, model frame.
#[derive(Debug, Clone, PartialEq)]
pub struct StableFace {
    /// Outward unit normal of the face (the object rests with it pointing down).
    pub normal: DVec3,
    /// Probability of coming to rest on this face (the stable faces sum to 1).
    pub probability: f64,
    /// Smallest distance of the projected centre of mass to the face's edges, metres.
    pub margin_m: f64,
}

/// A mesh's convex hull, centre of mass and stable faces (model frame, metres).
#[derive(Debug, Clone)]
pub struct HullInfo {
    /// Hull vertices.
    pub points: Vec<DVec3>,
    /// The hull as a parry shape, for collision queries.
    pub shape: ConvexPolyhedron,
    /// Centre of mass (uniform density of the mesh's solid, or of the hull when the mesh is not
    /// a closed solid).
    pub com: DVec3,
    /// Bounding-sphere centre and radius of the hull points.
    pub centre: DVec3,
    /// Bounding-sphere radius, metres.
    pub radius: f64,
    /// Stable faces, by decreasing probability; never empty.
    pub stable: Vec<StableFace>,
}

struct Group {
    normal: DVec3,
    offset: f64,
    /// Directed boundary edges (interior on the left seen from outside).
    edges: Vec<(u32, u32)>,
}

/// Signed volume and centroid of a closed triangle soup (origin-tetrahedra sums).
fn volume_centroid(points: &[DVec3], tris: &[[u32; 3]]) -> (f64, DVec3) {
    let mut vol = 0.0;
    let mut acc = DVec3::ZERO;
    for t in tris {
        let [a, b, c] = t.map(|i| points[i as usize]);
        let v = a.dot(b.cross(c)) / 6.0;
        vol += v;
        acc += (a + b + c) * (v / 4.0);
    }
    if vol.abs() > 0.0 {
        (vol, acc / vol)
    } else {
        (0.0, DVec3::ZERO)
    }
}

/// Fibonacci sphere directions (deterministic, near-uniform).
fn fibonacci(n: usize) -> impl Iterator<Item = DVec3> {
    let golden = std::f64::consts::PI * (3.0 - 5.0f64.sqrt());
    (0..n).map(move |i| {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let a = golden * i as f64;
        DVec3::new(r * a.cos(), r * a.sin(), z)
    })
}

/// Hull, centre of mass and stable faces of `positions`/`indices` (model frame, metres).
/// `None` when the points are degenerate (fewer than 4 non-coplanar points).
pub fn analyse(positions: &[Vec3], indices: &[[u32; 3]]) -> Option<HullInfo> {
    let used: Vec<Vec3> = if indices.is_empty() {
        positions.to_vec()
    } else {
        let mut seen = vec![false; positions.len()];
        let mut v = Vec::new();
        for &i in indices.iter().flatten() {
            let i = i as usize;
            if i < positions.len() && !seen[i] {
                seen[i] = true;
                v.push(positions[i]);
            }
        }
        v
    };
    if used.len() < 4 || used.iter().any(|p| !p.is_finite()) {
        return None;
    }
    let (hp, mut ht) = parry3d::transformation::try_convex_hull(&used).ok()?;
    if ht.len() < 4 {
        return None;
    }
    let points: Vec<DVec3> = hp.iter().map(|p| p.as_dvec3()).collect();
    let inner = points.iter().copied().sum::<DVec3>() / points.len() as f64;
    // Orient every triangle outwards.
    for t in &mut ht {
        let [a, b, c] = t.map(|i| points[i as usize]);
        if (b - a).cross(c - a).dot((a + b + c) / 3.0 - inner) < 0.0 {
            t.swap(1, 2);
        }
    }
    let (hull_vol, hull_com) = volume_centroid(&points, &ht);
    if hull_vol <= 1e-15 {
        return None;
    }
    let mesh_pts: Vec<DVec3> = positions.iter().map(|p| p.as_dvec3()).collect();
    let valid_idx = indices
        .iter()
        .all(|t| t.iter().all(|&i| (i as usize) < positions.len()));
    let (mesh_vol, mesh_com) = if valid_idx {
        volume_centroid(&mesh_pts, indices)
    } else {
        (0.0, DVec3::ZERO)
    };
    // A closed, outward solid has a positive volume below the hull's; anything else (open
    // scans, flipped triangles) falls back to the hull's centroid.
    let com = if mesh_vol > 0.05 * hull_vol && mesh_vol <= hull_vol * 1.001 {
        mesh_com
    } else {
        hull_com
    };
    let groups = merge_faces(&points, &ht);
    let shape = ConvexPolyhedron::from_convex_mesh(hp.clone(), &ht)
        .or_else(|| ConvexPolyhedron::from_convex_hull(&hp))?;
    let (lo, hi) = points.iter().fold(
        (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN)),
        |(a, b), p| (a.min(*p), b.max(*p)),
    );
    let centre = (lo + hi) * 0.5;
    let radius = points
        .iter()
        .map(|p| p.distance(centre))
        .fold(0.0, f64::max);
    let stable = stable_faces(&points, &groups, com, radius);
    Some(HullInfo {
        points,
        shape,
        com,
        centre,
        radius,
        stable,
    })
}

/// Merges adjacent coplanar hull triangles into faces with directed boundary edges.
fn merge_faces(points: &[DVec3], tris: &[[u32; 3]]) -> Vec<Group> {
    let normals: Vec<DVec3> = tris
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| points[i as usize]);
            (b - a).cross(c - a).normalize_or_zero()
        })
        .collect();
    let mut edge_tri: HashMap<(u32, u32), usize> = HashMap::new();
    for (k, t) in tris.iter().enumerate() {
        for e in 0..3 {
            edge_tri.insert((t[e], t[(e + 1) % 3]), k);
        }
    }
    // Union-find over triangles whose normals agree within ~0.5°.
    let mut parent: Vec<usize> = (0..tris.len()).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for (k, t) in tris.iter().enumerate() {
        for e in 0..3 {
            if let Some(&o) = edge_tri.get(&(t[(e + 1) % 3], t[e])) {
                if normals[k].dot(normals[o]) > 1.0 - 4e-5 {
                    let (a, b) = (find(&mut parent, k), find(&mut parent, o));
                    if a != b {
                        parent[a.max(b)] = a.min(b);
                    }
                }
            }
        }
    }
    let mut group_of: HashMap<usize, usize> = HashMap::new();
    let mut groups: Vec<Group> = Vec::new();
    let mut areas: Vec<f64> = Vec::new();
    for (k, t) in tris.iter().enumerate() {
        let root = find(&mut parent, k);
        let g = *group_of.entry(root).or_insert_with(|| {
            groups.push(Group {
                normal: DVec3::ZERO,
                offset: 0.0,
                edges: Vec::new(),
            });
            areas.push(0.0);
            groups.len() - 1
        });
        let [a, b, c] = t.map(|i| points[i as usize]);
        let n2 = (b - a).cross(c - a);
        groups[g].normal += n2;
        areas[g] += n2.length();
        for e in 0..3 {
            let (p, q) = (t[e], t[(e + 1) % 3]);
            let inner = edge_tri
                .get(&(q, p))
                .is_some_and(|&o| find(&mut parent, o) == root);
            if !inner {
                groups[g].edges.push((p, q));
            }
        }
    }
    for g in &mut groups {
        g.normal = g.normal.normalize_or_zero();
        g.offset = g
            .edges
            .iter()
            .map(|&(p, _)| g.normal.dot(points[p as usize]))
            .fold(f64::MIN, f64::max);
    }
    groups
}

/// Signed distances of the projected centre of mass to each boundary edge of `g` (positive
/// inside); returns the minimum and the edge attaining it.
fn edge_margin(points: &[DVec3], g: &Group, com: DVec3) -> (f64, (u32, u32)) {
    let p = com - g.normal * (g.normal.dot(com) - g.offset);
    let mut best = (f64::MAX, g.edges[0]);
    for &(a, b) in &g.edges {
        let (pa, pb) = (points[a as usize], points[b as usize]);
        let e = pb - pa;
        let len = e.length();
        if len <= 0.0 {
            continue;
        }
        let s = g.normal.dot(e.cross(p - pa)) / len;
        if s < best.0 {
            best = (s, (a, b));
        }
    }
    best
}

fn stable_faces(points: &[DVec3], groups: &[Group], com: DVec3, radius: f64) -> Vec<StableFace> {
    let eps = 1e-4 * radius.max(1e-3);
    let margins: Vec<(f64, (u32, u32))> = groups
        .iter()
        .map(|g| {
            if g.edges.is_empty() {
                (f64::MIN, (0, 0))
            } else {
                edge_margin(points, g, com)
            }
        })
        .collect();
    // Which group lies across each directed boundary edge.
    let mut edge_group: HashMap<(u32, u32), usize> = HashMap::new();
    for (gi, g) in groups.iter().enumerate() {
        for &e in &g.edges {
            edge_group.insert(e, gi);
        }
    }
    let stable: Vec<bool> = margins.iter().map(|m| m.0 > eps).collect();
    let roll_to: Vec<Option<usize>> = margins
        .iter()
        .enumerate()
        .map(|(gi, m)| {
            if stable[gi] {
                None
            } else {
                edge_group.get(&(m.1 .1, m.1 .0)).copied()
            }
        })
        .collect();
    let mut counts = vec![0usize; groups.len()];
    for d in fibonacci(4096) {
        // The face the ray from the centre of mass leaves the hull through.
        let mut first = None;
        let mut best = 0.0;
        for (gi, g) in groups.iter().enumerate() {
            let h = g.offset - g.normal.dot(com);
            if h <= 1e-12 {
                continue;
            }
            let s = d.dot(g.normal) / h;
            if s > best {
                best = s;
                first = Some(gi);
            }
        }
        let Some(mut g) = first else { continue };
        let mut steps = 0;
        while !stable[g] && steps <= groups.len() {
            match roll_to[g] {
                Some(n) => g = n,
                None => break,
            }
            steps += 1;
        }
        if stable[g] {
            counts[g] += 1;
        }
    }
    let total: usize = counts.iter().sum();
    let mut out: Vec<StableFace> = if total > 0 {
        counts
            .iter()
            .enumerate()
            .filter(|(_, &c)| c > 0)
            .map(|(gi, &c)| StableFace {
                normal: groups[gi].normal,
                probability: c as f64 / total as f64,
                margin_m: margins[gi].0,
            })
            .collect()
    } else {
        // Numerically no face is stable: rest on the one whose edge margin is largest.
        let gi = (0..groups.len())
            .max_by(|&a, &b| margins[a].0.total_cmp(&margins[b].0))
            .unwrap_or(0);
        vec![StableFace {
            normal: groups[gi].normal,
            probability: 1.0,
            margin_m: margins[gi].0,
        }]
    };
    out.sort_by(|a, b| {
        b.probability
            .total_cmp(&a.probability)
            .then(a.normal.x.total_cmp(&b.normal.x))
            .then(a.normal.y.total_cmp(&b.normal.y))
            .then(a.normal.z.total_cmp(&b.normal.z))
    });
    out
}

/// The rotation (model → world) that puts `normal` straight down (−z world).
pub fn rest_rotation(normal: DVec3) -> DQuat {
    DQuat::from_rotation_arc(normal.normalize(), DVec3::NEG_Z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shapes;
    use proptest::prelude::*;

    #[test]
    fn cube_rests_on_six_faces_equally() {
        let m = shapes::cuboid(Vec3::splat(0.1));
        let h = analyse(&m.positions, &m.indices).unwrap();
        assert_eq!(h.stable.len(), 6);
        for f in &h.stable {
            assert!((f.probability - 1.0 / 6.0).abs() < 0.02, "{f:?}");
            assert!((f.margin_m - 0.05).abs() < 1e-6);
        }
        assert!(h.com.length() < 1e-9);
    }

    #[test]
    fn flat_box_rests_mostly_on_its_large_faces() {
        let m = shapes::cuboid(Vec3::new(0.2, 0.2, 0.02));
        let h = analyse(&m.positions, &m.indices).unwrap();
        let top = h
            .stable
            .iter()
            .filter(|f| f.normal.z.abs() > 0.99)
            .map(|f| f.probability)
            .sum::<f64>();
        assert!(top > 0.8, "{:?}", h.stable);
    }

    #[test]
    fn a_wedge_off_its_base_is_not_stable_there() {
        // A leaning prism: its centre of mass projects outside the short side face.
        let pts = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.1, 0.0, 0.0),
            Vec3::new(0.3, 0.0, 0.05),
            Vec3::new(0.0, 0.1, 0.0),
            Vec3::new(0.1, 0.1, 0.0),
            Vec3::new(0.3, 0.1, 0.05),
        ];
        let h = analyse(&pts, &[]).unwrap();
        assert!(!h.stable.is_empty());
        let sum: f64 = h.stable.iter().map(|f| f.probability).sum();
        assert!((sum - 1.0).abs() < 1e-9);
        assert!(h.stable.iter().all(|f| f.margin_m > 0.0));
    }

    #[test]
    fn degenerate_points_give_none() {
        let pts = [Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::X + Vec3::Y];
        assert!(analyse(&pts, &[]).is_none());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(16))]
        #[test]
        fn stable_faces_hold_the_centre_of_mass(
            sx in 0.02f32..0.3, sy in 0.02f32..0.3, sz in 0.02f32..0.3, cyl in any::<bool>()
        ) {
            let m = if cyl { shapes::cylinder(sx * 0.5, sz, 12) } else { shapes::cuboid(Vec3::new(sx, sy, sz)) };
            let h = analyse(&m.positions, &m.indices).unwrap();
            let sum: f64 = h.stable.iter().map(|f| f.probability).sum();
            prop_assert!((sum - 1.0).abs() < 1e-9);
            for f in &h.stable {
                prop_assert!(f.margin_m > 0.0);
                // Resting on it, the face is the lowest part and the centre of mass is above it.
                let q = rest_rotation(f.normal);
                let zmin = h.points.iter().map(|p| (q * *p).z).fold(f64::MAX, f64::min);
                let com = q * h.com;
                prop_assert!(com.z > zmin);
            }
        }
    }
}
