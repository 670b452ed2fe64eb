//! Scene composition: which objects a synthetic frame shows, where they rest and where the
//! camera and lights are. Objects rest on a table or in a bin in quasi-static stable poses
//! (convex-hull stable faces, random yaw) without interpenetrating (parry3d hull distance), or
//! float freely; unannotated primitive distractors join them; the camera sits on a spherical
//! shell around a point of interest. With a visible-fraction range, primitive occluders are
//! placed on the camera rays to one annotated target and slid across its silhouette until the
//! rendered `visib_fract` (as [`crate::visibility`] computes `scene_gt_info`) falls in range.
//!
//! World frame: support plane at z = 0, z up. Poses map model to camera (OpenCV axes), metres.
//! Every random choice comes from the frame's seed (ChaCha8), so the same seed gives the same
//! [`ComposedScene`]. This module never writes files and never reads global randomness.

mod config;
mod meshes;
mod occlusion;
mod stable;
#[cfg(test)]
mod tests;

pub use config::{
    BackgroundSpec, CameraShell, ComposeConfig, LightingRanges, OcclusionSpec, Placement,
    SupportStyle, MAX_OBJECTS,
};
pub use stable::{HullInfo, StableFace};

use crate::render::{Light, RenderError, RenderObject, RenderScene, Renderer};
use crate::visibility::VisibilityError;
use bico_dataset::{Intrinsics, Mesh, Pose};
use glam::{DMat3, DQuat, DVec3, Vec3};
use parry3d::shape::{Cuboid, Shape};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Errors of composition.
#[derive(Debug, thiserror::Error)]
pub enum ComposeError {
    /// A configuration value is unusable; `key` is its TOML path.
    #[error("{key}: {reason}")]
    Config {
        /// Key path, e.g. `compose.camera.distance_m`.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// No annotated objects were given.
    #[error("no objects to compose")]
    NoObjects,
    /// An object mesh has no usable convex hull (fewer than 4 non-coplanar points).
    #[error("object {index} (obj_id {obj_id:?}): {reason}")]
    BadObject {
        /// Position in the `objects` given to [`Composer::new`].
        index: usize,
        /// Its BOP id, when annotated.
        obj_id: Option<u32>,
        /// Why.
        reason: String,
    },
    /// An annotated instance found no free place after many tries.
    #[error("instance {instance} (obj_id {obj_id}) found no free place after {attempts} tries")]
    PlacementFailed {
        /// Instance index in the frame.
        instance: usize,
        /// Its object id.
        obj_id: u32,
        /// Tries made.
        attempts: usize,
    },
    /// A visible-fraction range was asked without a renderer.
    #[error("a visible-fraction range needs a renderer holding Composer::meshes()")]
    NeedRenderer,
    /// The visible-fraction range was not reached within the render budget.
    #[error("target visib_fract range {range:?} not reached in {renders} renders (last {last:?})")]
    TargetNotReached {
        /// The range asked.
        range: [f64; 2],
        /// Full-scene renders spent.
        renders: usize,
        /// The last measured visible fraction of the target, if any.
        last: Option<f64>,
    },
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// Visibility computation failed.
    #[error(transparent)]
    Visibility(#[from] VisibilityError),
}

/// One object the composer may place, in its model frame (metres).
#[derive(Debug, Clone, Copy)]
pub struct ComposeObject<'a> {
    /// The mesh, metres, model frame.
    pub mesh: &'a Mesh,
    /// BOP object id.
    pub obj_id: u32,
}

/// What a placed mesh is in the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// An annotated dataset object (a `scene_gt` entry).
    Target,
    /// An unannotated distractor primitive.
    Distractor,
    /// An unannotated occluder primitive.
    Occluder,
    /// The support plane or the bin walls.
    Support,
}

/// One placed mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Placed {
    /// Index into [`Composer::meshes`].
    pub mesh_index: usize,
    /// Model to camera, metres.
    pub pose: Pose,
    /// What it is.
    pub role: Role,
    /// `Some(obj_id)` for annotated instances.
    pub obj_id: Option<u32>,
}

/// The result of occlusion targeting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetOutcome {
    /// Index of the target in [`ComposedScene::placed`] (its `gt_id`).
    pub gt_id: usize,
    /// The range asked, `[lo, hi)` (a `hi` ≥ 1 includes 1).
    pub visib_range: [f64; 2],
    /// The target's `visib_fract` in the last render (exact mask, clean depth).
    pub visib_fract: f64,
    /// Full-scene renders used (the one silhouette pass is not counted).
    pub renders: usize,
}

/// One composed frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ComposedScene {
    /// Annotated instances first (their index is the `gt_id`), then distractors, occluders,
    /// support.
    pub placed: Vec<Placed>,
    /// World (support plane at z = 0, z up) to camera.
    pub cam_w2c: Pose,
    /// Lights, camera frame.
    pub lights: Vec<Light>,
    /// Ambient light, linear RGB.
    pub ambient: [f32; 3],
    /// Specular strength.
    pub specular: f32,
    /// Blinn-Phong exponent.
    pub shininess: f32,
    /// Background colour, 8-bit sRGB.
    pub background: [u8; 3],
    /// The occlusion target, when a range was asked.
    pub target: Option<TargetOutcome>,
}

impl ComposedScene {
    /// The render scene of this frame (instance ids = index + 1, normals on).
    pub fn render_scene(&self, camera: &Intrinsics) -> RenderScene {
        RenderScene {
            camera: *camera,
            objects: self
                .placed
                .iter()
                .enumerate()
                .map(|(i, p)| RenderObject {
                    mesh_index: p.mesh_index,
                    pose: p.pose.to_f32(),
                    instance_id: i as u32 + 1,
                })
                .collect(),
            lights: self.lights.clone(),
            ambient: self.ambient,
            specular: self.specular,
            shininess: self.shininess,
            background: self.background,
            normals: true,
        }
    }

    /// Number of annotated instances (they come first in `placed`).
    pub fn annotated_count(&self) -> usize {
        self.placed
            .iter()
            .take_while(|p| p.obj_id.is_some())
            .count()
    }
}

/// A placeable body: its mesh and hull.
#[derive(Debug, Clone)]
struct Body {
    mesh: Mesh,
    obj_id: Option<u32>,
    hull: HullInfo,
}

/// An occluder primitive.
#[derive(Debug, Clone)]
struct OccluderKind {
    mesh: Mesh,
    side_m: f64,
    thickness_m: f64,
    hull: HullInfo,
}

/// Something placed in the world during composition, for collision queries.
#[derive(Clone, Copy)]
struct Obstacle<'a> {
    shape: &'a dyn Shape,
    /// Model to world.
    pose: parry3d::math::Pose,
    /// Bounding sphere, world.
    centre: DVec3,
    radius: f64,
}

/// Clearance kept between placed bodies, metres.
const CLEARANCE_M: f64 = 5e-4;
/// Placement tries per object.
const PLACE_TRIES: usize = 200;

fn parry_pose(q: DQuat, t: DVec3) -> parry3d::math::Pose {
    parry3d::math::Pose::from_parts(t.as_vec3(), q.as_quat())
}

impl Obstacle<'_> {
    /// Whether `self` and `other` come closer than `clearance` (metres).
    fn too_close(&self, other: &Obstacle<'_>, clearance: f64) -> bool {
        if self.centre.distance(other.centre) > self.radius + other.radius + clearance {
            return false;
        }
        match parry3d::query::distance(&self.pose, self.shape, &other.pose, other.shape) {
            Ok(d) => (d.distance as f64) < clearance,
            Err(_) => true,
        }
    }
}

/// Prepares hulls and stable poses once, then composes frames.
#[derive(Debug, Clone)]
pub struct Composer {
    cfg: ComposeConfig,
    objects: Vec<Body>,
    distractors: Vec<Body>,
    occluders: Vec<OccluderKind>,
    supports: Vec<Mesh>,
    walls: Option<Mesh>,
    floor: Cuboid,
    walls_boxes: Vec<(Cuboid, DVec3)>,
}

impl Composer {
    /// Prepares hulls/stable poses once per run. `objects` are the dataset's annotated objects.
    pub fn new(cfg: &ComposeConfig, objects: &[ComposeObject<'_>]) -> Result<Self, ComposeError> {
        cfg.validate()?;
        if objects.is_empty() {
            return Err(ComposeError::NoObjects);
        }
        let body = |index: usize, mesh: &Mesh, obj_id: Option<u32>| {
            stable::analyse(&mesh.positions, &mesh.indices)
                .map(|hull| Body {
                    mesh: mesh.clone(),
                    obj_id,
                    hull,
                })
                .ok_or(ComposeError::BadObject {
                    index,
                    obj_id,
                    reason: "no usable convex hull (fewer than 4 non-coplanar points)".into(),
                })
        };
        let objs = objects
            .iter()
            .enumerate()
            .map(|(i, o)| body(i, o.mesh, Some(o.obj_id)))
            .collect::<Result<Vec<_>, _>>()?;
        let distractors = meshes::distractors()
            .iter()
            .enumerate()
            .map(|(i, m)| body(objects.len() + i, m, None))
            .collect::<Result<Vec<_>, _>>()?;
        let occluders = meshes::occluders()
            .into_iter()
            .enumerate()
            .map(|(i, (mesh, side_m, thickness_m))| {
                let hull = stable::analyse(&mesh.positions, &mesh.indices).ok_or(
                    ComposeError::BadObject {
                        index: objects.len() + 100 + i,
                        obj_id: None,
                        reason: "occluder primitive has no hull".into(),
                    },
                )?;
                Ok(OccluderKind {
                    mesh,
                    side_m,
                    thickness_m,
                    hull,
                })
            })
            .collect::<Result<Vec<_>, ComposeError>>()?;
        let (supports, walls, side, walls_boxes) = match &cfg.placement {
            Placement::Table { extent_m } => {
                let side = (extent_m[0].max(extent_m[1]) * 4.0).max(2.0);
                (
                    meshes::support_planes(&cfg.background, side),
                    None,
                    side,
                    Vec::new(),
                )
            }
            Placement::Bin {
                inner_m,
                wall_height_m,
            } => {
                let side = (inner_m[0].max(inner_m[1]) * 4.0).max(2.0);
                let colour = cfg.background.support_colour[1];
                let boxes = meshes::wall_boxes(*inner_m, *wall_height_m)
                    .into_iter()
                    .map(|(h, c)| (Cuboid::new(h.as_vec3()), c))
                    .collect();
                (
                    meshes::support_planes(&cfg.background, side),
                    Some(meshes::bin_walls(*inner_m, *wall_height_m, colour)),
                    side,
                    boxes,
                )
            }
            Placement::Free { .. } => (Vec::new(), None, 1.0, Vec::new()),
        };
        Ok(Self {
            cfg: cfg.clone(),
            objects: objs,
            distractors,
            occluders,
            supports,
            walls,
            floor: Cuboid::new(Vec3::new(side as f32 / 2.0, side as f32 / 2.0, 0.005)),
            walls_boxes,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ComposeConfig {
        &self.cfg
    }

    /// The hull and stable faces of annotated object `index` (as given to `new`).
    pub fn hull(&self, index: usize) -> Option<&HullInfo> {
        self.objects.get(index).map(|b| &b.hull)
    }

    fn first_distractor(&self) -> usize {
        self.objects.len()
    }
    fn first_occluder(&self) -> usize {
        self.first_distractor() + self.distractors.len()
    }
    fn first_support(&self) -> usize {
        self.first_occluder() + self.occluders.len()
    }
    fn wall_index(&self) -> usize {
        self.first_support() + self.supports.len()
    }

    /// Every mesh the renderer must hold, in this order: the `objects` given to `new` (same
    /// indices), then the composer's own meshes (distractor primitives, occluder primitives,
    /// support-plane variants, bin walls). The job calls `renderer.set_meshes(&composer.meshes())`
    /// once.
    pub fn meshes(&self) -> Vec<Mesh> {
        let mut out: Vec<Mesh> = self.objects.iter().map(|b| b.mesh.clone()).collect();
        out.extend(self.distractors.iter().map(|b| b.mesh.clone()));
        out.extend(self.occluders.iter().map(|o| o.mesh.clone()));
        out.extend(self.supports.iter().cloned());
        out.extend(self.walls.iter().cloned());
        out
    }

    /// The mesh index of a body (annotated `Some(i)` or distractor `None, i`).
    fn body(&self, mesh_index: usize) -> Option<&Body> {
        if mesh_index < self.objects.len() {
            self.objects.get(mesh_index)
        } else {
            self.distractors.get(mesh_index - self.objects.len())
        }
    }

    /// Static obstacles of the world (bin walls), model = world.
    fn static_obstacles(&self) -> Vec<Obstacle<'_>> {
        self.walls_boxes
            .iter()
            .map(|(c, centre)| Obstacle {
                shape: c as &dyn Shape,
                pose: parry_pose(DQuat::IDENTITY, *centre),
                centre: *centre,
                radius: c.half_extents.length() as f64,
            })
            .collect()
    }

    /// Samples a world pose (rotation, translation) for `body`; `None` if the body cannot fit.
    fn sample_pose(&self, body: &Body, rng: &mut ChaCha8Rng) -> Option<(DQuat, DVec3)> {
        let h = &body.hull;
        match &self.cfg.placement {
            Placement::Free { box_m } => {
                let q = random_rotation(rng);
                let c = DVec3::new(
                    (rng.random::<f64>() - 0.5) * box_m[0],
                    (rng.random::<f64>() - 0.5) * box_m[1],
                    rng.random::<f64>() * box_m[2],
                );
                Some((q, c - q * h.centre))
            }
            Placement::Table { .. } | Placement::Bin { .. } => {
                let u: f64 = rng.random();
                let mut acc = 0.0;
                let mut face = &h.stable[h.stable.len() - 1];
                for f in &h.stable {
                    acc += f.probability;
                    if u < acc {
                        face = f;
                        break;
                    }
                }
                let yaw = rng.random::<f64>() * std::f64::consts::TAU;
                let q = DQuat::from_rotation_z(yaw) * stable::rest_rotation(face.normal);
                let (lo, hi) = h.points.iter().fold(
                    (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN)),
                    |(a, b), p| {
                        let w = q * *p;
                        (a.min(w), b.max(w))
                    },
                );
                let mid = (lo + hi) * 0.5;
                let half = (hi - lo) * 0.5;
                let (ax, ay) = match &self.cfg.placement {
                    Placement::Table { extent_m } => (extent_m[0] / 2.0, extent_m[1] / 2.0),
                    Placement::Bin { inner_m, .. } => {
                        let ax = inner_m[0] / 2.0 - half.x - 2.0 * CLEARANCE_M;
                        let ay = inner_m[1] / 2.0 - half.y - 2.0 * CLEARANCE_M;
                        if ax < 0.0 || ay < 0.0 {
                            return None;
                        }
                        (ax, ay)
                    }
                    Placement::Free { .. } => unreachable!("handled above"),
                };
                let x = (rng.random::<f64>() * 2.0 - 1.0) * ax;
                let y = (rng.random::<f64>() * 2.0 - 1.0) * ay;
                Some((q, DVec3::new(x - mid.x, y - mid.y, -lo.z)))
            }
        }
    }

    /// Places `body` avoiding `placed`; returns its world pose.
    fn place<'a>(
        &self,
        body: &'a Body,
        placed: &[Obstacle<'a>],
        rng: &mut ChaCha8Rng,
    ) -> Option<(DQuat, DVec3)> {
        for _ in 0..PLACE_TRIES {
            let Some((q, t)) = self.sample_pose(body, rng) else {
                continue;
            };
            let me = Obstacle {
                shape: &body.hull.shape,
                pose: parry_pose(q, t),
                centre: q * body.hull.centre + t,
                radius: body.hull.radius,
            };
            if placed.iter().all(|o| !me.too_close(o, CLEARANCE_M)) {
                return Some((q, t));
            }
        }
        None
    }

    /// Composes one frame. `seed` decides everything (same seed → identical scene).
    /// `visib_range`: `Some([lo, hi))` when the frame must have a target with `visib_fract` in
    /// range (a `hi` ≥ 1 includes 1); then `renderer` must be `Some` (with [`Composer::meshes`]
    /// uploaded) and the composer renders to adjust occluders. Returns
    /// `Err(ComposeError::TargetNotReached{..})` if it cannot reach the range within
    /// `max_renders`. `camera` gives the image the range refers to.
    pub fn compose(
        &self,
        camera: &Intrinsics,
        seed: u64,
        visib_range: Option<[f64; 2]>,
        renderer: Option<&mut dyn Renderer>,
    ) -> Result<ComposedScene, ComposeError> {
        if let Some(r) = visib_range {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] < r[1] && r[0] >= 0.0) {
                return Err(ComposeError::Config {
                    key: "visib_range".into(),
                    reason: format!("{r:?} must be finite with 0 ≤ lo < hi"),
                });
            }
            if renderer.is_none() {
                return Err(ComposeError::NeedRenderer);
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let cfg = &self.cfg;
        let (world, n_inst, obstacles) = self.place_bodies(&mut rng)?;
        // The point of interest: the occlusion target, or the annotated instances' mean.
        let seeded_target = visib_range.map(|_| rng.random_range(0..n_inst));
        let centre_of = |w: &WorldBody| {
            let b = self.body(w.0).expect("placed bodies exist");
            w.1 * b.hull.centre + w.2
        };
        let poi = match seeded_target {
            Some(t) => centre_of(&world[t]),
            None => world[..n_inst].iter().map(centre_of).sum::<DVec3>() / n_inst as f64,
        };
        let j = cfg.camera.look_at_jitter_m;
        let poi = poi
            + DVec3::new(
                (rng.random::<f64>() * 2.0 - 1.0) * j,
                (rng.random::<f64>() * 2.0 - 1.0) * j,
                (rng.random::<f64>() * 2.0 - 1.0) * j,
            );
        let cam_w2c = sample_camera(&cfg.camera, poi, &mut rng);
        let lighting = sample_lighting(&cfg.lighting, poi, &cam_w2c, &mut rng);
        let bg = &cfg.background;
        let mut background = [0u8; 3];
        for (i, b) in background.iter_mut().enumerate() {
            *b = rng.random_range(bg.colour[0][i]..=bg.colour[1][i]);
        }
        let to_cam = |q: DQuat, t: DVec3| cam_w2c.compose(&Pose::new(DMat3::from_quat(q), t));
        let mut placed: Vec<Placed> = world
            .iter()
            .map(|&(mesh_index, q, t, role, obj_id)| Placed {
                mesh_index,
                pose: to_cam(q, t),
                role,
                obj_id,
            })
            .collect();
        let support = self.support_bodies(&cam_w2c, &mut rng);
        let Lighting {
            lights,
            ambient,
            specular,
            shininess,
        } = lighting;
        let mut scene = ComposedScene {
            placed: Vec::new(),
            cam_w2c,
            lights,
            ambient: [ambient; 3],
            specular,
            shininess,
            background,
            target: None,
        };
        if let (Some(range), Some(target), Some(renderer)) = (visib_range, seeded_target, renderer)
        {
            let spec = cfg.occlusion.clone().unwrap_or_default();
            let mut job = occlusion::Targeting {
                composer: self,
                camera,
                obstacles,
                annotated: n_inst,
                spec: &spec,
                range,
            };
            let outcome = job.run(&mut scene, placed, support, target, renderer, &mut rng)?;
            scene.target = Some(outcome);
        } else {
            placed.extend(support);
            scene.placed = placed;
        }
        Ok(scene)
    }

    /// Places the annotated instances, then the distractors, each avoiding those before it
    /// and the static obstacles. Returns the placed bodies (instances first), how many of them
    /// are instances, and the obstacles (for the occlusion targeting). Instances up to the
    /// configured lower bound must find a place; one beyond it that finds none is left out, as
    /// is a distractor that finds none (it is clutter, not data).
    fn place_bodies(
        &self,
        rng: &mut ChaCha8Rng,
    ) -> Result<(Vec<WorldBody>, usize, Vec<Obstacle<'_>>), ComposeError> {
        let cfg = &self.cfg;
        let n_inst = rng.random_range(cfg.instances[0]..=cfg.instances[1]).max(1);
        let n_dis = rng.random_range(cfg.distractors[0]..=cfg.distractors[1]);
        let mut obstacles = self.static_obstacles();
        let mut world: Vec<WorldBody> = Vec::new();
        let required = cfg.instances[0].max(1);
        let mut placed_instances = 0;
        for i in 0..n_inst {
            let k = rng.random_range(0..self.objects.len());
            let body = &self.objects[k];
            let Some((q, t)) = self.place(body, &obstacles, rng) else {
                if i >= required {
                    tracing::debug!(
                        "instance {i} (obj_id {:?}) found no free place and is left out",
                        body.obj_id
                    );
                    continue;
                }
                return Err(ComposeError::PlacementFailed {
                    instance: i,
                    obj_id: body.obj_id.unwrap_or(0),
                    attempts: PLACE_TRIES,
                });
            };
            placed_instances += 1;
            obstacles.push(Obstacle {
                shape: &body.hull.shape,
                pose: parry_pose(q, t),
                centre: q * body.hull.centre + t,
                radius: body.hull.radius,
            });
            world.push((k, q, t, Role::Target, body.obj_id));
        }
        for _ in 0..n_dis {
            let k = rng.random_range(0..self.distractors.len());
            let body = &self.distractors[k];
            if let Some((q, t)) = self.place(body, &obstacles, rng) {
                obstacles.push(Obstacle {
                    shape: &body.hull.shape,
                    pose: parry_pose(q, t),
                    centre: q * body.hull.centre + t,
                    radius: body.hull.radius,
                });
                world.push((self.first_distractor() + k, q, t, Role::Distractor, None));
            }
        }
        Ok((world, placed_instances, obstacles))
    }

    /// The support surfaces in the camera frame: one of the table or bin-floor variants (drawn
    /// from `rng`) and the bin walls, if any.
    fn support_bodies(&self, cam_w2c: &Pose, rng: &mut ChaCha8Rng) -> Vec<Placed> {
        let mut support = Vec::new();
        if !self.supports.is_empty() {
            let v = rng.random_range(0..self.supports.len());
            support.push(Placed {
                mesh_index: self.first_support() + v,
                pose: *cam_w2c,
                role: Role::Support,
                obj_id: None,
            });
        }
        if self.walls.is_some() {
            support.push(Placed {
                mesh_index: self.wall_index(),
                pose: *cam_w2c,
                role: Role::Support,
                obj_id: None,
            });
        }
        support
    }
}

/// A placed body in the world: mesh index, rotation, translation, role and object id.
type WorldBody = (usize, DQuat, DVec3, Role, Option<u32>);

/// A frame's sampled lighting, lights in the camera frame.
struct Lighting {
    lights: Vec<Light>,
    ambient: f32,
    specular: f32,
    shininess: f32,
}

/// Point lights around `poi` (distance, elevation, azimuth, colour jitter and intensity from
/// the configured ranges), then the ambient level and the specular terms.
fn sample_lighting(
    l: &LightingRanges,
    poi: DVec3,
    cam_w2c: &Pose,
    rng: &mut ChaCha8Rng,
) -> Lighting {
    let n_lights = rng.random_range(l.lights[0]..=l.lights[1]);
    let lights = (0..n_lights)
        .map(|_| {
            let d = uniform(rng, l.distance_m);
            let el = uniform(rng, l.elevation_deg).to_radians();
            let az = rng.random::<f64>() * std::f64::consts::TAU;
            let p = poi + DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * d;
            let mut colour = [0f32; 3];
            for c in &mut colour {
                *c = (1.0 - rng.random::<f64>() * l.colour_jitter) as f32;
            }
            Light::Point {
                position: cam_w2c.apply(p).as_vec3(),
                colour,
                intensity: uniform(rng, l.intensity) as f32,
            }
        })
        .collect();
    Lighting {
        lights,
        ambient: uniform(rng, l.ambient) as f32,
        specular: uniform(rng, l.specular) as f32,
        shininess: uniform(rng, l.shininess) as f32,
    }
}

/// Uniform in `[r[0], r[1]]`.
fn uniform(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    r[0] + rng.random::<f64>() * (r[1] - r[0])
}

/// A uniformly distributed rotation (Shoemake).
fn random_rotation(rng: &mut ChaCha8Rng) -> DQuat {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    DQuat::from_xyzw(
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
        b * (tau * u3).cos(),
    )
    .normalize()
}

/// World-to-camera pose looking at `poi` from a point of the shell (OpenCV axes: x right,
/// y down, z forward; world z is "up" in the image before roll).
pub fn look_at(eye: DVec3, poi: DVec3, roll_rad: f64) -> Pose {
    let f = (poi - eye).normalize_or(DVec3::Z);
    let mut right = f.cross(DVec3::Z);
    if right.length() < 1e-9 {
        right = f.cross(DVec3::Y);
    }
    let right = right.normalize();
    let down = f.cross(right);
    let (s, c) = roll_rad.sin_cos();
    let (x, y) = (right * c + down * s, down * c - right * s);
    // Rows of the world→camera rotation are the camera axes in world coordinates.
    let r = DMat3::from_cols(x, y, f).transpose();
    Pose::new(r, -(r * eye))
}

fn sample_camera(shell: &CameraShell, poi: DVec3, rng: &mut ChaCha8Rng) -> Pose {
    let d = uniform(rng, shell.distance_m);
    let el = uniform(rng, shell.elevation_deg).to_radians();
    let az = uniform(rng, shell.azimuth_deg).to_radians();
    let roll = uniform(rng, shell.roll_deg).to_radians();
    let eye = poi + DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * d;
    look_at(eye, poi, roll)
}
