//! The checks of `RenderSettings` that need no tree: made when a settings value is written
//! down, and again (with the grid) when a renderer takes it.

use super::camera::check_image_size;
use super::renderer::RenderSettings;
use crate::error::{Error, Result};

/// How a ray's samples make a pixel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Front-to-back compositing of classified samples.
    #[default]
    Composite,
    /// Maximum intensity projection: the largest sample value along the ray, coloured by the
    /// colour map, opaque where the opacity function is above zero there.
    Mip,
}

impl Mode {
    pub fn parse(name: &str) -> Result<Mode> {
        match name {
            "composite" => Ok(Mode::Composite),
            "mip" => Ok(Mode::Mip),
            other => Err(Error::parameter("mode", format!("unknown mode '{other}'; choose 'composite' or 'mip'"))),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Mode::Composite => "composite",
            Mode::Mip => "mip",
        }
    }
}

/// The smallest sample step, in voxel lengths: it bounds a frame's samples (about 2^16 per
/// voxel length of ray, so a ray through 1024 voxels takes at most about 6.7e7).
pub const MIN_STEP: f64 = 1.0 / 65536.0;

impl RenderSettings {
    pub fn validate(&self) -> Result<()> {
        check_image_size(self.width, self.height)?;
        check_step(self.step)?;
        check_termination(self.termination)?;
        self.camera.validate()?;
        self.transfer.validate()
    }
}

/// The sample step, in voxel lengths.
pub fn check_step(step: f64) -> Result<()> {
    if !(step.is_finite() && step > 0.0) {
        return Err(Error::parameter("renderer step", format!("must be finite and > 0, got {step}")));
    }
    if step < MIN_STEP {
        return Err(Error::parameter(
            "renderer step",
            format!("must be at least {MIN_STEP:e} voxel lengths (2^-16), got {step}"),
        ));
    }
    Ok(())
}

pub fn check_termination(termination: f64) -> Result<()> {
    if !(termination > 0.0 && termination <= 1.0) {
        return Err(Error::parameter("renderer termination", format!("must be in (0, 1], got {termination}")));
    }
    Ok(())
}
