//! Test-only: the wgpu backend and the CPU rasterizer against the CPU oracle on built-in shapes
//! and (with `BICO_REAL_DATA`) the real LM-O and YCB-V models at their GT poses, read through the
//! dataset crate (`bico_dataset::bop`, `bico_dataset::mesh`: metres). Never used outside
//! `cfg(test)`.

use super::*;
use crate::shapes;
use crate::visibility::{compute_visibility, VisibilityOptions};
use bico_dataset::bop::Dataset;
use bico_dataset::test_skip::{skip, Need};
use bico_dataset::{Intrinsics, Mesh, Pose32};
use glam::{Mat3, Quat, Vec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// Agreement figures of one scene: the frames, then the visibility figures.
#[derive(Debug, Default, Clone, Copy)]
struct Agreement {
    frame: FrameDiff,
    /// Largest |Δ visib_fract| over instances (exact, BOP δ-test).
    visib_max: f64,
    visib_bop_max: f64,
    /// Largest relative difference of px_count_all, less the object's near-tie pixels (see
    /// [`near_tie_pixels`]): a flip there is rounding in the f32 oracle, not a coverage error.
    px_all_rel: f64,
    /// Near-tie canvas pixels summed over the objects, and the largest |Δ px_count_all|, to
    /// show how much of the allowance a scene used.
    px_all_ties: u64,
    px_all_diff_max: u64,
}

/// Pixel-by-pixel comparison of two frames of one scene.
#[derive(Debug, Default, Clone, Copy)]
struct FrameDiff {
    /// Pixels where either frame sees an object.
    foreground: usize,
    /// Of those, the fraction where both give the same id or the pixel is a near tie.
    id_agree: f64,
    /// Pixels where both see the same object at the same surface (near ties that hit
    /// different surfaces left out).
    same: usize,
    /// Pixels where the two differ (id, or depth beyond the tolerance) whose centre lies
    /// within [`NEAR_TIE_PX`] of a projected mesh edge: there the answer is decided by
    /// rounding, and either is right.
    ties: usize,
    /// Of `same`, the fraction with |Δz| within the tolerance given to [`frame_diff`].
    depth_agree: f64,
    /// Largest |Δz| over `same`, metres.
    depth_max: f64,
    /// Mean and largest |Δ| of 8-bit colour over `same` (all channels).
    colour_mean: f64,
    colour_max: u8,
    /// Mean normal angle over `same`, radians.
    normal_mean: f64,
    /// Largest normal angle over `same`, grazing pixels left out (radians), and the number of
    /// grazing pixels where the two differ by more than 0.05 rad.
    normal_max: f64,
    grazing_flips: usize,
}

/// |cos| between the view ray and the normal below which a pixel counts as grazing: there the
/// shaders' "turn the normal towards the camera" test may flip on rounding in either path.
const GRAZING: f32 = 0.01;

/// Compares frames `a` and `b` of a scene seen through `k`, depth agreeing within `depth_tol`
/// metres. `is_tie(i)` says whether pixel `i` is a near tie (see [`FrameDiff::ties`]); it is
/// asked only where the frames differ.
fn frame_diff(
    k: &Intrinsics,
    a: &Frame,
    b: &Frame,
    depth_tol: f64,
    is_tie: &dyn Fn(usize) -> bool,
) -> FrameDiff {
    let mut p = FrameDiff::default();
    let (mut same_id, mut id_ties) = (0usize, 0usize);
    let (mut dz_ok, mut col, mut ang) = (0usize, 0f64, 0f64);
    let (na, nb) = (a.normals.as_ref().unwrap(), b.normals.as_ref().unwrap());
    let (ca, cb) = (a.rgb.as_raw(), b.rgb.as_raw());
    for i in 0..a.instance.len() {
        let (ia, ib) = (a.instance[i], b.instance[i]);
        if ia == 0 && ib == 0 {
            continue;
        }
        p.foreground += 1;
        if ia != ib {
            if is_tie(i) {
                p.ties += 1;
                id_ties += 1;
            }
            continue;
        }
        same_id += 1;
        let dz = (a.depth.data[i] - b.depth.data[i]).abs() as f64;
        if dz > depth_tol && is_tie(i) {
            // The ray grazes an edge where the object folds: one frame saw the front
            // surface, the other the one behind it. Nothing to compare there.
            p.ties += 1;
            continue;
        }
        p.same += 1;
        p.depth_max = p.depth_max.max(dz);
        if dz <= depth_tol {
            dz_ok += 1;
        }
        for c in 0..3 {
            let d = ca[3 * i + c].abs_diff(cb[3 * i + c]);
            p.colour_max = p.colour_max.max(d);
            col += d as f64 / 3.0;
        }
        let t = na[i].dot(nb[i]).clamp(-1.0, 1.0).acos() as f64;
        let (u, v) = ((i % k.width as usize) as f64, (i / k.width as usize) as f64);
        let ray = Vec3::new(((u - k.cx) / k.fx) as f32, ((v - k.cy) / k.fy) as f32, 1.0);
        if na[i].dot(ray.normalize()).abs() < GRAZING {
            p.grazing_flips += (t > 0.05) as usize;
        } else {
            p.normal_max = p.normal_max.max(t);
        }
        ang += t;
    }
    let same = p.same.max(1) as f64;
    p.id_agree = (same_id + id_ties) as f64 / p.foreground.max(1) as f64;
    p.depth_agree = dz_ok as f64 / same;
    p.colour_mean = col / same;
    p.normal_mean = ang / same;
    p
}

/// No pixel is a near tie: for two paths of one renderer, which must agree everywhere.
fn no_ties(_: usize) -> bool {
    false
}

fn compare(
    cpu: &mut dyn Renderer,
    gpu: &mut dyn Renderer,
    scene: &RenderScene,
    meshes: &[Mesh],
) -> Agreement {
    let fc = cpu.render(scene).unwrap();
    let sc = cpu.render_silhouettes(scene, 3).unwrap();
    // The job's call: frame and silhouettes in one submission (folded where inside the image).
    let (fg, sg) = gpu
        .render_with_silhouettes(scene, scene.objects.len(), 3)
        .unwrap();
    let k = scene.camera;
    let ties = std::cell::OnceCell::new();
    let is_tie = |i: usize| {
        ties.get_or_init(|| {
            (0..scene.objects.len())
                .flat_map(|o| near_tie_pixels(&k, scene, meshes, o, NEAR_TIE_PX))
                .map(|(u, v)| v as usize * k.width as usize + u as usize)
                .collect::<std::collections::HashSet<usize>>()
        })
        .contains(&i)
    };
    let mut a = Agreement {
        frame: frame_diff(&k, &fc, &fg, 1e-3, &is_tie),
        ..Default::default()
    };
    let (canvas3, _, _) = canvas(&k, 3).unwrap();
    let opts = VisibilityOptions {
        surface_samples: 0,
        ..Default::default()
    };
    let vc = compute_visibility(scene, meshes, &fc, &sc, &fc.depth, &opts).unwrap();
    let vg = compute_visibility(scene, meshes, &fg, &sg, &fg.depth, &opts).unwrap();
    for (c, g) in vc.iter().zip(&vg) {
        a.visib_max = a
            .visib_max
            .max((c.gt_info.visib_fract - g.gt_info.visib_fract).abs());
        a.visib_bop_max = a
            .visib_bop_max
            .max((c.gt_info_bop.visib_fract - g.gt_info_bop.visib_fract).abs());
        let (pa, pb) = (c.gt_info.px_count_all, g.gt_info.px_count_all);
        let diff = pa.abs_diff(pb);
        a.px_all_diff_max = a.px_all_diff_max.max(diff);
        if diff > 0 {
            let ties = near_tie_pixels(&canvas3, scene, meshes, c.object, NEAR_TIE_PX).len() as u64;
            a.px_all_ties += ties;
            let unexplained = diff.saturating_sub(ties) as f64;
            a.px_all_rel = a.px_all_rel.max(unexplained / pa.max(pb) as f64);
        }
    }
    a
}

/// Distance in pixels from a pixel centre to a projected mesh edge below which the coverage
/// answer is within rounding: the CPU oracle intersects in f32, whose error at these scenes is
/// about 1e-5 px (a metre away, fx up to 600 on the canvas), so 1e-3 px leaves a factor of 100.
const NEAR_TIE_PX: f64 = 1e-3;

/// Pixel centres of a camera `k` (the scene's, or its silhouette canvas) that lie within `eps`
/// pixels of a projected edge of object `object`, with the pose applied in f64. Only these may
/// change side between two correct renderers; every other pixel has one exact answer.
fn near_tie_pixels(
    k: &Intrinsics,
    scene: &RenderScene,
    meshes: &[Mesh],
    object: usize,
    eps: f64,
) -> std::collections::HashSet<(u32, u32)> {
    let o = &scene.objects[object];
    let m = &meshes[o.mesh_index];
    let (r, t) = (o.pose.r, o.pose.t);
    let cam: Vec<[f64; 3]> = m
        .positions
        .iter()
        .map(|p| {
            [0, 1, 2].map(|row| {
                r.col(0)[row] as f64 * p.x as f64
                    + r.col(1)[row] as f64 * p.y as f64
                    + r.col(2)[row] as f64 * p.z as f64
                    + t[row] as f64
            })
        })
        .collect();
    // Only the part of an edge in front of the camera projects; 1 mm is nearer than either
    // renderer draws.
    const Z_MIN: f64 = 1e-3;
    let project = |p: [f64; 3]| [k.fx * p[0] / p[2] + k.cx, k.fy * p[1] / p[2] + k.cy];
    let mut ties = std::collections::HashSet::new();
    for tri in &m.indices {
        for (i, j) in [(0, 1), (1, 2), (2, 0)] {
            let (mut a, mut b) = (cam[tri[i] as usize], cam[tri[j] as usize]);
            if a[2] < Z_MIN && b[2] < Z_MIN {
                continue;
            }
            if a[2] < Z_MIN || b[2] < Z_MIN {
                if a[2] < Z_MIN {
                    std::mem::swap(&mut a, &mut b);
                }
                let s = (a[2] - Z_MIN) / (a[2] - b[2]);
                b = [0, 1, 2].map(|c| a[c] + s * (b[c] - a[c]));
            }
            let (pa, pb) = (project(a), project(b));
            // Pixel centres sit at integer coordinates; one pixel of margin around the edge.
            let lo = |c: usize| (pa[c].min(pb[c]) - 1.0).floor().max(0.0) as u32;
            let hi = |c: usize, n: u32| (pa[c].max(pb[c]) + 1.0).ceil().min(n as f64 - 1.0);
            let (x1, y1) = (hi(0, k.width), hi(1, k.height));
            if x1 < 0.0 || y1 < 0.0 {
                continue;
            }
            let (dx, dy) = (pb[0] - pa[0], pb[1] - pa[1]);
            let len2 = dx * dx + dy * dy;
            for y in lo(1)..=y1 as u32 {
                for x in lo(0)..=x1 as u32 {
                    let (xf, yf) = (x as f64, y as f64);
                    let s = if len2 > 0.0 {
                        (((xf - pa[0]) * dx + (yf - pa[1]) * dy) / len2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    let (ex, ey) = (pa[0] + s * dx - xf, pa[1] + s * dy - yf);
                    if ex * ex + ey * ey < eps * eps {
                        ties.insert((x, y));
                    }
                }
            }
        }
    }
    ties
}

fn assert_agreement(name: &str, a: &Agreement) {
    eprintln!("cross-check {name}: {a:?}");
    assert!(a.frame.foreground > 0, "{name}: nothing rendered");
    assert!(
        a.frame.id_agree >= 0.995,
        "{name}: id agreement {}",
        a.frame.id_agree
    );
    assert!(
        a.frame.depth_agree >= 0.999,
        "{name}: depth agreement {}",
        a.frame.depth_agree
    );
    assert!(
        a.visib_max <= 0.01,
        "{name}: visib_fract differs by {}",
        a.visib_max
    );
    assert!(
        a.visib_bop_max <= 0.01,
        "{name}: bop visib_fract differs by {}",
        a.visib_bop_max
    );
    assert!(
        a.px_all_rel <= 0.01,
        "{name}: px_count_all differs by {} beyond its near-tie pixels",
        a.px_all_rel
    );
    assert!(
        a.frame.colour_mean <= 4.0,
        "{name}: mean colour difference {}",
        a.frame.colour_mean
    );
    assert!(
        a.frame.normal_mean <= 0.02,
        "{name}: mean normal angle {}",
        a.frame.normal_mean
    );
}

/// The bench's models decimated to ~2000 triangles (the 20k-triangle bench scene) and its
/// first `n` scenes, as `bico bench render` draws them.
#[cfg(feature = "decimate")]
fn decimated_bench_scenes(n: usize) -> (Vec<Mesh>, Vec<RenderScene>) {
    let (full, _) = crate::job::bench::bench_models(None).unwrap();
    let small: Vec<Mesh> = full
        .iter()
        .map(|m| crate::job::bench::decimate(m, 2000))
        .collect();
    let cam = crate::job::bench::bench_camera();
    let scenes = (0..n)
        .map(|f| crate::job::bench::bench_scene(&small, cam, f))
        .collect();
    (small, scenes)
}

/// The wgpu renderer, or `None` (with a note on stderr) when no adapter exists; `what` names
/// the check in the note of the adapter it runs on.
pub(crate) fn gpu_or_skip_for(what: &str) -> Option<WgpuRenderer> {
    match WgpuRenderer::new() {
        Ok(r) => {
            eprintln!("{what} on {}", r.backend_name());
            Some(r)
        }
        Err(e) => {
            skip(
                Need::Wgpu,
                &format!("the wgpu side ({e}): install mesa-vulkan-drivers; CPU only"),
            );
            None
        }
    }
}

fn gpu_or_skip() -> Option<WgpuRenderer> {
    gpu_or_skip_for("cross-check")
}

fn checker(n: u32) -> image::RgbImage {
    image::RgbImage::from_fn(n, n, |x, y| {
        if (x / 4 + y / 4) % 2 == 0 {
            image::Rgb([230, 40, 30])
        } else {
            image::Rgb([20, 90, 220])
        }
    })
}

fn shape_meshes() -> Vec<Mesh> {
    let mut textured = shapes::cuboid(Vec3::new(0.08, 0.06, 0.1));
    textured.texture = Some(checker(32));
    vec![
        shapes::coloured(shapes::cuboid(Vec3::splat(0.1)), [200, 180, 40]),
        shapes::coloured(shapes::icosphere(0.05, 3), [60, 200, 90]),
        shapes::coloured(shapes::cylinder(0.03, 0.12, 32), [150, 60, 200]),
        textured,
        shapes::icosphere(0.035, 2), // plain grey
    ]
}

/// A random scene: `n` objects at 0.5–1.5 m, crowded towards the image centre so they overlap.
fn random_scene(k: Intrinsics, mesh_count: usize, n: usize, seed: u64) -> RenderScene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut scene = RenderScene::new(k);
    scene.lights = vec![
        Light::Point {
            position: Vec3::new(0.3, -0.4, 0.0),
            colour: [1.0, 0.95, 0.9],
            intensity: 0.7,
        },
        Light::Directional {
            direction: Vec3::new(-0.2, 0.5, 1.0),
            colour: [0.6, 0.7, 1.0],
            intensity: 0.5,
        },
    ];
    scene.ambient = [0.2, 0.2, 0.2];
    scene.specular = 0.3;
    scene.shininess = 24.0;
    scene.background = [12, 34, 56];
    for i in 0..n {
        let z: f32 = rng.random_range(0.5..1.5);
        // A point projecting near the middle of the image, with some spread.
        let u = k.cx as f32 + rng.random_range(-0.3..0.3) * k.width as f32;
        let v = k.cy as f32 + rng.random_range(-0.3..0.3) * k.height as f32;
        let t = Vec3::new(
            (u - k.cx as f32) * z / k.fx as f32,
            (v - k.cy as f32) * z / k.fy as f32,
            z,
        );
        let axis = Vec3::new(rng.random(), rng.random(), rng.random()) - 0.5;
        let q = Quat::from_axis_angle(
            axis.normalize_or(Vec3::X),
            rng.random_range(0.0..std::f32::consts::TAU),
        );
        scene.objects.push(RenderObject {
            mesh_index: i % mesh_count,
            pose: Pose32::new(Mat3::from_quat(q), t),
            instance_id: i as u32 + 1,
        });
    }
    scene
}

#[test]
fn wgpu_matches_cpu_on_built_in_shapes() {
    let meshes = shape_meshes();
    // Off-centre principal point, fx ≠ fy, an odd size.
    let k = Intrinsics::new(410.0, 445.0, 171.3, 107.8, 320, 224).unwrap();
    let mut cpu = CpuRenderer::new();
    cpu.set_meshes(&meshes).unwrap();
    // Even without a GPU, the CPU side must produce a sensible frame.
    let scene = random_scene(k, meshes.len(), 8, 1);
    let f = cpu.render(&scene).unwrap();
    let seen: std::collections::BTreeSet<u32> =
        f.instance.iter().copied().filter(|&i| i != 0).collect();
    assert!(seen.len() >= 5, "only {seen:?} visible");
    let Some(mut gpu) = gpu_or_skip() else { return };
    gpu.set_meshes(&meshes).unwrap();
    for (name, scene) in shape_scenes(k, meshes.len()) {
        let a = compare(&mut cpu, &mut gpu, &scene, &meshes);
        assert_agreement(&name, &a);
    }
}

/// The cross-checks' scenes of the built-in shapes seen through `k`: three crowded random
/// ones, and one with a truncated object (the silhouettes must agree off the image too).
fn shape_scenes(k: Intrinsics, mesh_count: usize) -> Vec<(String, RenderScene)> {
    let mut out: Vec<(String, RenderScene)> = (1..=3u64)
        .map(|seed| {
            let scene = random_scene(k, mesh_count, 8, seed);
            (format!("shapes seed {seed}"), scene)
        })
        .collect();
    let mut scene = random_scene(k, mesh_count, 3, 9);
    scene.objects[0].pose.t = Vec3::new(-0.2, 0.05, 0.6);
    out.push(("truncated".into(), scene));
    out
}

/// Largest differences between two silhouette lists of one scene.
#[derive(Debug, Default)]
struct SilhouetteDiff {
    /// Largest |Δ px_count_all| relative to the larger count.
    count_rel: f64,
    /// Largest difference of a bbox coordinate, pixels.
    bbox: i64,
    /// Pixels inside one in-image mask but not the other, over all objects.
    mask_px: u64,
    /// Largest |Δz| where both masks are set, metres.
    depth: f64,
}

fn silhouette_diff(a: &[Silhouette], b: &[Silhouette]) -> SilhouetteDiff {
    assert_eq!(a.len(), b.len());
    let mut d = SilhouetteDiff::default();
    for (x, y) in a.iter().zip(b) {
        assert_eq!((x.object, x.instance_id), (y.object, y.instance_id));
        let (p, q) = (x.px_count_all as f64, y.px_count_all as f64);
        if p.max(q) > 0.0 {
            d.count_rel = d.count_rel.max((p - q).abs() / p.max(q));
        }
        match (x.bbox, y.bbox) {
            (Some(u), Some(v)) => {
                for c in 0..4 {
                    d.bbox = d.bbox.max((u[c] - v[c]).abs());
                }
            }
            (None, None) => {}
            _ => d.bbox = i64::MAX,
        }
        let (dx, dy) = (x.image_depth(), y.image_depth());
        for (&za, &zb) in dx.data.iter().zip(&dy.data) {
            match (za > 0.0, zb > 0.0) {
                (true, true) => d.depth = d.depth.max((za - zb).abs() as f64),
                (false, false) => {}
                _ => d.mask_px += 1,
            }
        }
    }
    d
}

/// The wgpu backend's one-call path (main pass + folded silhouettes + atlas for the rest) gives
/// the frame of `render` bit for bit and the silhouettes of `render_silhouettes` (the atlas
/// alone), truncated and unannotated objects included.
#[test]
fn wgpu_folded_silhouettes_match_the_atlas() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    eprintln!("folds silhouettes: {}", gpu.folds_silhouettes());
    let meshes = shape_meshes();
    gpu.set_meshes(&meshes).unwrap();
    let k = Intrinsics::new(410.0, 445.0, 171.3, 107.8, 320, 224).unwrap();
    let mut folded_any = false;
    for seed in 1..=4u64 {
        let mut scene = random_scene(k, meshes.len(), 9, seed);
        // One object leaves the image (atlas path), one is a distractor (no silhouette).
        scene.objects[0].pose.t = Vec3::new(-0.25, 0.05, 0.6);
        let annotated = 8;
        let frame = gpu.render(&scene).unwrap();
        let mut annot = scene.clone();
        annot.objects.truncate(annotated);
        let atlas = gpu.render_silhouettes(&annot, 3).unwrap();
        let (f2, folded) = gpu.render_with_silhouettes(&scene, annotated, 3).unwrap();
        assert!(frame == f2, "seed {seed}: the frame differs from render()");
        assert_eq!(folded.len(), annotated);
        // Object 0 is cut by the image border: its canvas box reaches outside the image.
        let b0 = atlas[0].bbox.expect("object 0 is in front of the camera");
        assert!(b0[0] < 0, "seed {seed}: object 0 is not truncated: {b0:?}");
        let inside = (0..annotated)
            .filter(|&i| {
                let o = &scene.objects[i];
                let prep = &gpu_prep(&meshes[o.mesh_index]);
                region_inside_image(&k, prep, &o.pose, gpu::NEAR).is_some()
            })
            .count();
        folded_any |= inside > 0;
        let d = silhouette_diff(&atlas, &folded);
        eprintln!("seed {seed}: {inside} of {annotated} inside the image; {d:?}");
        assert!(d.count_rel <= 0.002, "seed {seed}: {d:?}");
        assert!(d.bbox <= 1, "seed {seed}: {d:?}");
        let total: u64 = atlas.iter().map(|s| s.px_count_in_image()).sum();
        assert!(
            d.mask_px as f64 <= 0.002 * total as f64,
            "seed {seed}: {d:?}"
        );
        assert!(d.depth <= 1e-4, "seed {seed}: {d:?}");
    }
    assert!(
        folded_any,
        "no object was inside the image: the fold path went untested"
    );
}

fn gpu_prep(m: &Mesh) -> PreparedMesh {
    prepare_mesh(0, m).unwrap()
}

// ---------------------------------------------------------------------------------------------
// Real frames: the models and GT poses of a BOP dataset, read (in metres) by the dataset crate.

/// BOP model files are in millimetres: the metres per file unit [`Mesh::load_ply`] scales by.
const BOP_MODEL_SCALE: f32 = 1e-3;

/// The BOP dataset `name` (`lmo`, `ycbv`) of the shared data folder.
fn real_dataset(root: &Path, name: &str) -> Dataset {
    Dataset::open(&root.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Frame `im_id` of test scene `scene_id` at its GT poses, seen through `k`: the scene (one
/// object per GT instance, instance ids in GT order) and its meshes (one per object id).
fn real_scene(ds: &Dataset, scene_id: u32, im_id: u32, k: Intrinsics) -> (RenderScene, Vec<Mesh>) {
    let gt = ds
        .split("test")
        .and_then(|s| s.scene(scene_id))
        .unwrap_or_else(|| panic!("no test scene {scene_id}"))
        .gt(im_id)
        .unwrap();
    let mut ids: Vec<u32> = gt.iter().map(|g| g.obj_id).collect();
    ids.sort_unstable();
    ids.dedup();
    let meshes: Vec<Mesh> = ids
        .iter()
        .map(|&id| Mesh::load_ply(&ds.model_path(id), BOP_MODEL_SCALE).unwrap())
        .collect();
    let mut scene = RenderScene::new(k);
    for (i, g) in gt.iter().enumerate() {
        scene.objects.push(RenderObject {
            mesh_index: ids.iter().position(|&x| x == g.obj_id).unwrap(),
            pose: g.pose.to_f32(),
            instance_id: i as u32 + 1,
        });
    }
    (scene, meshes)
}

/// The LM-O camera (cam_K) of the frames these tests use, 640×480.
fn lmo_camera() -> Intrinsics {
    Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899, 640, 480).unwrap()
}

/// The YCB-V camera (cam_K) of the frames these tests use, 640×480.
fn ycbv_camera() -> Intrinsics {
    Intrinsics::new(1066.778, 1067.487, 312.9869, 241.3109, 640, 480).unwrap()
}

/// Real LM-O frame 2/3 and YCB-V frame 50/10 at their GT poses: (name, scene, meshes). `None`
/// (with a skip message) when `BICO_REAL_DATA` is unset.
fn two_real_frames() -> Option<Vec<(&'static str, RenderScene, Vec<Mesh>)>> {
    let root = bico_dataset::real_data_dir()?;
    let frames = [
        ("lmo 3", "lmo", 2, 3, lmo_camera()),
        ("ycbv 50/10", "ycbv", 50, 10, ycbv_camera()),
    ]
    .into_iter()
    .map(|(name, ds, scene_id, im_id, k)| {
        let ds = real_dataset(&root, ds);
        let (scene, meshes) = real_scene(&ds, scene_id, im_id, k);
        (name, scene, meshes)
    })
    .collect();
    Some(frames)
}

#[test]
fn wgpu_matches_cpu_on_real_models() {
    let Some(root) = bico_dataset::real_data_dir() else {
        return;
    };
    let (lmo, ycbv) = (real_dataset(&root, "lmo"), real_dataset(&root, "ycbv"));
    let (lm_k, yc_k) = (lmo_camera(), ycbv_camera());
    let cases = [
        ("lmo 3", &lmo, 2, 3, lm_k),
        ("lmo 1144", &lmo, 2, 1144, lm_k),
        ("ycbv 2/1", &ycbv, 2, 1, yc_k),
        ("ycbv 50/10", &ycbv, 50, 10, yc_k),
    ];
    let mut cpu = CpuRenderer::new();
    let mut gpu = gpu_or_skip();
    for (name, ds, scene_id, im_id, k) in cases {
        let (scene, meshes) = real_scene(ds, scene_id, im_id, k);
        cpu.set_meshes(&meshes).unwrap();
        let f = cpu.render(&scene).unwrap();
        assert!(f.instance.iter().any(|&i| i != 0), "{name}: nothing seen");
        if let Some(g) = gpu.as_mut() {
            g.set_meshes(&meshes).unwrap();
            let a = compare(&mut cpu, g, &scene, &meshes);
            assert_agreement(name, &a);
        }
    }
}

/// Renders `scene` through both main passes (the job's call, silhouettes folded where they
/// can be) and checks that they agree: the visibility buffer must be a faster way to the same
/// frame, and must leave the silhouettes alone.
fn assert_paths_agree(gpu: &mut WgpuRenderer, name: &str, scene: &RenderScene) {
    let n = scene.objects.len();
    assert!(!gpu.set_visibility_buffer(false));
    let (ff, sf) = gpu.render_with_silhouettes(scene, n, 3).unwrap();
    assert!(gpu.set_visibility_buffer(true));
    let (fv, sv) = gpu.render_with_silhouettes(scene, n, 3).unwrap();
    assert!(fv == gpu.render(scene).unwrap(), "{name}: render() differs");
    let p = frame_diff(&scene.camera, &ff, &fv, 1e-4, &no_ties);
    eprintln!("forward vs visibility buffer, {name}: {p:?}");
    assert!(p.foreground > 0, "{name}: nothing rendered");
    // Same rasterisation (one `clip_of`), same depth test, same draw order: the ids of both
    // paths come from the same fragments.
    assert!(p.id_agree >= 0.999, "{name}: {p:?}");
    // Planar z from the rasteriser's perspective-correct interpolation vs the ray-triangle hit
    // in f32: both are the same point up to rounding (~1e-6 m at 1 m).
    assert!(p.depth_agree >= 0.999, "{name}: {p:?}");
    // Both evaluate the same shading formula at the same surface point with the same
    // barycentrics up to f32 rounding (relative ~1e-5 for mm triangles at 1 m), so a channel
    // moves only where the linear value sits next to an 8-bit rounding boundary (then by one
    // level), or on a texture edge, where a uv shift of ~1e-5 of a texel changes a bilinear
    // tap little. A mean of 0.05 levels allows one level on one channel in 20; a real formula
    // difference (a missing light, sRGB, wrong uv) moves the mean by whole levels.
    assert!(p.colour_mean <= 0.05, "{name}: {p:?}");
    // Normals: the same interpolation up to rounding; 16-bit octahedral packing quantises to
    // ~5e-5 rad, so a mean of 1e-3 rad and a largest 0.05 rad (clamped barycentrics on a
    // triangle whose vertex normals diverge, at most) are generous and still catch a wrong
    // vertex or a wrong transform, which moves normals by tenths of a radian. At grazing
    // pixels the turn towards the camera may flip the normal (π) in one path only: allowed
    // on at most 1e-4 of the pixels.
    assert!(p.normal_mean <= 1e-3, "{name}: {p:?}");
    assert!(p.normal_max <= 0.05, "{name}: {p:?}");
    assert!(
        p.grazing_flips as f64 <= 1e-4 * p.foreground as f64,
        "{name}: {p:?}"
    );
    // The silhouettes do not depend on the main pass's shading.
    let d = silhouette_diff(&sf, &sv);
    eprintln!("  silhouettes: {d:?}");
    assert!(
        d.count_rel == 0.0 && d.bbox == 0 && d.mask_px == 0,
        "{name}: {d:?}"
    );
    assert!(d.depth <= 1e-6, "{name}: {d:?}");
}

/// The visibility-buffer main pass gives the forward pass's frame (same ids, depth within
/// 0.1 mm, colour and normals to rounding) and the same silhouettes, on the built-in shapes
/// (textured, truncated) and, with `BICO_REAL_DATA`, on real LM-O and YCB-V frames.
#[test]
fn wgpu_visibility_buffer_matches_forward() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    if !gpu.set_visibility_buffer(true) {
        skip(
            Need::Platform,
            "the adapter has no visibility-buffer path (no PRIMITIVE_INDEX)",
        );
        return;
    }
    let meshes = shape_meshes();
    gpu.set_meshes(&meshes).unwrap();
    let k = Intrinsics::new(410.0, 445.0, 171.3, 107.8, 320, 224).unwrap();
    for seed in 1..=3u64 {
        let scene = random_scene(k, meshes.len(), 9, seed);
        assert_paths_agree(&mut gpu, &format!("shapes seed {seed}"), &scene);
    }
    let mut scene = random_scene(k, meshes.len(), 4, 9);
    scene.objects[0].pose.t = Vec3::new(-0.2, 0.05, 0.6);
    assert_paths_agree(&mut gpu, "truncated", &scene);
    // More objects than stencil keys (255): keys repeat, the resolve's exact key test decides.
    let scene = random_scene(k, meshes.len(), 300, 5);
    assert_paths_agree(&mut gpu, "300 objects", &scene);
    let Some(frames) = two_real_frames() else {
        return;
    };
    for (name, scene, meshes) in frames {
        gpu.set_meshes(&meshes).unwrap();
        assert_paths_agree(&mut gpu, name, &scene);
    }
}

/// Culling a closed mesh's inward faces changes no pixel: on both main-pass paths, frames and
/// silhouettes with culling on equal those with it off (ids on every pixel; depth, colour and
/// normals up to the one tie culling can move: an edge pixel a back face won only by being
/// drawn first at equal depth). Built-in shapes (a truncated object among them, which is not
/// culled), the real LM-O and YCB-V models on real frames, and the bench's decimated models.
#[test]
fn wgpu_culling_changes_no_pixel() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    let check = |gpu: &mut WgpuRenderer, name: &str, scene: &RenderScene| {
        let culled = scene.objects.iter().filter(|o| gpu.culls(o)).count();
        let n = scene.objects.len();
        for vis in [false, true] {
            if gpu.set_visibility_buffer(vis) != vis {
                continue;
            }
            gpu.set_culling(false);
            let off = gpu.render_with_silhouettes(scene, n, 3).unwrap();
            gpu.set_culling(true);
            let on = gpu.render_with_silhouettes(scene, n, 3).unwrap();
            let name = format!("{name} (vis {vis}, {culled} of {n} culled)");
            assert_culling_changed_nothing(&name, scene, &off, &on);
        }
        culled
    };
    let meshes = shape_meshes();
    gpu.set_meshes(&meshes).unwrap();
    let k = Intrinsics::new(410.0, 445.0, 171.3, 107.8, 320, 224).unwrap();
    let mut culled = 0;
    for seed in 1..=3u64 {
        let scene = random_scene(k, meshes.len(), 9, seed);
        culled += check(&mut gpu, &format!("shapes seed {seed}"), &scene);
    }
    // Every built-in shape is closed; only objects cut by the near plane are drawn whole.
    assert!(culled > 0, "no built-in shape was culled");
    let mut scene = random_scene(k, meshes.len(), 4, 9);
    scene.objects[0].pose.t = Vec3::new(0.0, 0.0, 0.03);
    assert!(
        !gpu.culls(&scene.objects[0]),
        "an object through the near plane was culled"
    );
    check(&mut gpu, "through the near plane", &scene);
    let Some(frames) = two_real_frames() else {
        return;
    };
    for (name, scene, meshes) in frames {
        gpu.set_meshes(&meshes).unwrap();
        check(&mut gpu, name, &scene);
    }
    #[cfg(feature = "decimate")]
    {
        let (small, scenes) = decimated_bench_scenes(3);
        gpu.set_meshes(&small).unwrap();
        for (f, scene) in scenes.iter().enumerate() {
            let c = check(&mut gpu, &format!("bench decimated {f}"), scene);
            assert!(c > 0, "no decimated bench model was culled");
        }
    }
}

/// Culling inward faces (`on`) against drawing every triangle (`off`), frames and silhouettes
/// of one scene: the same ids and silhouette pixels; depth, colour and normals to rounding.
fn assert_culling_changed_nothing(
    name: &str,
    scene: &RenderScene,
    (fa, sa): &(Frame, Vec<Silhouette>),
    (fb, sb): &(Frame, Vec<Silhouette>),
) {
    let p = frame_diff(&scene.camera, fa, fb, 1e-5, &no_ties);
    eprintln!("culling off vs on, {name}: {p:?}");
    assert!(p.foreground > 0, "{name}: nothing rendered");
    assert!(fa.instance == fb.instance, "{name}: ids differ: {p:?}");
    assert!(p.depth_agree >= 0.9999, "{name}: {p:?}");
    assert!(p.colour_mean <= 0.01, "{name}: {p:?}");
    assert!(p.normal_mean <= 1e-3, "{name}: {p:?}");
    // The same pixels, and depths within the written depth's 0.1 mm step: at a grazing edge
    // pixel the dropped back face's interpolated z can undercut the front face's by rounding
    // (tens of µm where z changes fast across the pixel).
    let d = silhouette_diff(sa, sb);
    eprintln!("  silhouettes: {d:?}");
    assert!(
        d.count_rel == 0.0 && d.bbox == 0 && d.mask_px == 0 && d.depth <= 1e-4,
        "{name}: silhouettes {d:?}"
    );
}

/// Only the box around the objects is read back; every other pixel, and an empty scene's
/// every pixel, must still be exact background: the scene's colour, depth 0, id 0, no normal.
#[test]
fn wgpu_background_outside_the_objects_is_exact() {
    let Some(mut gpu) = gpu_or_skip() else { return };
    let meshes = shape_meshes();
    gpu.set_meshes(&meshes).unwrap();
    let k = Intrinsics::new(410.0, 445.0, 171.3, 107.8, 320, 224).unwrap();
    let mut small = random_scene(k, meshes.len(), 2, 4);
    for (o, x) in small.objects.iter_mut().zip([-0.25f32, 0.1]) {
        o.pose.t = Vec3::new(x, 0.1, 1.4);
    }
    let mut empty = small.clone();
    empty.objects.clear();
    for (name, scene) in [("two small objects", &small), ("no objects", &empty)] {
        for vis in [false, true] {
            if gpu.set_visibility_buffer(vis) != vis {
                continue;
            }
            let (f, _) = gpu
                .render_with_silhouettes(scene, scene.objects.len(), 3)
                .unwrap();
            assert!(f == gpu.render(scene).unwrap(), "{name}: render() differs");
            let normals = f.normals.as_ref().unwrap();
            let mut background = 0;
            for (i, (&id, n)) in f.instance.iter().zip(normals).enumerate() {
                if id != 0 {
                    continue;
                }
                background += 1;
                assert_eq!(f.depth.data[i], 0.0, "{name}: pixel {i}");
                assert_eq!(*n, Vec3::ZERO, "{name}: pixel {i}");
                assert_eq!(
                    &f.rgb.as_raw()[3 * i..3 * i + 3],
                    &scene.background,
                    "{name}: pixel {i}"
                );
            }
            // The objects are small: most of the image lies outside their box.
            assert!(background as f64 > 0.8 * f.instance.len() as f64, "{name}");
            if scene.objects.is_empty() {
                assert_eq!(background, f.instance.len(), "{name}");
            } else {
                assert!(background < f.instance.len(), "{name}: nothing rendered");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The CPU rasterizer against the oracle: the same scenes and the same agreement figures as the
// wgpu backend, plus its own invariants (culling, thread count, the combined call).

#[test]
fn raster_matches_cpu_on_built_in_shapes() {
    let meshes = shape_meshes();
    let k = Intrinsics::new(410.0, 445.0, 171.3, 107.8, 320, 224).unwrap();
    let mut cpu = CpuRenderer::new();
    cpu.set_meshes(&meshes).unwrap();
    let mut raster = RasterRenderer::new();
    raster.set_meshes(&meshes).unwrap();
    let mut scenes = shape_scenes(k, meshes.len());
    // An object cut by the near plane (its inside shows): both must see the same cut.
    let mut scene = random_scene(k, meshes.len(), 3, 5);
    scene.objects[0].pose.t = Vec3::new(0.0, 0.0, 0.035);
    scenes.push(("through the near plane".into(), scene));
    for (name, scene) in scenes {
        let a = compare(&mut cpu, &mut raster, &scene, &meshes);
        assert_agreement(&format!("raster {name}"), &a);
    }
}

#[test]
fn raster_matches_cpu_on_real_models() {
    let Some(frames) = two_real_frames() else {
        return;
    };
    let mut cpu = CpuRenderer::new();
    let mut raster = RasterRenderer::new();
    for (name, scene, meshes) in frames {
        cpu.set_meshes(&meshes).unwrap();
        raster.set_meshes(&meshes).unwrap();
        let a = compare(&mut cpu, &mut raster, &scene, &meshes);
        assert_agreement(&format!("raster {name}"), &a);
    }
}

/// Culling inward faces changes no id and no silhouette pixel of the rasterizer either, and
/// its output does not depend on the number of threads; `render_with_silhouettes` equals the
/// two separate calls.
#[test]
fn raster_culling_threads_and_combined_call_change_nothing() {
    let check = |r: &mut RasterRenderer, name: &str, scene: &RenderScene| {
        let n = scene.objects.len();
        r.set_culling(false);
        let off = r.render_with_silhouettes(scene, n, 3).unwrap();
        r.set_culling(true);
        let on = r.render_with_silhouettes(scene, n, 3).unwrap();
        assert_culling_changed_nothing(&format!("raster {name}"), scene, &off, &on);
        let (fb, sb) = on;
        // One thread and three threads: the same bytes.
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let (fc, sc) = pool.install(|| r.render_with_silhouettes(scene, n, 3).unwrap());
            assert!(fc == fb && sc == sb, "{name}: {threads} threads differ");
        }
        let f = r.render(scene).unwrap();
        let s = r.render_silhouettes(scene, 3).unwrap();
        assert!(f == fb && s == sb, "{name}: the combined call differs");
    };
    let meshes = shape_meshes();
    let mut r = RasterRenderer::new();
    r.set_meshes(&meshes).unwrap();
    let k = Intrinsics::new(410.0, 445.0, 171.3, 107.8, 320, 224).unwrap();
    for seed in 1..=3u64 {
        check(
            &mut r,
            &format!("shapes seed {seed}"),
            &random_scene(k, meshes.len(), 9, seed),
        );
    }
    let mut scene = random_scene(k, meshes.len(), 4, 9);
    scene.objects[0].pose.t = Vec3::new(0.0, 0.0, 0.03);
    check(&mut r, "through the near plane", &scene);
    #[cfg(feature = "decimate")]
    {
        let (small, scenes) = decimated_bench_scenes(2);
        r.set_meshes(&small).unwrap();
        for (f, scene) in scenes.iter().enumerate() {
            check(&mut r, &format!("bench decimated {f}"), scene);
        }
    }
    if let Some(frames) = two_real_frames() {
        for (name, scene, meshes) in frames {
            r.set_meshes(&meshes).unwrap();
            check(&mut r, name, &scene);
        }
    }
}

/// Every pixel no object covers is exact background, and an empty scene is all background.
#[test]
fn raster_background_is_exact() {
    let meshes = shape_meshes();
    let mut r = RasterRenderer::new();
    r.set_meshes(&meshes).unwrap();
    let k = Intrinsics::new(410.0, 445.0, 171.3, 107.8, 320, 224).unwrap();
    let scene = random_scene(k, meshes.len(), 3, 4);
    let mut empty = scene.clone();
    empty.objects.clear();
    for (name, scene) in [("three objects", &scene), ("no objects", &empty)] {
        let f = r.render(scene).unwrap();
        let normals = f.normals.as_ref().unwrap();
        let mut background = 0;
        for (i, (&id, n)) in f.instance.iter().zip(normals).enumerate() {
            if id != 0 {
                assert!(
                    f.depth.data[i] > 0.0,
                    "{name}: pixel {i} has an id and no depth"
                );
                continue;
            }
            background += 1;
            assert_eq!(f.depth.data[i], 0.0, "{name}: pixel {i}");
            assert_eq!(*n, Vec3::ZERO, "{name}: pixel {i}");
            assert_eq!(&f.rgb.as_raw()[3 * i..3 * i + 3], &scene.background);
        }
        if scene.objects.is_empty() {
            assert_eq!(background, f.instance.len(), "{name}");
        } else {
            assert!(background < f.instance.len(), "{name}: nothing rendered");
        }
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(16))]
    /// On random crowded scenes of the built-in shapes (any seed, any intrinsics, and half of
    /// them with the first object cut by the near plane), the rasterizer keeps the oracle's
    /// agreement figures.
    #[test]
    fn raster_agrees_with_cpu_on_random_scenes(
        seed in 0u64..1_000_000, n in 1usize..10,
        fx in 90.0f64..200.0, fy in 90.0f64..200.0, cx in 30.0f64..66.0, cy in 20.0f64..52.0,
        near in proptest::bool::ANY,
    ) {
        let meshes = shape_meshes();
        let k = Intrinsics::new(fx, fy, cx, cy, 96, 72).unwrap();
        let mut scene = random_scene(k, meshes.len(), n, seed);
        if near {
            // The 10 cm cube through the near plane (z from -2 to 8 cm).
            scene.objects[0].pose.t = Vec3::new(0.01, -0.01, 0.03);
        }
        let mut cpu = CpuRenderer::new();
        cpu.set_meshes(&meshes).unwrap();
        let mut raster = RasterRenderer::new();
        raster.set_meshes(&meshes).unwrap();
        let a = compare(&mut cpu, &mut raster, &scene, &meshes);
        assert_agreement(&format!("raster random seed {seed} n {n} near {near}"), &a);
    }
}
