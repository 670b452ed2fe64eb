//! Tests of composition: configuration errors, non-interpenetration, resting and stability,
//! determinism, camera look-at, and occlusion targeting checked by an independent render.

use super::*;
use crate::render::CpuRenderer;
use crate::shapes;
use crate::visibility::{compute_visibility, VisibilityOptions};
use proptest::prelude::*;

fn object_meshes() -> Vec<Mesh> {
    vec![
        shapes::cuboid(Vec3::new(0.08, 0.05, 0.12)),
        shapes::cylinder(0.035, 0.11, 16),
        shapes::icosphere(0.04, 1),
        shapes::cuboid(Vec3::new(0.15, 0.15, 0.03)),
    ]
}

fn composer(cfg: &ComposeConfig, meshes: &[Mesh]) -> Composer {
    let objs: Vec<ComposeObject> = meshes
        .iter()
        .enumerate()
        .map(|(i, m)| ComposeObject {
            mesh: m,
            obj_id: i as u32 + 1,
        })
        .collect();
    Composer::new(cfg, &objs).unwrap()
}

fn small_camera() -> Intrinsics {
    Intrinsics::new(180.0, 180.0, 79.5, 59.5, 160, 120).unwrap()
}

/// 4-8 instances and 2-5 distractors on a 0.4 x 0.3 m table.
fn crowded_table() -> ComposeConfig {
    ComposeConfig {
        instances: [4, 8],
        distractors: [2, 5],
        placement: Placement::Table {
            extent_m: [0.4, 0.3],
        },
        ..ComposeConfig::default()
    }
}

/// 5-8 instances and 1-3 distractors floating in a 0.4 x 0.4 x 0.3 m box.
fn free_floating() -> ComposeConfig {
    ComposeConfig {
        instances: [5, 8],
        distractors: [1, 3],
        placement: Placement::Free {
            box_m: [0.4, 0.4, 0.3],
        },
        ..ComposeConfig::default()
    }
}

/// World pose (model → world) of every placed body, with its hull.
fn bodies<'a>(c: &'a Composer, s: &ComposedScene) -> Vec<(Pose, &'a HullInfo, Role)> {
    let w_from_c = s.cam_w2c.inverse();
    s.placed
        .iter()
        .filter_map(|p| {
            let hull = match p.role {
                Role::Target | Role::Distractor => &c.body(p.mesh_index)?.hull,
                Role::Occluder => &c.occluders[p.mesh_index - c.first_occluder()].hull,
                Role::Support => return None,
            };
            Some((w_from_c.compose(&p.pose), hull, p.role))
        })
        .collect()
}

/// Smallest signed hull separation between any two placed bodies (negative = penetration), m.
fn min_pair_distance(c: &Composer, s: &ComposedScene) -> f64 {
    let b = bodies(c, s);
    let mut min = f64::MAX;
    for i in 0..b.len() {
        for j in i + 1..b.len() {
            min = min.min(separation(&b[i].0, b[i].1, &b[j].0, b[j].1));
        }
    }
    min
}

/// Signed separation of two posed convex hulls by the separating-axis test over both hulls'
/// face normals and every cross product of an edge of one with an edge of the other: the largest
/// gap between the hulls' extents along those axes. For overlapping polytopes that is exactly
/// minus the penetration depth; for disjoint ones it is positive (a lower bound of the
/// distance). Independent of the composer's GJK distance query, and of parry's `contact`, which
/// with zero prediction reports some disjoint hull pairs as penetrating (seed
/// 8900393722020266886 below: two spheres 9.8 mm apart reported at −1.9 mm).
fn separation(pa: &Pose, a: &HullInfo, pb: &Pose, b: &HullInfo) -> f64 {
    let ca = pa.apply(a.centre);
    let cb = pb.apply(b.centre);
    let bound = ca.distance(cb) - a.radius - b.radius;
    if bound > 0.0 {
        return bound;
    }
    let wa: Vec<DVec3> = a.points.iter().map(|p| pa.apply(*p)).collect();
    let wb: Vec<DVec3> = b.points.iter().map(|p| pb.apply(*p)).collect();
    let dvec = |v: parry3d::math::Vector| DVec3::new(v.x as f64, v.y as f64, v.z as f64);
    let normals = |pose: &Pose, h: &HullInfo| -> Vec<DVec3> {
        h.shape
            .faces()
            .iter()
            .map(|f| pose.r * dvec(f.normal))
            .collect()
    };
    let edges = |pose: &Pose, h: &HullInfo| -> Vec<DVec3> {
        let pts = &h.points;
        h.shape
            .edges()
            .iter()
            .map(|e| pose.r * (pts[e.vertices[1] as usize] - pts[e.vertices[0] as usize]))
            .collect()
    };
    let gap = |d: DVec3| -> f64 {
        let span = |w: &[DVec3]| {
            w.iter()
                .map(|p| p.dot(d))
                .fold((f64::MAX, f64::MIN), |(lo, hi), x| (lo.min(x), hi.max(x)))
        };
        let (alo, ahi) = span(&wa);
        let (blo, bhi) = span(&wb);
        (blo - ahi).max(alo - bhi)
    };
    let mut best = f64::MIN;
    for n in normals(pa, a).into_iter().chain(normals(pb, b)) {
        best = best.max(gap(n.normalize()));
    }
    let eb = edges(pb, b);
    for ea in edges(pa, a) {
        for e in &eb {
            let d = ea.cross(*e);
            // Parallel edges add no axis beyond the face normals.
            if d.length_squared() > 1e-12 * ea.length_squared() * e.length_squared() {
                best = best.max(gap(d.normalize()));
            }
        }
    }
    best
}

#[test]
fn separation_is_exact_for_overlapping_and_apart_cubes() {
    let cube = stable::analyse(
        &shapes::cuboid(Vec3::splat(0.1)).positions,
        &shapes::cuboid(Vec3::splat(0.1)).indices,
    )
    .unwrap();
    let at = |r: DQuat, t: DVec3| Pose {
        r: glam::DMat3::from_quat(r),
        t,
    };
    let id = at(DQuat::IDENTITY, DVec3::ZERO);
    // Face to face, 2 cm apart and 1 cm into each other.
    let d = separation(
        &id,
        &cube,
        &at(DQuat::IDENTITY, DVec3::new(0.12, 0.0, 0.0)),
        &cube,
    );
    assert!((d - 0.02).abs() < 1e-6, "{d}");
    let d = separation(
        &id,
        &cube,
        &at(DQuat::IDENTITY, DVec3::new(0.0, 0.09, 0.0)),
        &cube,
    );
    assert!((d + 0.01).abs() < 1e-6, "{d}");
    // An edge of a cube turned 45° about z and 45° about x pushed 3 mm into the other's face
    // region (corner to face): the axis is a face normal, depth 3 mm.
    let q = DQuat::from_rotation_z(std::f64::consts::FRAC_PI_4);
    let reach = 0.05 * std::f64::consts::SQRT_2;
    let d = separation(
        &id,
        &cube,
        &at(q, DVec3::new(0.05 + reach - 0.003, 0.0, 0.0)),
        &cube,
    );
    assert!((d + 0.003).abs() < 1e-6, "{d}");
    // Crossed edges: one cube turned 45° about z, the other 45° about x, meeting edge to edge
    // along y 4 mm apart; only an edge-pair axis (not a face normal) sees the gap.
    let qx = DQuat::from_rotation_x(std::f64::consts::FRAC_PI_4);
    let d = separation(
        &at(q, DVec3::ZERO),
        &cube,
        &at(qx, DVec3::new(0.0, 2.0 * reach + 0.004, 0.0)),
        &cube,
    );
    assert!((d - 0.004).abs() < 1e-6, "{d}");
}

/// Checks a resting body: lowest point on z = 0 and the centre of mass above the convex hull
/// of its contact points.
fn assert_resting(pose: &Pose, hull: &HullInfo) {
    let w: Vec<DVec3> = hull.points.iter().map(|p| pose.apply(*p)).collect();
    let zmin = w.iter().map(|p| p.z).fold(f64::MAX, f64::min);
    assert!(zmin.abs() < 2e-3, "min z {zmin} is not on the support");
    let contact: Vec<glam::DVec2> = w
        .iter()
        .filter(|p| p.z < zmin + 1e-3)
        .map(|p| p.truncate())
        .collect();
    assert!(contact.len() >= 3, "rests on {} points", contact.len());
    let poly = occlusion_hull(contact);
    let com = pose.apply(hull.com).truncate();
    let n = poly.len();
    let inside = (0..n).all(|i| (poly[(i + 1) % n] - poly[i]).perp_dot(com - poly[i]) >= -1e-6);
    assert!(
        inside,
        "centre of mass {com:?} outside the support polygon {poly:?}"
    );
}

fn occlusion_hull(p: Vec<glam::DVec2>) -> Vec<glam::DVec2> {
    // Gift wrapping is enough for a handful of test points.
    let mut pts = p;
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup_by(|a, b| a.distance(*b) < 1e-9);
    let start = pts[0];
    let mut hull = vec![start];
    let mut cur = start;
    loop {
        let mut next = pts[0];
        for &q in &pts {
            if next == cur || (next - cur).perp_dot(q - cur) < 0.0 {
                next = q;
            }
        }
        if next == start || hull.len() > pts.len() {
            break;
        }
        hull.push(next);
        cur = next;
    }
    hull
}

#[test]
fn default_config_validates_and_round_trips() {
    let cfg = ComposeConfig {
        occlusion: Some(OcclusionSpec::default()),
        ..ComposeConfig::default()
    };
    cfg.validate().unwrap();
    let json = serde_json::to_string(&cfg).unwrap();
    let back: ComposeConfig = serde_json::from_str(&json).unwrap();
    assert_eq!(back, cfg);
    let bin: Placement =
        serde_json::from_str(r#"{"mode":"bin","inner_m":[0.3,0.2],"wall_height_m":0.1}"#).unwrap();
    assert_eq!(
        bin,
        Placement::Bin {
            inner_m: [0.3, 0.2],
            wall_height_m: 0.1
        }
    );
}

#[test]
fn validate_names_the_key() {
    let key_of = |cfg: ComposeConfig| match cfg.validate() {
        Err(ComposeError::Config { key, reason }) => format!("{key}: {reason}"),
        other => panic!("expected a config error, got {other:?}"),
    };
    let mut c = ComposeConfig::default();
    c.camera.distance_m = [0.9, 0.5];
    assert_eq!(key_of(c), "compose.camera.distance_m: min 0.9 > max 0.5");
    let c = ComposeConfig {
        instances: [4, 2],
        ..ComposeConfig::default()
    };
    assert!(key_of(c).starts_with("compose.instances:"));
    let mut c = ComposeConfig::default();
    c.lighting.lights = [1, 20];
    assert!(key_of(c).starts_with("compose.lighting.lights:"));
    let mut c = ComposeConfig::default();
    c.background.variants = 0;
    assert!(key_of(c).starts_with("compose.background.variants:"));
    let c = ComposeConfig {
        placement: Placement::Bin {
            inner_m: [0.3, 0.3],
            wall_height_m: -1.0,
        },
        ..ComposeConfig::default()
    };
    assert!(key_of(c).starts_with("compose.placement.wall_height_m:"));
    let c = ComposeConfig {
        occlusion: Some(OcclusionSpec {
            bins: vec![[0.0, 0.1], [0.5, 0.4]],
            ..OcclusionSpec::default()
        }),
        ..ComposeConfig::default()
    };
    assert!(key_of(c).starts_with("compose.occlusion.bins[1]:"));
    let unknown = serde_json::from_str::<ComposeConfig>(r#"{"camera":{"distance":[1,2]}}"#);
    assert!(unknown.unwrap_err().to_string().contains("distance"));
}

#[test]
fn composer_rejects_bad_input() {
    let cfg = ComposeConfig::default();
    assert!(matches!(
        Composer::new(&cfg, &[]),
        Err(ComposeError::NoObjects)
    ));
    let flat = Mesh {
        positions: vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::X + Vec3::Y],
        indices: vec![[0, 1, 2], [1, 3, 2]],
        ..Mesh::default()
    };
    let r = Composer::new(
        &cfg,
        &[ComposeObject {
            mesh: &flat,
            obj_id: 7,
        }],
    );
    assert!(matches!(
        r,
        Err(ComposeError::BadObject {
            index: 0,
            obj_id: Some(7),
            ..
        })
    ));
    let m = object_meshes();
    let c = composer(&cfg, &m);
    let r = c.compose(&small_camera(), 1, Some([0.2, 0.3]), None);
    assert!(matches!(r, Err(ComposeError::NeedRenderer)));
}

#[test]
fn meshes_are_listed_in_the_documented_order() {
    let m = object_meshes();
    let c = composer(&ComposeConfig::default(), &m);
    let all = c.meshes();
    for (i, mesh) in m.iter().enumerate() {
        assert_eq!(&all[i], mesh);
    }
    assert_eq!(all.len(), c.wall_index());
    let s = c.compose(&small_camera(), 3, None, None).unwrap();
    assert!(s.placed.iter().all(|p| p.mesh_index < all.len()));
    let n = s.annotated_count();
    assert!((3..=6).contains(&n));
    assert!(s.placed[..n]
        .iter()
        .all(|p| p.role == Role::Target && p.obj_id.is_some()));
    assert!(s.placed[n..].iter().all(|p| p.obj_id.is_none()));
    assert_eq!(s.placed.last().unwrap().role, Role::Support);
}

#[test]
fn same_seed_same_scene() {
    let m = object_meshes();
    let c = composer(&ComposeConfig::default(), &m);
    let k = small_camera();
    let a = c.compose(&k, 42, None, None).unwrap();
    let b = c.compose(&k, 42, None, None).unwrap();
    assert_eq!(a, b);
    let d = c.compose(&k, 43, None, None).unwrap();
    assert_ne!(a, d);
}

#[test]
fn look_at_centres_the_point_and_keeps_up_up() {
    let poi = DVec3::new(0.1, -0.2, 0.05);
    let eye = DVec3::new(0.6, 0.3, 0.8);
    let p = look_at(eye, poi, 0.0);
    let c = p.apply(poi);
    assert!(c.x.abs() < 1e-12 && c.y.abs() < 1e-12 && c.z > 0.0);
    assert!((c.z - eye.distance(poi)).abs() < 1e-12);
    // A point above the poi appears higher in the image (smaller y).
    assert!(p.apply(poi + DVec3::Z * 0.1).y < 0.0);
    assert!((p.r.determinant() - 1.0).abs() < 1e-12);
    // Straight down does not degenerate.
    let q = look_at(DVec3::new(0.0, 0.0, 1.0), DVec3::ZERO, 0.3);
    assert!(q.is_finite() && q.apply(DVec3::ZERO).z > 0.99);
}

/// A crowded table (8 instances + 5 distractors on 0.4 x 0.3 m): this seed once failed with
/// PlacementFailed for the 8th instance. Instances beyond the range's lower bound that find no
/// place are left out, so the frame composes with a count inside the range.
#[test]
fn crowded_table_leaves_out_instances_beyond_the_minimum() {
    let m = object_meshes();
    let cfg = crowded_table();
    let c = composer(&cfg, &m);
    let s = c
        .compose(&small_camera(), 17249517127749996851, None, None)
        .unwrap();
    let n = s.placed.iter().filter(|p| p.role == Role::Target).count();
    assert!((4..=8).contains(&n), "{n} instances");
    assert!(min_pair_distance(&c, &s) >= -1e-3);
}

/// A seed whose scene parry's `contact` misjudged (two spheres reported penetrating while
/// 9.8 mm apart); it failed CI once, so it stays pinned here.
#[test]
fn free_objects_seed_8900393722020266886_do_not_interpenetrate() {
    let m = object_meshes();
    let cfg = free_floating();
    let c = composer(&cfg, &m);
    let s = c
        .compose(&small_camera(), 8900393722020266886, None, None)
        .unwrap();
    let d = min_pair_distance(&c, &s);
    assert!(d >= CLEARANCE_M - 1e-6, "closest pair {d} m");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    #[test]
    fn tabletop_objects_rest_stably_without_interpenetrating(seed in any::<u64>()) {
        let m = object_meshes();
        let cfg = crowded_table();
        let c = composer(&cfg, &m);
        let s = c.compose(&small_camera(), seed, None, None).unwrap();
        prop_assert!(min_pair_distance(&c, &s) >= -1e-3);
        for (pose, hull, _) in bodies(&c, &s) {
            assert_resting(&pose, hull);
        }
        prop_assert!((1..=3).contains(&s.lights.len()));
    }

    #[test]
    fn bin_objects_stay_inside_the_walls(seed in any::<u64>()) {
        let m = object_meshes();
        let cfg = ComposeConfig {
            instances: [2, 4],
            distractors: [0, 2],
            placement: Placement::Bin { inner_m: [0.5, 0.45], wall_height_m: 0.12 },
            ..ComposeConfig::default()
        };
        let c = composer(&cfg, &m);
        let s = c.compose(&small_camera(), seed, None, None).unwrap();
        prop_assert!(min_pair_distance(&c, &s) >= -1e-3);
        for (pose, hull, _) in bodies(&c, &s) {
            assert_resting(&pose, hull);
            for p in &hull.points {
                let w = pose.apply(*p);
                prop_assert!(w.x.abs() <= 0.25 + 1e-6 && w.y.abs() <= 0.225 + 1e-6);
            }
        }
        prop_assert_eq!(s.placed.iter().filter(|p| p.role == Role::Support).count(), 2);
    }

    #[test]
    fn free_objects_float_without_interpenetrating(seed in any::<u64>()) {
        let m = object_meshes();
        let cfg = free_floating();
        let c = composer(&cfg, &m);
        let s = c.compose(&small_camera(), seed, None, None).unwrap();
        prop_assert!(min_pair_distance(&c, &s) >= -1e-3);
        prop_assert!(s.placed.iter().all(|p| p.role != Role::Support));
    }
}

/// Renders a composed scene the way the job computes `scene_gt_info` (all silhouettes, exact
/// masks, clean depth) and returns each annotated instance's visible fraction.
fn job_visib(r: &mut CpuRenderer, s: &ComposedScene, k: &Intrinsics) -> Vec<f64> {
    let scene = s.render_scene(k);
    let frame = r.render(&scene).unwrap();
    let sils = r.render_silhouettes(&scene, 3).unwrap();
    let opts = VisibilityOptions {
        surface_samples: 0,
        ..VisibilityOptions::default()
    };
    let v = compute_visibility(&scene, &[], &frame, &sils, &frame.depth, &opts).unwrap();
    v[..s.annotated_count()]
        .iter()
        .map(|x| x.gt_info.visib_fract)
        .collect()
}

#[test]
fn occlusion_targeting_reaches_every_bin() {
    let m = object_meshes();
    let cfg = ComposeConfig {
        instances: [2, 4],
        distractors: [0, 2],
        occlusion: Some(OcclusionSpec {
            occluders: [1, 2],
            ..OcclusionSpec::default()
        }),
        ..ComposeConfig::default()
    };
    let c = composer(&cfg, &m);
    let k = small_camera();
    let mut r = CpuRenderer::new();
    r.set_meshes(&c.meshes()).unwrap();
    let mut reached = 0;
    for (i, bin) in [[0.0, 0.1], [0.3, 0.4], [0.6, 0.7], [0.9, 1.0]]
        .into_iter()
        .enumerate()
    {
        // Up to three seeds per bin, as the job retries with derived seeds.
        for attempt in 0..3u64 {
            match c.compose(&k, 100 * i as u64 + attempt, Some(bin), Some(&mut r)) {
                Ok(s) => {
                    let t = s.target.unwrap();
                    assert!(occlusion::in_range(bin, t.visib_fract), "{t:?}");
                    assert!(t.renders >= 1 && t.renders <= 10);
                    let v = job_visib(&mut r, &s, &k);
                    assert_eq!(v[t.gt_id], t.visib_fract, "job recomputation differs");
                    assert!(min_pair_distance(&c, &s) >= -1e-3);
                    reached += 1;
                    break;
                }
                Err(ComposeError::TargetNotReached { renders, .. }) => assert!(renders <= 10),
                Err(e) => panic!("{e}"),
            }
        }
    }
    assert_eq!(reached, 4, "every bin is reached within three seeds");
}

#[test]
fn render_budget_is_respected() {
    let m = vec![shapes::cuboid(Vec3::new(0.1, 0.1, 0.1))];
    let cfg = ComposeConfig {
        instances: [1, 1],
        distractors: [0, 0],
        occlusion: Some(OcclusionSpec {
            max_renders: 1,
            occluders: [1, 1],
            ..OcclusionSpec::default()
        }),
        ..ComposeConfig::default()
    };
    let c = composer(&cfg, &m);
    let k = small_camera();
    let mut r = CpuRenderer::new();
    r.set_meshes(&c.meshes()).unwrap();
    // A lone cube in view is fully visible: half-hiding it needs a second render.
    let e = c
        .compose(&k, 5, Some([0.4, 0.6]), Some(&mut r))
        .unwrap_err();
    match e {
        ComposeError::TargetNotReached { renders, last, .. } => {
            assert_eq!(renders, 1);
            assert!(last.unwrap() > 0.9);
        }
        other => panic!("{other}"),
    }
}
