//! Object models: a mesh with its obj_id, diameter, symmetries and the point sets that metrics use.
//!
//! Everything here is in metres. The symmetry discretisation follows the BOP toolkit's
//! `misc.get_symmetry_transformations` exactly (see [`Symmetries::transformations_bop`]), with a
//! variant that also contains the identity of each continuous symmetry
//! ([`Symmetries::transformations`]).

use glam::{DMat3, DVec3, Vec3};

use crate::mesh::Mesh;
use crate::pose::Pose;

/// A continuous rotational symmetry: rotation by any angle about `axis` through `offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousSymmetry {
    /// Unit axis in the model frame.
    pub axis: DVec3,
    /// A point on the axis, metres.
    pub offset: DVec3,
}

/// The symmetries of an object, as in BOP `models_info.json` but in metres.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Symmetries {
    /// Discrete symmetry transforms (the identity is implied, not listed).
    pub discrete: Vec<Pose>,
    /// Continuous symmetries.
    pub continuous: Vec<ContinuousSymmetry>,
}

/// The BOP toolkit's default `max_sym_disc_step` (fraction of the diameter).
pub const BOP_MAX_SYM_DISC_STEP: f64 = 0.01;

impl Symmetries {
    /// True when the object has no symmetry.
    pub fn is_empty(&self) -> bool {
        self.discrete.is_empty() && self.continuous.is_empty()
    }

    /// The symmetry set 𝒮 exactly as the BOP toolkit builds it (`misc.get_symmetry_transformations`):
    /// the identity and the discrete symmetries, each composed with the continuous symmetries
    /// discretised into `n = ⌈π / max_sym_disc_step⌉` rotations by `i · 2π / n` for
    /// **i = 0 … n − 1** (the toolkit's `range(0, n)`, so the set contains the identity). With
    /// the default step 0.01 that is 315 rotations per continuous symmetry, about 1.143° apart.
    ///
    /// The toolkit's first public version used `range(1, n)` (no identity); its commit
    /// 36e9ba1 "Fix missing identity in get_symmetry_transformations" (March 2022) made it
    /// `range(0, n)`, which every BOP evaluation since uses and which this follows.
    ///
    /// Several continuous symmetries are concatenated as in the toolkit (not composed).
    pub fn transformations_bop(&self, max_sym_disc_step: f64) -> Vec<Pose> {
        self.build(max_sym_disc_step, 0)
    }

    /// The pre-2022 toolkit set: like [`Symmetries::transformations_bop`] but with steps
    /// 1 … n − 1 only, so with a continuous symmetry the exact identity is missing. Kept to
    /// reproduce errors files written by toolkit versions before commit 36e9ba1.
    pub fn transformations_bop_pre2022(&self, max_sym_disc_step: f64) -> Vec<Pose> {
        self.build(max_sym_disc_step, 1)
    }

    /// The same set as [`Symmetries::transformations_bop`] (which contains the identity since
    /// the toolkit's 2022 fix); kept as the name callers used for "the set with the identity".
    pub fn transformations(&self, max_sym_disc_step: f64) -> Vec<Pose> {
        self.build(max_sym_disc_step, 0)
    }

    fn build(&self, step: f64, first: usize) -> Vec<Pose> {
        let mut disc = vec![Pose::IDENTITY];
        disc.extend(self.discrete.iter().copied());
        let mut cont = Vec::new();
        for c in &self.continuous {
            let n = (std::f64::consts::PI / step).ceil() as usize;
            let delta = 2.0 * std::f64::consts::PI / n as f64;
            for i in first..n {
                let r = DMat3::from_axis_angle(c.axis, i as f64 * delta);
                cont.push(Pose::new(r, c.offset - r * c.offset));
            }
        }
        if cont.is_empty() {
            return disc;
        }
        let mut out = Vec::with_capacity(disc.len() * cont.len());
        for d in &disc {
            for c in &cont {
                out.push(c.compose(d));
            }
        }
        out
    }
}

/// An object model: what a metric, a renderer or an estimator needs to know about one object.
#[derive(Debug, Clone)]
pub struct ObjectModel {
    /// BOP object id.
    pub obj_id: u32,
    /// The triangle mesh, metres.
    pub mesh: Mesh,
    /// Largest vertex-to-vertex distance, metres.
    pub diameter: f64,
    /// Symmetries.
    pub symmetries: Symmetries,
    /// The points over which ADD / ADD-S / MSSD are averaged, metres. For BOP models these are the
    /// mesh vertices; YCB-Video's toolbox uses the first 2620 lines of `points.xyz`.
    pub points: Vec<Vec3>,
}

impl ObjectModel {
    /// A model whose metric points are the mesh vertices.
    pub fn from_mesh(obj_id: u32, mesh: Mesh, diameter: f64, symmetries: Symmetries) -> Self {
        let points = mesh.positions.clone();
        Self {
            obj_id,
            mesh,
            diameter,
            symmetries,
            points,
        }
    }

    /// True when the model has any symmetry annotated.
    pub fn is_symmetric(&self) -> bool {
        !self.symmetries.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bop_discretisation_counts() {
        let s = Symmetries {
            discrete: vec![],
            continuous: vec![ContinuousSymmetry {
                axis: DVec3::Z,
                offset: DVec3::new(0.0, 0.0, 0.0),
            }],
        };
        let bop = s.transformations_bop(BOP_MAX_SYM_DISC_STEP);
        // ⌈π / 0.01⌉ = 315 steps of 2π / 315, the first one the identity (toolkit since 2022).
        assert_eq!(bop.len(), 315);
        assert_eq!(bop[0], Pose::IDENTITY);
        let step = 2.0 * std::f64::consts::PI / 315.0;
        assert!((crate::pose::geodesic_angle(&DMat3::IDENTITY, &bop[1].r) - step).abs() < 1e-12);
        let old = s.transformations_bop_pre2022(BOP_MAX_SYM_DISC_STEP);
        assert_eq!(old.len(), 314);
        assert!((crate::pose::geodesic_angle(&DMat3::IDENTITY, &old[0].r) - step).abs() < 1e-12);
        assert_eq!(s.transformations(BOP_MAX_SYM_DISC_STEP), bop);

        let mut flip = Pose::from_axis_angle(DVec3::X, std::f64::consts::PI);
        flip.t = DVec3::new(0.0, 0.0, 0.01);
        let s2 = Symmetries {
            discrete: vec![flip],
            continuous: s.continuous.clone(),
        };
        assert_eq!(s2.transformations_bop(0.01).len(), 2 * 315);
        let only_disc = Symmetries {
            discrete: vec![flip],
            continuous: vec![],
        };
        assert_eq!(
            only_disc.transformations_bop(0.01),
            vec![Pose::IDENTITY, flip]
        );
    }

    #[test]
    fn continuous_symmetry_fixes_the_axis() {
        let s = Symmetries {
            discrete: vec![],
            continuous: vec![ContinuousSymmetry {
                axis: DVec3::Y,
                offset: DVec3::new(0.02, 0.0, -0.01),
            }],
        };
        for t in s.transformations_bop(0.05) {
            let on_axis = DVec3::new(0.02, 0.7, -0.01);
            assert!((t.apply(on_axis) - on_axis).length() < 1e-12);
        }
    }
}
