//! The `[compose]` configuration: what a composed frame may contain (placement, counts, camera
//! shell, lighting, background, occlusion targeting), as plain serde structs with tabletop
//! defaults and a `validate` whose errors name the TOML key path.
//!
//! Lengths are metres, angles in degrees (they are read from TOML by people); this module never
//! samples anything and never converts units beyond documenting them.

use super::ComposeError;
use serde::{Deserialize, Serialize};

/// The `[compose]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ComposeConfig {
    /// Where objects go (`[compose.placement] mode = "table" | "bin" | "free"`).
    pub placement: Placement,
    /// Annotated dataset objects per frame, inclusive range.
    pub instances: [usize; 2],
    /// Unannotated primitive distractors per frame, inclusive range.
    pub distractors: [usize; 2],
    /// Camera poses on a spherical shell around a point of interest.
    pub camera: CameraShell,
    /// Light ranges.
    pub lighting: LightingRanges,
    /// Support plane look and background colour.
    pub background: BackgroundSpec,
    /// Occlusion targeting (`None`: no occluders; a frame asked for a visible-fraction range then
    /// uses [`OcclusionSpec::default`]).
    pub occlusion: Option<OcclusionSpec>,
}

impl Default for ComposeConfig {
    fn default() -> Self {
        Self {
            placement: Placement::default(),
            instances: [3, 6],
            distractors: [0, 3],
            camera: CameraShell::default(),
            lighting: LightingRanges::default(),
            background: BackgroundSpec::default(),
            occlusion: None,
        }
    }
}

/// Where objects are placed. World frame: support plane at z = 0, z up, origin at its centre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum Placement {
    /// Resting on a table; object centres within `extent_m` (x, y) around the origin.
    Table {
        /// Side lengths of the placement area, metres.
        extent_m: [f64; 2],
    },
    /// Resting on the floor of a box-shaped bin with walls.
    Bin {
        /// Inner side lengths of the floor, metres.
        inner_m: [f64; 2],
        /// Height of the walls, metres.
        wall_height_m: f64,
    },
    /// Free-floating, uniformly random orientation, centres in an axis-aligned box whose base is
    /// centred on the origin (z from 0 to `box_m[2]`); no support plane.
    Free {
        /// Side lengths of the box, metres.
        box_m: [f64; 3],
    },
}

impl Default for Placement {
    fn default() -> Self {
        Placement::Table {
            extent_m: [0.5, 0.4],
        }
    }
}

/// The camera shell, angles in degrees. Elevation is above the support plane (90 = straight
/// down), azimuth about world z, roll about the optical axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraShell {
    /// Distance from the point of interest, metres.
    pub distance_m: [f64; 2],
    /// Elevation, degrees, within [−90, 90].
    pub elevation_deg: [f64; 2],
    /// Azimuth, degrees.
    pub azimuth_deg: [f64; 2],
    /// In-plane roll, degrees.
    pub roll_deg: [f64; 2],
    /// The look-at point moves by up to this much along each world axis, metres.
    pub look_at_jitter_m: f64,
}

impl Default for CameraShell {
    fn default() -> Self {
        Self {
            distance_m: [0.6, 1.0],
            elevation_deg: [30.0, 80.0],
            azimuth_deg: [0.0, 360.0],
            roll_deg: [-15.0, 15.0],
            look_at_jitter_m: 0.03,
        }
    }
}

/// Lighting ranges. Point lights sit on a shell around the point of interest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LightingRanges {
    /// Number of point lights, inclusive, at most [`crate::render::MAX_LIGHTS`].
    pub lights: [usize; 2],
    /// Distance of a light from the point of interest, metres.
    pub distance_m: [f64; 2],
    /// Elevation of a light, degrees.
    pub elevation_deg: [f64; 2],
    /// Intensity of a light (scale of its colour).
    pub intensity: [f64; 2],
    /// Each colour channel is `1 − U(0, colour_jitter)`, in [0, 1].
    pub colour_jitter: f64,
    /// Grey ambient level (linear).
    pub ambient: [f64; 2],
    /// Specular strength.
    pub specular: [f64; 2],
    /// Blinn-Phong exponent.
    pub shininess: [f64; 2],
}

impl Default for LightingRanges {
    fn default() -> Self {
        Self {
            lights: [1, 3],
            distance_m: [1.0, 2.5],
            elevation_deg: [30.0, 90.0],
            intensity: [0.3, 0.9],
            colour_jitter: 0.2,
            ambient: [0.1, 0.35],
            specular: [0.0, 0.5],
            shininess: [8.0, 64.0],
        }
    }
}

/// How the support plane looks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SupportStyle {
    /// One colour per variant, from `support_colour`.
    Plain,
    /// A procedural texture (checker cells of two colours with value noise), tiled.
    Texture,
}

/// Support plane and background.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BackgroundSpec {
    /// Plain or textured support plane (and bin).
    pub style: SupportStyle,
    /// Colour range of the support plane, 8-bit sRGB, `[min, max]` per channel.
    pub support_colour: [[u8; 3]; 2],
    /// How many support-plane meshes are prepared per run (each frame picks one).
    pub variants: usize,
    /// Side of one texture tile on the plane, metres.
    pub tile_m: f64,
    /// Background colour range (where nothing is seen), 8-bit sRGB, `[min, max]` per channel.
    pub colour: [[u8; 3]; 2],
}

impl Default for BackgroundSpec {
    fn default() -> Self {
        Self {
            style: SupportStyle::Texture,
            support_colour: [[60, 50, 40], [220, 210, 200]],
            variants: 4,
            tile_m: 0.25,
            colour: [[0, 0, 0], [80, 80, 80]],
        }
    }
}

/// Occlusion targeting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OcclusionSpec {
    /// Visible-fraction bins `[lo, hi)` the job draws frames for (a `hi` ≥ 1 includes 1).
    pub bins: Vec<[f64; 2]>,
    /// Full-scene renders allowed per frame.
    pub max_renders: usize,
    /// Occluders per frame, inclusive (one is the targeting occluder when a range is asked).
    pub occluders: [usize; 2],
}

impl Default for OcclusionSpec {
    fn default() -> Self {
        Self {
            bins: (0..10)
                .map(|i| [i as f64 / 10.0, (i + 1) as f64 / 10.0])
                .collect(),
            max_renders: 10,
            occluders: [1, 2],
        }
    }
}

fn err(key: &str, msg: String) -> ComposeError {
    ComposeError::Config {
        key: key.to_string(),
        reason: msg,
    }
}

fn range_f(key: &str, r: [f64; 2], lo: f64, hi: f64) -> Result<(), ComposeError> {
    if !(r[0].is_finite() && r[1].is_finite()) {
        return Err(err(key, format!("{r:?} must be finite")));
    }
    if r[0] > r[1] {
        return Err(err(key, format!("min {} > max {}", r[0], r[1])));
    }
    if r[0] < lo || r[1] > hi {
        return Err(err(key, format!("{r:?} must lie within [{lo}, {hi}]")));
    }
    Ok(())
}

fn range_u(key: &str, r: [usize; 2], max: usize) -> Result<(), ComposeError> {
    if r[0] > r[1] {
        return Err(err(key, format!("min {} > max {}", r[0], r[1])));
    }
    if r[1] > max {
        return Err(err(key, format!("max {} exceeds {max}", r[1])));
    }
    Ok(())
}

fn positive(key: &str, v: f64) -> Result<(), ComposeError> {
    if !(v.is_finite() && v > 0.0) {
        return Err(err(key, format!("{v} must be finite and > 0")));
    }
    Ok(())
}

/// Most annotated instances or distractors a frame may ask for.
pub const MAX_OBJECTS: usize = 64;

impl ComposeConfig {
    /// Checks every field; the error names the key path ("compose.camera.distance_m: …").
    pub fn validate(&self) -> Result<(), ComposeError> {
        self.placement.validate()?;
        range_u("compose.instances", self.instances, MAX_OBJECTS)?;
        if self.instances[1] == 0 {
            return Err(err("compose.instances", "max must be ≥ 1".into()));
        }
        range_u("compose.distractors", self.distractors, MAX_OBJECTS)?;
        self.camera.validate()?;
        self.lighting.validate()?;
        self.background.validate()?;
        if let Some(o) = &self.occlusion {
            o.validate()?;
        }
        Ok(())
    }
}

impl Placement {
    /// Checks the placement table; errors name `compose.placement.<key>`.
    pub fn validate(&self) -> Result<(), ComposeError> {
        match self {
            Placement::Table { extent_m } => {
                positive("compose.placement.extent_m", extent_m[0])?;
                positive("compose.placement.extent_m", extent_m[1])
            }
            Placement::Bin {
                inner_m,
                wall_height_m,
            } => {
                positive("compose.placement.inner_m", inner_m[0])?;
                positive("compose.placement.inner_m", inner_m[1])?;
                positive("compose.placement.wall_height_m", *wall_height_m)
            }
            Placement::Free { box_m } => {
                for v in box_m {
                    positive("compose.placement.box_m", *v)?;
                }
                Ok(())
            }
        }
    }
}

impl CameraShell {
    /// Checks the shell; errors name `compose.camera.<key>`.
    pub fn validate(&self) -> Result<(), ComposeError> {
        range_f("compose.camera.distance_m", self.distance_m, 0.0, 1e3)?;
        if self.distance_m[0] <= 0.0 {
            return Err(err(
                "compose.camera.distance_m",
                format!("min {} must be > 0", self.distance_m[0]),
            ));
        }
        range_f(
            "compose.camera.elevation_deg",
            self.elevation_deg,
            -90.0,
            90.0,
        )?;
        range_f(
            "compose.camera.azimuth_deg",
            self.azimuth_deg,
            -720.0,
            720.0,
        )?;
        range_f("compose.camera.roll_deg", self.roll_deg, -360.0, 360.0)?;
        if !(self.look_at_jitter_m.is_finite() && self.look_at_jitter_m >= 0.0) {
            return Err(err(
                "compose.camera.look_at_jitter_m",
                format!("{} must be finite and ≥ 0", self.look_at_jitter_m),
            ));
        }
        Ok(())
    }
}

impl LightingRanges {
    /// Checks the ranges; errors name `compose.lighting.<key>`.
    pub fn validate(&self) -> Result<(), ComposeError> {
        range_u(
            "compose.lighting.lights",
            self.lights,
            crate::render::MAX_LIGHTS,
        )?;
        range_f("compose.lighting.distance_m", self.distance_m, 1e-3, 1e3)?;
        range_f(
            "compose.lighting.elevation_deg",
            self.elevation_deg,
            -90.0,
            90.0,
        )?;
        range_f("compose.lighting.intensity", self.intensity, 0.0, 1e3)?;
        range_f(
            "compose.lighting.colour_jitter",
            [self.colour_jitter, self.colour_jitter],
            0.0,
            1.0,
        )?;
        range_f("compose.lighting.ambient", self.ambient, 0.0, 10.0)?;
        range_f("compose.lighting.specular", self.specular, 0.0, 10.0)?;
        range_f("compose.lighting.shininess", self.shininess, 1.0, 1e4)
    }
}

impl BackgroundSpec {
    /// Checks the spec; errors name `compose.background.<key>`.
    pub fn validate(&self) -> Result<(), ComposeError> {
        for (key, c) in [
            ("compose.background.support_colour", self.support_colour),
            ("compose.background.colour", self.colour),
        ] {
            if (0..3).any(|i| c[0][i] > c[1][i]) {
                return Err(err(key, format!("min {:?} > max {:?}", c[0], c[1])));
            }
        }
        if self.variants == 0 || self.variants > 64 {
            return Err(err(
                "compose.background.variants",
                format!("{} must be within 1..=64", self.variants),
            ));
        }
        positive("compose.background.tile_m", self.tile_m)
    }
}

impl OcclusionSpec {
    /// Checks the spec; errors name `compose.occlusion.<key>`.
    pub fn validate(&self) -> Result<(), ComposeError> {
        if self.bins.is_empty() {
            return Err(err(
                "compose.occlusion.bins",
                "is empty: give at least one [lo, hi] visible-fraction bin, or leave out \
                 [compose.occlusion]"
                    .into(),
            ));
        }
        for (i, b) in self.bins.iter().enumerate() {
            let key = format!("compose.occlusion.bins[{i}]");
            range_f(&key, *b, 0.0, 1.0 + 1e-9)?;
            if b[0] >= b[1] {
                return Err(err(&key, format!("lo {} must be < hi {}", b[0], b[1])));
            }
        }
        if self.max_renders == 0 || self.max_renders > 1000 {
            return Err(err(
                "compose.occlusion.max_renders",
                format!("{} must be within 1..=1000", self.max_renders),
            ));
        }
        range_u("compose.occlusion.occluders", self.occluders, 16)?;
        if self.occluders[1] == 0 {
            return Err(err(
                "compose.occlusion.occluders",
                "max must be ≥ 1 (one occluder does the targeting)".into(),
            ));
        }
        Ok(())
    }
}
