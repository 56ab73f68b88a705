//! The checks of `RenderSettings` that need no tree: made when a settings value is written
//! down, and again (with the grid) when a renderer takes it.

use super::camera::check_image_size;
use super::renderer::RenderSettings;
use crate::error::{Error, Result};

impl RenderSettings {
    pub fn validate(&self) -> Result<()> {
        check_image_size(self.width, self.height)?;
        check_step(self.step)?;
        check_termination(self.termination)?;
        self.camera.validate()?;
        self.transfer.validate()
    }
}

pub fn check_step(step: f64) -> Result<()> {
    if !(step.is_finite() && step > 0.0) {
        return Err(Error::parameter("renderer step", format!("must be finite and > 0, got {step}")));
    }
    Ok(())
}

pub fn check_termination(termination: f64) -> Result<()> {
    if !(termination > 0.0 && termination <= 1.0) {
        return Err(Error::parameter("renderer termination", format!("must be in (0, 1], got {termination}")));
    }
    Ok(())
}
