//! Impossible parameter values of the noise models: what "impossible values are errors" means
//! for `[[sensor.depth]]`, `[[sensor.rgb]]` and the inline models of a study's noise sweeps.
//!
//! Every number must be finite; `level` must be ≥ 0 (0 switches a model off); standard
//! deviations, radii, thresholds and coefficients must be ≥ 0; a probability must lie in
//! [0, 1]; an angle limit in (0, π/2]; a baseline and a focal length must be > 0 where the
//! model divides by them. A signed offset (the Kinect v1 quadratic's minimum, the projector's
//! side) only needs to be finite.

use std::f64::consts::FRAC_PI_2;

use super::{DepthNoiseModel, RgbNoiseModel};

/// An impossible value in a noise model: the field (the TOML key) and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{field}`: {problem}")]
pub struct ParamError {
    /// The key inside the model's table (e.g. `sigma_m`).
    pub field: &'static str,
    /// What is wrong, with the value.
    pub problem: String,
}

fn err(field: &'static str, problem: String) -> Result<(), ParamError> {
    Err(ParamError { field, problem })
}

fn finite(field: &'static str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() {
        Ok(())
    } else {
        err(field, format!("must be a finite number, got {v}"))
    }
}

fn nonneg(field: &'static str, v: f64) -> Result<(), ParamError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        err(field, format!("must be ≥ 0, got {v}"))
    }
}

fn positive(field: &'static str, v: f64) -> Result<(), ParamError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        err(field, format!("must be > 0, got {v}"))
    }
}

fn within(field: &'static str, v: f64, lo: f64, hi: f64) -> Result<(), ParamError> {
    finite(field, v)?;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        err(field, format!("must lie in [{lo}, {hi}], got {v}"))
    }
}

fn angle_limit(field: &'static str, v: f64) -> Result<(), ParamError> {
    finite(field, v)?;
    if v > 0.0 && v <= FRAC_PI_2 + 1e-6 {
        Ok(())
    } else {
        err(field, format!("must lie in (0, π/2] radians, got {v}"))
    }
}

impl DepthNoiseModel {
    /// Checks every parameter (see the module documentation); the error names the key.
    /// Serde already rejects unknown keys; this rejects impossible values. The study calls it
    /// on every inline `[[noise.sweeps]] model = { ... }`.
    pub fn validate(&self) -> Result<(), ParamError> {
        let f = |v: f32| v as f64;
        match self {
            Self::Gaussian(m) => {
                nonneg("level", f(m.level))?;
                nonneg("sigma_m", f(m.sigma_m))
            }
            Self::Multiplicative(m) => {
                nonneg("level", f(m.level))?;
                nonneg("sigma_rel", f(m.sigma_rel))
            }
            Self::KinectV1(m) => {
                nonneg("level", f(m.level))?;
                nonneg("lateral_base_px", f(m.lateral_base_px))?;
                nonneg("lateral_angle_px", f(m.lateral_angle_px))?;
                nonneg("axial_base_m", f(m.axial_base_m))?;
                nonneg("axial_quadratic_per_m", f(m.axial_quadratic_per_m))?;
                finite("axial_offset_m", f(m.axial_offset_m))?;
                nonneg("axial_angle_m", f(m.axial_angle_m))?;
                angle_limit("theta_clamp_rad", f(m.theta_clamp_rad))
            }
            Self::DisparityQuantisation(m) => {
                nonneg("level", f(m.level))?;
                positive("baseline_m", m.baseline_m)?;
                if let Some(fp) = m.focal_px {
                    positive("focal_px", fp)?;
                }
                nonneg("subpixel_px", m.subpixel_px)?;
                nonneg("disparity_sigma_px", m.disparity_sigma_px)
            }
            Self::EdgeDropout(m) => {
                nonneg("level", f(m.level))?;
                nonneg("threshold_m", f(m.threshold_m))
            }
            Self::GrazingDropout(m) => {
                nonneg("level", f(m.level))?;
                angle_limit("theta_max_rad", f(m.theta_max_rad))
            }
            Self::RandomHoles(m) => {
                nonneg("level", f(m.level))?;
                within("centre_probability", m.centre_probability, 0.0, 1.0)?;
                nonneg("radius_px", f(m.radius_px))
            }
            Self::ProjectorShadow(m) => {
                nonneg("level", f(m.level))?;
                finite("baseline_m", m.baseline_m)
            }
            Self::AzureKinect(m) => {
                nonneg("level", f(m.level))?;
                nonneg("shift_sigma_px", f(m.shift_sigma_px))?;
                nonneg("sigma_base_m", f(m.sigma_base_m))?;
                nonneg("sigma_slope", f(m.sigma_slope))?;
                nonneg("slope_start_m", f(m.slope_start_m))?;
                nonneg("discontinuity_m", f(m.discontinuity_m))?;
                within("dark_grey_threshold", f(m.dark_grey_threshold), 0.0, 255.0)
            }
            Self::LowFrequencyDistortion(m) => {
                nonneg("level", f(m.level))?;
                nonneg("amplitude_rel", f(m.amplitude_rel))?;
                nonneg("max_cycles", f(m.max_cycles))
            }
        }
    }
}

impl RgbNoiseModel {
    /// Checks every parameter (see the module documentation); the error names the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        let f = |v: f32| v as f64;
        match self {
            Self::ShotNoise(m) => {
                nonneg("level", f(m.level))?;
                nonneg("variance_per_level", f(m.variance_per_level))
            }
            Self::GaussianBlur(m) => {
                nonneg("level", f(m.level))?;
                nonneg("sigma_px", f(m.sigma_px))
            }
            Self::ExposureJitter(m) => {
                nonneg("level", f(m.level))?;
                nonneg("sigma_stops", f(m.sigma_stops))
            }
            Self::WhiteBalanceJitter(m) => {
                nonneg("level", f(m.level))?;
                nonneg("sigma_log_gain", f(m.sigma_log_gain))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn depth(toml_text: &str) -> Result<DepthNoiseModel, String> {
        toml::from_str::<DepthNoiseModel>(toml_text).map_err(|e| e.to_string())
    }

    #[test]
    fn defaults_are_valid() {
        for m in DepthNoiseModel::all_defaults() {
            m.validate().unwrap();
        }
    }

    #[test]
    fn impossible_values_name_the_field() {
        let cases = [
            ("model = \"gaussian\"\nsigma_m = nan", "sigma_m", "finite"),
            ("model = \"gaussian\"\nsigma_m = -0.001", "sigma_m", "≥ 0"),
            ("model = \"kinect_v1\"\nlevel = -1.0", "level", "≥ 0"),
            (
                "model = \"random_holes\"\ncentre_probability = 1.5",
                "centre_probability",
                "[0, 1]",
            ),
            (
                "model = \"grazing_dropout\"\ntheta_max_rad = 2.0",
                "theta_max_rad",
                "π/2",
            ),
            (
                "model = \"disparity_quantisation\"\nbaseline_m = 0.0",
                "baseline_m",
                "> 0",
            ),
        ];
        for (text, field, want) in cases {
            let e = depth(text).unwrap().validate().unwrap_err();
            assert_eq!(e.field, field, "{text}");
            assert!(e.to_string().contains(want), "{text}: {e}");
        }
    }

    #[test]
    fn unknown_keys_are_refused() {
        let e = depth("model = \"kinect_v1\"\ntypo_field = 1").unwrap_err();
        assert!(e.contains("typo_field"), "{e}");
        assert!(depth("model = \"kinect_v1\"\nlevel = 2.0").is_ok());
        let e = toml::from_str::<RgbNoiseModel>("model = \"gaussian_blur\"\nsigma = 1.0")
            .unwrap_err()
            .to_string();
        assert!(e.contains("sigma"), "{e}");
    }
}
