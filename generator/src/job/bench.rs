//! `bico bench render`: throughput of the generator's frame path on a fixed 10-object scene of
//! real models (LM-O and YCB-V, ~200k triangles) at 640×480: render-only frames/s (colour,
//! depth, ids, normals and the 3×-canvas silhouettes of all objects: one
//! `render_with_silhouettes` call, as the job's render thread makes) and written-to-disk
//! frames/s (the job's full path: visibility, masks, PNG encoding, atomic writes), per
//! backend. The same ten models decimated to ~2k triangles each (meshoptimizer's edge
//! collapse, [`decimate`]; ~20k triangles in all, the size of the pyrender anchor scene) are timed the
//! same way, and a serial per-phase profile of each backend and scene is kept.
//!
//! Objects are placed by hand on a grid (a benchmark needs a fixed workload, not a composer).
//! This module prints nothing; it returns figures. It never asserts a speed.
//!
//! The timed half ([`decimate`], [`bench_render`]) needs the `decimate` feature (meshoptimizer,
//! a C++ build); without it only the fixed scene's models, layout and camera are here, which
//! the renderer's cross-checks reuse.
#![cfg_attr(not(feature = "decimate"), allow(unused_imports, dead_code))]

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use bico_dataset::bop::{DatasetWriter, GtInstance};
use bico_dataset::{Intrinsics, Mesh, Pose};
use glam::{DMat3, DVec3};

use super::frame::{self, FrameCtx, Rendered};
use super::manifest::Manifest;
use super::{pipeline, Book, JobError};
use crate::recipe::{ImageSpec, VisibilityRule};
#[cfg(feature = "decimate")]
use crate::render::Backend;
use crate::render::{self, Light, RenderObject, RenderScene};

/// Figures of one backend on one scene.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchRow {
    /// `Renderer::backend_name`.
    pub backend: String,
    /// Frames timed in each mode.
    pub frames: usize,
    /// Render-only frames per second (`render_with_silhouettes`: frame + silhouettes).
    pub render_fps: f64,
    /// Frames per second with everything written to disk.
    pub disk_fps: f64,
    /// Serial profile, milliseconds per frame: `(phase, ms)`. Lines starting with two spaces
    /// are parts of the line above them.
    pub profile: Vec<(String, f64)>,
}

/// One benchmark scene and its rows.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchScene {
    /// Where the models came from (and how they were reduced).
    pub models: String,
    /// Objects in the scene.
    pub objects: usize,
    /// Triangles in the scene.
    pub triangles: usize,
    /// One row per backend that could be created.
    pub rows: Vec<BenchRow>,
}

/// The benchmark's workloads and results.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchReport {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// The full real scene, then the ~20k-triangle decimated one.
    pub scenes: Vec<BenchScene>,
    /// Backends that could not be created, with the reason.
    pub skipped: Vec<String>,
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for sc in &self.scenes {
            writeln!(
                f,
                "scene: {} objects, {} triangles, {}x{} ({})",
                sc.objects, sc.triangles, self.width, self.height, sc.models
            )?;
            for r in &sc.rows {
                writeln!(
                    f,
                    "  {:<48} render-only {:>7.1} frames/s   to disk {:>7.1} frames/s   ({} frames)",
                    r.backend, r.render_fps, r.disk_fps, r.frames
                )?;
            }
            for r in &sc.rows {
                writeln!(f, "  profile of {} (serial, ms per frame):", r.backend)?;
                for (name, ms) in &r.profile {
                    writeln!(f, "    {name:<72} {ms:>8.2}")?;
                }
            }
        }
        for s in &self.skipped {
            writeln!(f, "skipped: {s}")?;
        }
        Ok(())
    }
}

/// Triangles per mesh of the decimated scene (ten meshes: ~20k in all).
pub const SMALL_SCENE_TRIANGLES_PER_MESH: usize = 2000;

/// Decimation for the benchmark's ~20k-triangle scene: vertices are welded by exact position
/// (seams that split a vertex for its uv or normal would otherwise pin the simplifier), then
/// meshoptimizer's edge-collapse simplifier (`meshopt::simplify`, quadric error, no error
/// limit) reduces the mesh towards `target` triangles. It keeps the topology: a closed,
/// consistently oriented surface stays closed and oriented, and it rejects collapses that
/// flip triangles, so the renderer's culling of inward faces applies to the result as to the
/// original model. Open borders are kept, so an open mesh may keep more than `target`.
/// Each welded vertex keeps the colour of its first original vertex; normals are recomputed
/// from the faces; textures and uvs are dropped. A mesh with at most `target` triangles is
/// returned as is. Deterministic.
#[cfg(feature = "decimate")]
pub fn decimate(mesh: &Mesh, target: usize) -> Mesh {
    if mesh.indices.len() <= target || mesh.positions.is_empty() {
        return mesh.clone();
    }
    let (remap, first) = crate::render::weld_by_position(&mesh.positions);
    let positions: Vec<[f32; 3]> = first
        .iter()
        .map(|&v| mesh.positions[v].to_array())
        .collect();
    let flat: Vec<u32> = mesh
        .indices
        .iter()
        .map(|t| t.map(|i| remap[i as usize]))
        .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
        .flatten()
        .collect();
    let bytes: &[u8] = bytemuck::cast_slice(&positions);
    let simplified = match meshopt::VertexDataAdapter::new(bytes, 12, 0) {
        Ok(adapter) => meshopt::simplify(
            &flat,
            &adapter,
            3 * target,
            f32::MAX,
            meshopt::SimplifyOptions::None,
            None,
        ),
        Err(_) => flat,
    };
    // Keep only the vertices the simplified triangles use, in first-use order.
    let mut compact = vec![u32::MAX; positions.len()];
    let mut kept: Vec<usize> = Vec::new();
    let indices: Vec<[u32; 3]> = simplified
        .chunks_exact(3)
        .map(|t| {
            [t[0], t[1], t[2]].map(|v| {
                let slot = &mut compact[v as usize];
                if *slot == u32::MAX {
                    *slot = kept.len() as u32;
                    kept.push(v as usize);
                }
                *slot
            })
        })
        .collect();
    let mut m = Mesh {
        positions: kept
            .iter()
            .map(|&v| glam::Vec3::from(positions[v]))
            .collect(),
        indices,
        normals: None,
        colors: mesh
            .colors
            .as_ref()
            .map(|c| kept.iter().map(|&v| c[first[v]]).collect()),
        uvs: None,
        texture: None,
    };
    m.compute_vertex_normals();
    m
}

/// Ten meshes (metres): from `models_dir` (its `obj_*.ply`, mm), else LM-O and YCB-V models
/// under `$BICO_REAL_DATA`, else built-in objects. Returns the meshes and where they came from.
pub fn bench_models(models_dir: Option<&Path>) -> Result<(Vec<Mesh>, String), JobError> {
    let mut dirs: Vec<PathBuf> = Vec::new();
    if let Some(d) = models_dir {
        dirs.push(d.to_path_buf());
    } else if let Some(root) = std::env::var_os("BICO_REAL_DATA") {
        let root = PathBuf::from(root);
        dirs.push(root.join("lmo/models"));
        dirs.push(root.join("ycbv/models"));
    }
    let mut files = Vec::new();
    for d in &dirs {
        let Ok(rd) = std::fs::read_dir(d) else {
            continue;
        };
        let mut v: Vec<PathBuf> = rd
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.extension().is_some_and(|e| e == "ply")
                    && p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("obj_"))
            })
            .collect();
        v.sort();
        files.extend(v);
    }
    files.truncate(10);
    if !files.is_empty() {
        let mut meshes = Vec::new();
        for f in &files {
            let mut m = Mesh::load(f, 1e-3).map_err(|e| JobError::Frame {
                k: 0,
                problem: e.to_string(),
            })?;
            m.ensure_normals();
            meshes.push(m);
        }
        let from = dirs
            .iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(" + ");
        return Ok((meshes, format!("{} models from {from}", files.len())));
    }
    let names = crate::library::builtin_names();
    let meshes = names
        .iter()
        .take(10)
        .filter_map(|n| crate::library::builtin(n).map(|o| o.mesh))
        .collect();
    Ok((
        meshes,
        "built-in objects (no --models and BICO_REAL_DATA unset or without models)".into(),
    ))
}

/// The benchmark scene of frame `i`: up to ten objects on a 5×2 grid 0.9 m away, each turned
/// by a frame-dependent angle, two lights.
pub fn bench_scene(meshes: &[Mesh], camera: Intrinsics, i: usize) -> RenderScene {
    let mut s = RenderScene::new(camera);
    s.lights.push(Light::Directional {
        direction: glam::Vec3::new(0.3, 0.5, 1.0),
        colour: [1.0; 3],
        intensity: 0.5,
    });
    s.background = [30, 30, 40];
    let n = meshes.len().min(10);
    for j in 0..n {
        let (gx, gy) = ((j % 5) as f64 - 2.0, (j / 5) as f64 - 0.5);
        let a = 0.1 * i as f64 + 0.7 * j as f64;
        let r = DMat3::from_rotation_y(a) * DMat3::from_rotation_x(0.5 + 0.3 * j as f64);
        let pose = Pose::new(r, DVec3::new(gx * 0.15, gy * 0.2, 0.9 + 0.02 * j as f64));
        s.objects.push(RenderObject {
            mesh_index: j,
            pose: pose.to_f32(),
            instance_id: j as u32 + 1,
        });
    }
    s
}

/// The benchmark camera: the LineMOD K at 640×480.
pub fn bench_camera() -> Intrinsics {
    Intrinsics {
        fx: 572.4114,
        fy: 573.57043,
        cx: 325.2611,
        cy: 242.04899,
        width: 640,
        height: 480,
    }
}

/// Runs the benchmark through `camera` ([`bench_camera`] for the published figures):
/// `frames` frames per mode, backend and scene (the real models, then the same decimated with
/// [`decimate`] to [`SMALL_SCENE_TRIANGLES_PER_MESH`] each), writing under `out` (one folder per
/// backend and scene), with `jobs` threads for the to-disk mode, plus a serial profile of
/// `frames.min(10)` frames.
#[cfg(feature = "decimate")]
pub fn bench_render(
    models_dir: Option<&Path>,
    camera: Intrinsics,
    frames: usize,
    jobs: usize,
    out: &Path,
    backends: &[Backend],
) -> Result<BenchReport, JobError> {
    let (meshes, models) = bench_models(models_dir)?;
    let small: Vec<Mesh> = meshes
        .iter()
        .map(|m| decimate(m, SMALL_SCENE_TRIANGLES_PER_MESH))
        .collect();
    let tris = |ms: &[Mesh]| ms.iter().map(|m| m.indices.len()).sum::<usize>();
    let small_from = format!(
        "{models}, each decimated by edge collapse to ~{SMALL_SCENE_TRIANGLES_PER_MESH} triangles"
    );
    let mut scenes = vec![
        BenchScene {
            models,
            objects: meshes.len().min(10),
            triangles: tris(&meshes),
            rows: Vec::new(),
        },
        BenchScene {
            models: small_from,
            objects: small.len().min(10),
            triangles: tris(&small),
            rows: Vec::new(),
        },
    ];
    let mut skipped = Vec::new();
    let frames = frames.max(1);
    for (bi, &b) in backends.iter().enumerate() {
        let mut r = match render::create_renderer(b) {
            Ok(r) => r,
            Err(e) => {
                skipped.push(format!("{b:?}: {e}"));
                continue;
            }
        };
        for (si, ms) in [&meshes, &small].into_iter().enumerate() {
            let dir = out.join(format!("backend{bi}_scene{si}"));
            let row = bench_one(r.as_mut(), ms, camera, frames, jobs, &dir)?;
            scenes[si].rows.push(row);
        }
    }
    Ok(BenchReport {
        width: camera.width,
        height: camera.height,
        scenes,
        skipped,
    })
}

/// The frame of bench frame `k` (render + silhouettes), as the job's render thread makes it.
#[cfg(feature = "decimate")]
fn render_frame(
    r: &mut dyn render::Renderer,
    meshes: &[Mesh],
    camera: Intrinsics,
    k: u64,
) -> Result<Rendered, JobError> {
    let s = bench_scene(meshes, camera, k as usize);
    let (frame, silhouettes) = r.render_with_silhouettes(&s, s.objects.len(), 3)?;
    Ok(rendered(k, s, frame, silhouettes))
}

/// Bench frame `k` as the writer takes it: every object annotated, scene 0, image `k`.
fn rendered(
    k: u64,
    s: RenderScene,
    frame: render::Frame,
    silhouettes: Vec<render::Silhouette>,
) -> Rendered {
    let gt = s
        .objects
        .iter()
        .map(|o| GtInstance {
            obj_id: o.instance_id,
            pose: o.pose.to_f64(),
        })
        .collect();
    Rendered {
        k,
        scene_id: 0,
        im_id: k as u32,
        annot_scene: s,
        gt,
        cam_w2c: None,
        target: None,
        frame,
        silhouettes,
    }
}

fn png_len<P, C>(img: &image::ImageBuffer<P, C>) -> usize
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    let mut buf = Vec::new();
    img.write_with_encoder(image::codecs::png::PngEncoder::new(&mut buf))
        .map(|_| buf.len())
        .unwrap_or(0)
}

/// One backend on one scene: render-only, serial profile, to disk.
#[cfg(feature = "decimate")]
fn bench_one(
    r: &mut dyn render::Renderer,
    meshes: &[Mesh],
    camera: Intrinsics,
    frames: usize,
    jobs: usize,
    dir: &Path,
) -> Result<BenchRow, JobError> {
    use std::time::Instant;
    r.set_meshes(meshes)?;
    // Warm-up (pipeline creation, first upload, target allocation).
    render_frame(r, meshes, camera, 0)?;
    r.take_phase_times();

    let t = Instant::now();
    for i in 0..frames {
        let s = bench_scene(meshes, camera, i);
        std::hint::black_box(r.render_with_silhouettes(&s, s.objects.len(), 3)?);
    }
    let render_fps = frames as f64 / t.elapsed().as_secs_f64();
    r.take_phase_times();

    let ctx = FrameCtx {
        camera,
        images: ImageSpec::default(),
        rule: VisibilityRule::Bop,
        delta_m: 0.015,
        chains: vec![Default::default()],
        seed: 0,
        meshes: meshes.to_vec(),
    };

    // Serial profile: every phase timed on its own, one frame after the other.
    let pdir = dir.join("profile");
    let mut pw = DatasetWriter::create(&pdir, "train_pbr")?;
    pw.set_flush_every(usize::MAX);
    let pwriters = vec![Mutex::new(pw)];
    let n_prof = frames.min(10);
    let (mut t_render, mut t_vis, mut t_enc, mut t_write) = (0.0, 0.0, 0.0, 0.0);
    for k in 0..n_prof as u64 {
        let s = bench_scene(meshes, camera, k as usize);
        let c = Instant::now();
        let (frame, silhouettes) = r.render_with_silhouettes(&s, s.objects.len(), 3)?;
        t_render += c.elapsed().as_secs_f64();
        let item = rendered(k, s, frame, silhouettes);
        let c = Instant::now();
        let vis = frame::visibility_of(&ctx, &item)?;
        t_vis += c.elapsed().as_secs_f64();
        // PNG encoding alone, in memory, one thread (what write_frame spreads over threads).
        let c = Instant::now();
        let (u16s, _) = bico_dataset::bop::images::depth_to_u16(&item.frame.depth, 0.1);
        let depth_img: image::ImageBuffer<image::Luma<u16>, Vec<u16>> =
            image::ImageBuffer::from_raw(camera.width, camera.height, u16s)
                .expect("w*h depth values");
        let mut bytes = png_len(&item.frame.rgb) + png_len(&depth_img);
        for v in &vis {
            bytes += png_len(&v.mask) + png_len(&v.mask_visib_bop);
        }
        std::hint::black_box(bytes);
        t_enc += c.elapsed().as_secs_f64();
        let c = Instant::now();
        frame::write_frame(&ctx, &item, &pwriters)?;
        t_write += c.elapsed().as_secs_f64();
    }
    for w in pwriters {
        w.into_inner().map_err(|_| JobError::Poisoned)?.finish()?;
    }
    let ms = |s: f64| 1e3 * s / n_prof as f64;
    let mut profile = vec![(
        "render_with_silhouettes (colour, depth, ids, normals, 3x silhouettes)".to_string(),
        ms(t_render),
    )];
    let phases = r.take_phase_times();
    profile.extend(
        phases
            .phases
            .iter()
            .map(|(n, s)| (format!("  {n}"), ms(*s))),
    );
    profile.push(("visibility (masks, scene_gt_info)".into(), ms(t_vis)));
    profile.push((
        "PNG encoding alone (rgb, depth, 2 masks/object; 1 thread)".into(),
        ms(t_enc),
    ));
    profile.push((
        "write_frame (visibility + noise + encode + atomic writes)".into(),
        ms(t_write),
    ));

    // To disk: the job's pipeline (render thread + jobs−1 workers).
    let mut w = DatasetWriter::create(dir, "train_pbr")?;
    w.set_flush_every(usize::MAX);
    let writers = vec![Mutex::new(w)];
    // A constant stand-in identity: the bench folder is scratch space (its frames are always
    // rewritten), so a later bench into the same folder must not be refused.
    let identity = super::identity::Identity {
        format: super::identity::FORMAT,
        shard: "0/1".into(),
        seed: 0,
        frames: 0,
        backend: "bench".into(),
        objects: Vec::new(),
        primitives_sha256: String::new(),
        recipe: serde_json::Value::Null,
    };
    let book = Mutex::new(Book {
        manifest: Manifest::open(dir, "bench", &identity)?,
        pending: Vec::new(),
        remaining: [(0u32, frames as u32)].into_iter().collect(),
        written: 0,
        clamped: 0,
        total: frames as u64,
        fps: frames as u64,
        last_commit: Instant::now(),
    });
    let mut render_one = |k: u64| render_frame(r, meshes, camera, k);
    let process = |item: Rendered| -> Result<(), JobError> {
        let c = frame::write_frame(&ctx, &item, &writers)?;
        book.lock()
            .map_err(|_| JobError::Poisoned)?
            .finished(item.k, 0, c, &writers)?;
        Ok(())
    };
    let todo: Vec<u64> = (0..frames as u64).collect();
    let t = Instant::now();
    if let Some(e) = pipeline(&todo, jobs.max(1), &mut render_one, &process) {
        return Err(e);
    }
    for w in writers {
        w.into_inner().map_err(|_| JobError::Poisoned)?.finish()?;
    }
    let disk_fps = frames as f64 / t.elapsed().as_secs_f64();
    r.take_phase_times();
    Ok(BenchRow {
        backend: r.backend_name(),
        frames,
        render_fps,
        disk_fps,
        profile,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(feature = "decimate")]
    fn bench_runs_on_builtins_and_writes_every_frame() {
        let d = tempfile::tempdir().unwrap();
        let (meshes, _) = bench_models(Some(&d.path().join("none"))).unwrap();
        assert_eq!(meshes.len(), 10);
        let small = Intrinsics::new(100.0, 100.0, 40.0, 30.0, 80, 60).unwrap();
        let s = bench_scene(&meshes, small, 3);
        assert_eq!(s.objects.len(), 10);
        let rep = bench_render(
            Some(&d.path().join("none")),
            small,
            2,
            2,
            d.path(),
            &[Backend::Cpu],
        )
        .unwrap();
        assert_eq!(rep.scenes.len(), 2);
        assert!(rep.scenes[1].triangles <= rep.scenes[0].triangles);
        for (si, sc) in rep.scenes.iter().enumerate() {
            assert_eq!(sc.rows.len(), 1);
            assert!(sc.rows[0].render_fps > 0.0 && sc.rows[0].disk_fps > 0.0);
            assert!(sc.rows[0]
                .profile
                .iter()
                .any(|(n, _)| n.contains("ray casting")));
            let root = d.path().join(format!("backend0_scene{si}"));
            let sd = root.join("train_pbr/000000");
            assert!(sd.join("rgb/000001.png").is_file());
            assert!(sd.join("depth/000001.png").is_file());
            assert!(sd.join("mask_visib/000001_000009.png").is_file());
            let problems = bico_dataset::bop::validate(&root);
            assert!(
                !bico_dataset::bop::validate::has_errors(&problems),
                "{problems:?}"
            );
        }
    }

    #[test]
    #[cfg(feature = "decimate")]
    fn decimation_hits_the_target_and_keeps_the_bounds() {
        let m = crate::shapes::icosphere(0.05, 5);
        assert!(m.indices.len() > 10_000);
        let d = decimate(&m, 1000);
        let n = d.indices.len();
        assert!((600..=1600).contains(&n), "{n} triangles");
        assert!(d
            .normals
            .as_ref()
            .is_some_and(|v| v.len() == d.positions.len()));
        for t in &d.indices {
            assert!(t.iter().all(|&i| (i as usize) < d.positions.len()));
            assert!(t[0] != t[1] && t[1] != t[2] && t[0] != t[2]);
        }
        // Edge collapse keeps original vertices: every one still lies on the sphere.
        for p in &d.positions {
            assert!((p.length() - 0.05).abs() <= 1e-5, "{p}");
        }
        // The closed sphere stays closed, manifold and outward (so it may be culled).
        assert_eq!(
            crate::render::closed_outward(&m.positions, &m.indices),
            Some(crate::render::Outward::CounterClockwise)
        );
        assert_eq!(
            crate::render::closed_outward(&d.positions, &d.indices),
            Some(crate::render::Outward::CounterClockwise)
        );
        // A small mesh is left alone; the result is deterministic.
        assert_eq!(decimate(&d, 5000), d);
        assert_eq!(decimate(&m, 1000), d);
    }
}
