//! Per-object model data loaded once per run: a pool of surface points with normals and
//! colours (the model encoder's input, docs/estimator.md §2.6), loss points, diameter and the
//! symmetric flag.
//!
//! Colours come from the mesh's vertex colours or its texture (at the nearest vertex's uv),
//! else a neutral grey. All positions are metres in the model frame (not re-centred: the BOP
//! GT poses refer to that frame). This module reads the models folder only and never writes.

use std::collections::BTreeMap;

use glam::{DMat3, Vec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::dataset::bop::Dataset;
use crate::dataset::mesh::Mesh;
use crate::dataset::model::BOP_MAX_SYM_DISC_STEP;
use crate::dataset::pose::Pose;
use crate::dataset::Symmetries;
use crate::geometry::KnnIndex;

use super::SampleError;

/// How many surface points the pool holds per requested model point: each sample draws its M
/// points from the pool without replacement, so training sees different subsets.
pub const POOL_FACTOR: usize = 4;

/// Grey used for models with neither vertex colours nor a texture.
pub const GREY: [f32; 3] = [0.5, 0.5, 0.5];

/// One object's cached data.
#[derive(Debug, Clone)]
pub struct CachedModel {
    /// BOP object id.
    pub obj_id: u32,
    /// Surface sample positions (metres, model frame), `POOL_FACTOR · M` of them.
    pub points: Vec<Vec3>,
    /// Their unit normals.
    pub normals: Vec<Vec3>,
    /// Their RGB in [0, 1].
    pub colours: Vec<[f32; 3]>,
    /// The K loss points x_k (metres, model frame): a seeded random subset of the vertices.
    pub loss_points: Vec<Vec3>,
    /// Diameter in metres (models_info, else the mesh's).
    pub diameter: f64,
    /// True for objects listed as symmetric in dataset_info.json or with symmetries in
    /// models_info.json.
    pub symmetric: bool,
    /// The symmetry set of models_info.json for training and symmetric errors, identity first
    /// ([`training_set`]); empty without symmetries.
    pub symmetries: std::sync::Arc<Vec<Pose>>,
}

/// The cached models of a run, by obj_id.
#[derive(Debug, Clone)]
pub struct ModelCache {
    /// Model points M drawn per sample.
    pub m_points: usize,
    /// Loss points K per object (M / 2, at least 1: 500 for the paper's M = 1000).
    pub k_points: usize,
    models: BTreeMap<u32, CachedModel>,
}

fn mix(seed: u64, obj_id: u32) -> u64 {
    seed ^ (obj_id as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

fn colours_of(mesh: &Mesh, points: &[Vec3]) -> Result<Vec<[f32; 3]>, SampleError> {
    let has_tex = mesh.texture.is_some() && mesh.uvs.is_some();
    if mesh.colors.is_none() && !has_tex {
        return Ok(vec![GREY; points.len()]);
    }
    let index = KnnIndex::new("model vertices", &mesh.positions)?;
    Ok(points
        .iter()
        .map(|&p| {
            let (i, _) = index.nearest(p);
            if let Some(c) = &mesh.colors {
                let c = c[i];
                [
                    c[0] as f32 / 255.0,
                    c[1] as f32 / 255.0,
                    c[2] as f32 / 255.0,
                ]
            } else if let (Some(uv), Some(tex)) = (&mesh.uvs, &mesh.texture) {
                let (w, h) = tex.dimensions();
                let x = (uv[i].x.clamp(0.0, 1.0) * (w - 1) as f32).round() as u32;
                let y = ((1.0 - uv[i].y.clamp(0.0, 1.0)) * (h - 1) as f32).round() as u32;
                let c = tex.get_pixel(x, y).0;
                [
                    c[0] as f32 / 255.0,
                    c[1] as f32 / 255.0,
                    c[2] as f32 / 255.0,
                ]
            } else {
                GREY
            }
        })
        .collect())
}

impl CachedModel {
    /// Builds the cache entry of one mesh (metres): `pool` surface samples, `k` loss points.
    pub fn from_mesh(
        obj_id: u32,
        mesh: &Mesh,
        pool: usize,
        k: usize,
        diameter: Option<f64>,
        symmetric: bool,
        seed: u64,
    ) -> Result<Self, SampleError> {
        let samples = mesh.sample_surface(pool, mix(seed, obj_id));
        if samples.is_empty() || mesh.positions.is_empty() {
            return Err(SampleError::EmptyModel { obj_id });
        }
        let points: Vec<Vec3> = samples.iter().map(|s| s.p).collect();
        let normals: Vec<Vec3> = samples.iter().map(|s| s.n).collect();
        let colours = colours_of(mesh, &points)?;
        let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, obj_id) ^ 0x1055);
        let nv = mesh.positions.len();
        let loss_points: Vec<Vec3> = if nv >= k {
            let mut idx = rand::seq::index::sample(&mut rng, nv, k).into_vec();
            idx.sort_unstable();
            idx.into_iter().map(|i| mesh.positions[i]).collect()
        } else {
            (0..k).map(|i| mesh.positions[i % nv]).collect()
        };
        Ok(Self {
            obj_id,
            points,
            normals,
            colours,
            loss_points,
            diameter: diameter.unwrap_or_else(|| mesh.diameter() as f64),
            symmetric,
            symmetries: std::sync::Arc::new(Vec::new()),
        })
    }
}

impl ModelCache {
    /// Loads `models/obj_{id:06}.ply` (mm) of every object in `obj_ids` and samples
    /// `POOL_FACTOR · m_points` surface points and K = m_points / 2 loss points each, from
    /// `seed`. Errors name the mesh file.
    pub fn load(
        ds: &Dataset,
        obj_ids: &[u32],
        m_points: usize,
        seed: u64,
    ) -> Result<Self, SampleError> {
        let k = (m_points / 2).max(1);
        let symmetric_ids = ds
            .dataset_info()
            .map(|d| d.symmetric_ids())
            .unwrap_or_default();
        let mut models = BTreeMap::new();
        for &obj_id in obj_ids {
            let path = ds.model_path(obj_id);
            let mesh = Mesh::load(&path, 1e-3)?;
            let info = ds.models_info().and_then(|mi| mi.get(&obj_id));
            let diameter = info.map(|i| i.diameter * 1e-3);
            let sym = ds.info_symmetries(obj_id).unwrap_or_default();
            let symmetric = symmetric_ids.contains(&obj_id) || !sym.is_empty();
            let mut m = CachedModel::from_mesh(
                obj_id,
                &mesh,
                POOL_FACTOR * m_points.max(1),
                k,
                diameter,
                symmetric,
                seed,
            )?;
            m.symmetries = std::sync::Arc::new(training_set(&sym));
            models.insert(obj_id, m);
        }
        Ok(Self {
            m_points,
            k_points: k,
            models,
        })
    }

    /// A cache from already built entries (tests, generated objects).
    pub fn from_models(m_points: usize, k_points: usize, models: Vec<CachedModel>) -> Self {
        Self {
            m_points,
            k_points,
            models: models.into_iter().map(|m| (m.obj_id, m)).collect(),
        }
    }

    /// The entry of `obj_id`.
    pub fn get(&self, obj_id: u32) -> Option<&CachedModel> {
        self.models.get(&obj_id)
    }

    /// The cached obj_ids, ascending.
    pub fn obj_ids(&self) -> Vec<u32> {
        self.models.keys().copied().collect()
    }
}

/// The symmetry set used for training and for symmetric rotation errors: identity first, then
/// the discrete and discretised continuous symmetries at the BOP toolkit's default step
/// (315 rotations per continuous axis, 1.14° apart). Empty for an object without symmetries.
pub fn training_set(sym: &Symmetries) -> Vec<Pose> {
    if sym.is_empty() {
        return Vec::new();
    }
    let mut set = sym.transformations(BOP_MAX_SYM_DISC_STEP);
    // `transformations` puts the identity first (step 0 of the identity's composition).
    if let Some(i) = set.iter().position(is_identity) {
        set.swap(0, i);
    } else {
        set.insert(0, Pose::IDENTITY);
    }
    set
}

/// Whether `p` is the identity (to 1e-9).
pub fn is_identity(p: &Pose) -> bool {
    (p.r - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .all(|v| v.abs() < 1e-9)
        && p.t.length() < 1e-9
}
