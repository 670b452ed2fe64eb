//! Occlusion by design: primitive occluders on the camera rays to one annotated target, slid
//! across its silhouette until the rendered `visib_fract` falls in the asked range.
//!
//! The target's amodal silhouette does not change when occluders move, so it is rendered once;
//! each full-scene render gives the exact visible mask ([`crate::visibility`], clean depth, the
//! same computation as `scene_gt_info`). Between renders the effect of a convex occluder that
//! lies wholly in front of the target is *predicted* exactly: it hides the target's visible
//! pixels that fall inside the convex hull of its projected vertices. A bisection on how far
//! the occluder has slid across the silhouette hits the middle of the range in prediction; the
//! render verifies, and any disagreement (pixel-edge effects) corrects the next prediction.
//! Occluders never interpenetrate placed objects, walls or the support plane (parry3d hull
//! distance). This module never writes files and draws all randomness from the frame's RNG.

use super::{
    parry_pose, ComposeError, ComposedScene, Composer, Obstacle, OccluderKind, OcclusionSpec,
    Placed, Role, TargetOutcome, CLEARANCE_M,
};
use crate::render::{RenderScene, Renderer, Silhouette};
use crate::visibility::{compute_visibility, InstanceVisibility, VisibilityOptions};
use bico_dataset::{Intrinsics, Pose};
use glam::{DMat3, DQuat, DVec2, DVec3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Gap kept between an occluder's back and the target's nearest point, metres.
const GAP_M: f64 = 0.01;
/// Nearest an occluder's front may come to the camera, metres.
const NEAR_M: f64 = 0.06;
/// Geometries (direction, shape, size, depth) tried before giving up.
const GEOMETRIES: usize = 8;

/// The state of one targeting run.
pub(super) struct Targeting<'a, 'c> {
    pub composer: &'a Composer,
    pub camera: &'c Intrinsics,
    /// World obstacles: walls and every placed body.
    pub obstacles: Vec<Obstacle<'a>>,
    /// Number of annotated instances (first in `placed`).
    pub annotated: usize,
    pub spec: &'c OcclusionSpec,
    pub range: [f64; 2],
}

/// 2-D convex hull (Andrew's monotone chain), counter-clockwise in pixel coordinates.
fn hull2d(mut pts: Vec<DVec2>) -> Vec<DVec2> {
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
    let mut lower: Vec<DVec2> = Vec::new();
    for &p in &pts {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(p);
    }
    let mut upper: Vec<DVec2> = Vec::new();
    for &p in pts.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// A convex polygon with its bounding box, for point-in-polygon tests.
struct Polygon {
    pts: Vec<DVec2>,
    min: DVec2,
    max: DVec2,
}

impl Polygon {
    fn new(pts: Vec<DVec2>) -> Self {
        let (min, max) = pts.iter().fold(
            (DVec2::splat(f64::MAX), DVec2::splat(f64::MIN)),
            |(a, b), p| (a.min(*p), b.max(*p)),
        );
        Self { pts, min, max }
    }

    fn contains(&self, p: DVec2) -> bool {
        if self.pts.len() < 3
            || p.x < self.min.x
            || p.y < self.min.y
            || p.x > self.max.x
            || p.y > self.max.y
        {
            return false;
        }
        let n = self.pts.len();
        (0..n).all(|i| (self.pts[(i + 1) % n] - self.pts[i]).perp_dot(p - self.pts[i]) >= 0.0)
    }
}

/// Whether `v` lies in `[lo, hi)`, a `hi` ≥ 1 including 1.
pub(super) fn in_range(range: [f64; 2], v: f64) -> bool {
    v >= range[0] && (v < range[1] || (range[1] >= 1.0 && v <= range[1]))
}

/// An occluder candidate: kind, camera-frame depth of its centre, in-plane angle, slide line.
#[derive(Clone, Copy)]
struct Geometry {
    kind: usize,
    z_centre: f64,
    psi: f64,
    /// Silhouette centre, pixels.
    c: DVec2,
    /// Slide direction, unit, pixels.
    dir: DVec2,
    /// Slide length beyond which the occluder misses the target, pixels.
    sigma0: f64,
}

impl<'a> Targeting<'a, '_> {
    fn kind(&self, k: usize) -> &'a OccluderKind {
        &self.composer.occluders[k]
    }

    /// Camera-frame pose of an occluder whose centre projects to `px` at depth `z_centre`.
    fn occluder_pose(&self, px: DVec2, z_centre: f64, psi: f64) -> Pose {
        let t = self.camera.back_project(px.x, px.y, z_centre);
        Pose::new(DMat3::from_rotation_z(psi), t)
    }

    /// The projected convex silhouette of occluder `kind` at `pose` (camera frame); `None` if
    /// any vertex is behind the camera.
    fn polygon(&self, kind: usize, pose: &Pose) -> Option<Polygon> {
        let pts = self
            .kind(kind)
            .hull
            .points
            .iter()
            .map(|p| self.camera.project(pose.apply(*p)))
            .collect::<Option<Vec<_>>>()?;
        Some(Polygon::new(hull2d(pts)))
    }

    /// Visible target pixels the occluder would hide.
    fn cover(&self, kind: usize, pose: &Pose, visible: &[DVec2]) -> usize {
        match self.polygon(kind, pose) {
            Some(poly) => visible.iter().filter(|p| poly.contains(**p)).count(),
            None => visible.len(),
        }
    }

    /// Whether an occluder at camera-frame `pose` comes too close to anything placed.
    fn collides(&self, kind: usize, pose: &Pose, cam_w2c: &Pose, occ: &[Obstacle<'a>]) -> bool {
        let k = self.kind(kind);
        let w = cam_w2c.inverse().compose(pose);
        let q = DQuat::from_mat3(&w.r);
        let me = Obstacle {
            shape: &k.hull.shape,
            pose: parry_pose(q, w.t),
            centre: w.apply(k.hull.centre),
            radius: k.hull.radius,
        };
        if self
            .obstacles
            .iter()
            .chain(occ.iter())
            .any(|o| me.too_close(o, CLEARANCE_M))
        {
            return true;
        }
        if !self.composer.supports.is_empty() {
            // The support plane: a thin box just below z = 0 (an occluder must not dip into it).
            let floor = Obstacle {
                shape: &self.composer.floor,
                pose: parry_pose(DQuat::IDENTITY, DVec3::new(0.0, 0.0, -0.005)),
                centre: DVec3::new(0.0, 0.0, -0.005),
                radius: f64::MAX / 4.0,
            };
            if me.too_close(&floor, CLEARANCE_M) {
                return true;
            }
        }
        false
    }

    fn placed_occluder(&self, kind: usize, pose: Pose) -> Placed {
        Placed {
            mesh_index: self.composer.first_occluder() + kind,
            pose,
            role: Role::Occluder,
            obj_id: None,
        }
    }

    fn obstacle_of(&self, kind: usize, pose: &Pose, cam_w2c: &Pose) -> Obstacle<'a> {
        let k = self.kind(kind);
        let w = cam_w2c.inverse().compose(pose);
        Obstacle {
            shape: &k.hull.shape,
            pose: parry_pose(DQuat::from_mat3(&w.r), w.t),
            centre: w.apply(k.hull.centre),
            radius: k.hull.radius,
        }
    }

    /// Camera-frame hull points of annotated instance `i`.
    fn target_points(&self, base: &[Placed], i: usize) -> Vec<DVec3> {
        let p = &base[i];
        let body = self
            .composer
            .body(p.mesh_index)
            .expect("annotated instances are bodies");
        body.hull.points.iter().map(|x| p.pose.apply(*x)).collect()
    }

    /// Places the extra (non-targeting) occluders away from the seeded target's projection.
    fn extra_occluders(
        &self,
        count: usize,
        base: &[Placed],
        target: usize,
        cam_w2c: &Pose,
        rng: &mut ChaCha8Rng,
        (occ, occ_obst): (&mut Vec<Placed>, &mut Vec<Obstacle<'a>>),
    ) {
        let pts = self.target_points(base, target);
        let z_min = pts.iter().map(|p| p.z).fold(f64::MAX, f64::min);
        let tbox = pts.iter().filter_map(|p| self.camera.project(*p)).fold(
            None,
            |acc: Option<(DVec2, DVec2)>, p| {
                Some(acc.map_or((p, p), |(a, b)| (a.min(p), b.max(p))))
            },
        );
        let Some((tmin, tmax)) = tbox else { return };
        let (tmin, tmax) = (tmin - 2.0, tmax + 2.0);
        let small = super::meshes::OCCLUDER_SIZES.min(4);
        for _ in 0..count {
            for _ in 0..20 {
                let shape = rng.random_range(0..2usize);
                let kind = shape * super::meshes::OCCLUDER_SIZES + rng.random_range(0..small);
                let th = self.kind(kind).thickness_m;
                let z_hi = z_min - GAP_M - th;
                if z_hi <= NEAR_M {
                    break;
                }
                let z = NEAR_M + rng.random::<f64>() * (z_hi - NEAR_M) + th / 2.0;
                let px = DVec2::new(
                    rng.random::<f64>() * self.camera.width as f64,
                    rng.random::<f64>() * self.camera.height as f64,
                );
                let pose = self.occluder_pose(px, z, rng.random::<f64>() * std::f64::consts::TAU);
                let Some(poly) = self.polygon(kind, &pose) else {
                    continue;
                };
                let overlaps = poly.min.x <= tmax.x
                    && poly.max.x >= tmin.x
                    && poly.min.y <= tmax.y
                    && poly.max.y >= tmin.y;
                if overlaps || self.collides(kind, &pose, cam_w2c, occ_obst) {
                    continue;
                }
                occ_obst.push(self.obstacle_of(kind, &pose, cam_w2c));
                occ.push(self.placed_occluder(kind, pose));
                break;
            }
        }
    }

    /// Renders the whole scene and returns the visibility of the instances in `sil_scene`.
    fn measure(
        &self,
        scene: &ComposedScene,
        sil_scene: &RenderScene,
        sils: &[Silhouette],
        renderer: &mut dyn Renderer,
    ) -> Result<Vec<InstanceVisibility>, ComposeError> {
        let mut full = scene.render_scene(self.camera);
        full.normals = false;
        let frame = renderer.render(&full)?;
        let opts = VisibilityOptions {
            surface_samples: 0,
            ..VisibilityOptions::default()
        };
        Ok(compute_visibility(
            sil_scene,
            &[],
            &frame,
            sils,
            &frame.depth,
            &opts,
        )?)
    }

    /// Draws a slide geometry for the target (camera-frame hull points `pts`, visible pixels).
    fn geometry(&self, pts: &[DVec3], visible: &[DVec2], rng: &mut ChaCha8Rng) -> Option<Geometry> {
        let c = visible.iter().copied().sum::<DVec2>() / visible.len().max(1) as f64;
        let r = visible.iter().map(|p| p.distance(c)).fold(0.0, f64::max) + 1.5;
        let needed_px = 2.0 * r + 2.0;
        let z_min = pts.iter().map(|p| p.z).fold(f64::MAX, f64::min);
        let f_min = self.camera.fx.min(self.camera.fy);
        let f_max = self.camera.fx.max(self.camera.fy);
        let shape = rng.random_range(0..2usize);
        let n = super::meshes::OCCLUDER_SIZES;
        // Feasible sizes: big enough at a depth between NEAR_M and the target's front.
        let feasible: Vec<(usize, f64, f64)> = (0..n)
            .filter_map(|s| {
                let kind = shape * n + s;
                let k = self.kind(kind);
                let z_hi = (k.side_m * f_min / needed_px - k.thickness_m)
                    .min(z_min - GAP_M - k.thickness_m);
                let z_lo = NEAR_M.max(0.3 * z_min);
                (z_hi > z_lo).then_some((kind, z_lo, z_hi))
            })
            .take(2)
            .collect();
        if feasible.is_empty() {
            return None;
        }
        let (kind, z_lo, z_hi) = feasible[rng.random_range(0..feasible.len())];
        let lo = z_lo.max(0.6 * z_hi);
        let z_front = lo + rng.random::<f64>() * (z_hi - lo);
        let k = self.kind(kind);
        let theta = rng.random::<f64>() * std::f64::consts::TAU;
        let s_px = k.side_m * f_max / z_front * std::f64::consts::SQRT_2;
        Some(Geometry {
            kind,
            z_centre: z_front + k.thickness_m / 2.0,
            psi: rng.random::<f64>() * std::f64::consts::TAU,
            c,
            dir: DVec2::new(theta.cos(), theta.sin()),
            sigma0: r + s_px / 2.0 + 2.0,
        })
    }

    /// The slide position whose predicted cover is nearest `want`, with that cover.
    fn bisect(&self, g: &Geometry, visible: &[DVec2], want: i64) -> (Pose, i64) {
        let pose_at = |s: f64| self.occluder_pose(g.c + g.dir * s, g.z_centre, g.psi);
        let cover_at = |s: f64| self.cover(g.kind, &pose_at(s), visible) as i64;
        let (mut lo, mut hi) = (0.0, g.sigma0);
        let (mut c_lo, mut c_hi) = (cover_at(lo), cover_at(hi));
        if c_lo <= want {
            return (pose_at(lo), c_lo);
        }
        if c_hi >= want {
            return (pose_at(hi), c_hi);
        }
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            let c = cover_at(mid);
            if c >= want {
                lo = mid;
                c_lo = c;
            } else {
                hi = mid;
                c_hi = c;
            }
            if hi - lo < 1e-3 {
                break;
            }
        }
        if (c_lo - want).abs() <= (want - c_hi).abs() {
            (pose_at(lo), c_lo)
        } else {
            (pose_at(hi), c_hi)
        }
    }

    /// Runs targeting: fills `scene.placed` (annotated and distractors from `base`, occluders,
    /// `support`) and returns the outcome.
    pub(super) fn run(
        &mut self,
        scene: &mut ComposedScene,
        base: Vec<Placed>,
        support: Vec<Placed>,
        seeded: usize,
        renderer: &mut dyn Renderer,
        rng: &mut ChaCha8Rng,
    ) -> Result<TargetOutcome, ComposeError> {
        let range = self.range;
        let max_renders = self.spec.max_renders;
        let cam_w2c = scene.cam_w2c;
        let n_occ = rng
            .random_range(self.spec.occluders[0]..=self.spec.occluders[1])
            .max(1);
        let mut occ: Vec<Placed> = Vec::new();
        let mut occ_obst: Vec<Obstacle<'a>> = Vec::new();
        self.extra_occluders(
            n_occ - 1,
            &base,
            seeded,
            &cam_w2c,
            rng,
            (&mut occ, &mut occ_obst),
        );
        let assemble = |scene: &mut ComposedScene, extra: Option<&Placed>| {
            scene.placed = base.clone();
            scene.placed.extend(occ.iter().cloned());
            scene.placed.extend(extra.cloned());
            scene.placed.extend(support.iter().cloned());
        };
        assemble(scene, None);
        // One silhouette pass for the annotated instances (their ids are index + 1).
        let mut sil_scene = scene.render_scene(self.camera);
        sil_scene.objects.truncate(self.annotated);
        sil_scene.normals = false;
        let sils = renderer.render_silhouettes(&sil_scene, 3)?;
        let vis = self.measure(scene, &sil_scene, &sils, renderer)?;
        let mut renders = 1usize;
        let order = (0..self.annotated).map(|i| (seeded + i) % self.annotated);
        let mut target = None;
        for t in order {
            let g = &vis[t].gt_info;
            if g.px_count_all > 0 && g.visib_fract >= range[0] {
                target = Some(t);
                break;
            }
        }
        let Some(t) = target else {
            return Err(ComposeError::TargetNotReached {
                range,
                renders,
                last: Some(vis[seeded].gt_info.visib_fract),
            });
        };
        let outcome = |v: f64, renders: usize| TargetOutcome {
            gt_id: t,
            visib_range: range,
            visib_fract: v,
            renders,
        };
        let v0 = vis[t].gt_info.visib_fract;
        if in_range(range, v0) {
            return Ok(outcome(v0, renders));
        }
        // Only the target's silhouette is needed from now on.
        let mut t_scene = sil_scene.clone();
        t_scene.objects = vec![sil_scene.objects[t]];
        let t_sils = vec![sils[t].clone()];
        let mask = &vis[t].mask_visib;
        let visible: Vec<DVec2> = mask
            .enumerate_pixels()
            .filter(|(_, _, p)| p.0[0] > 0)
            .map(|(u, v, _)| DVec2::new(u as f64, v as f64))
            .collect();
        let n_visible = visible.len() as i64;
        let all = vis[t].gt_info.px_count_all as f64;
        let goal = 0.5 * (range[0] + range[1].min(1.0));
        let desired = (n_visible - (goal * all).round() as i64).max(0);
        let pts = self.target_points(&base, t);
        let mut last = v0;
        for _ in 0..GEOMETRIES {
            let Some(mut g) = self.geometry(&pts, &visible, rng) else {
                break;
            };
            // Collision-free slide: move the occluder towards the camera until it is clear.
            let mut found = None;
            for _ in 0..6 {
                let (pose, pred) = self.bisect(&g, &visible, desired);
                if !self.collides(g.kind, &pose, &cam_w2c, &occ_obst) {
                    found = Some((pose, pred));
                    break;
                }
                let th = self.kind(g.kind).thickness_m;
                let z_front = (g.z_centre - th / 2.0) * 0.75;
                if z_front < NEAR_M {
                    break;
                }
                g.z_centre = z_front + th / 2.0;
                g.sigma0 /= 0.75;
            }
            let Some((mut pose, mut pred)) = found else {
                continue;
            };
            let mut want = desired;
            loop {
                if renders >= max_renders {
                    return Err(ComposeError::TargetNotReached {
                        range,
                        renders,
                        last: Some(last),
                    });
                }
                let p = self.placed_occluder(g.kind, pose);
                assemble(scene, Some(&p));
                let v = self.measure(scene, &t_scene, &t_sils, renderer)?;
                renders += 1;
                last = v[0].gt_info.visib_fract;
                if in_range(range, last) {
                    // `scene.placed` already holds this occluder after the others.
                    return Ok(outcome(last, renders));
                }
                // Correct the prediction by what the render showed, and slide again.
                let actual = n_visible - v[0].gt_info.px_count_visib as i64;
                want += desired - actual;
                let (p2, pred2) = self.bisect(&g, &visible, want);
                if p2 == pose || pred2 == pred || self.collides(g.kind, &p2, &cam_w2c, &occ_obst) {
                    break;
                }
                pose = p2;
                pred = pred2;
            }
        }
        assemble(scene, None);
        Err(ComposeError::TargetNotReached {
            range,
            renders,
            last: Some(last),
        })
    }
}
