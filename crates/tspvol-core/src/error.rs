//! The one error type of the core. Each variant is a kind of failure that a caller can act on;
//! the Python binding maps every variant onto one class of `tspvol.errors`, in one place.

use std::fmt;

/// Where a non-finite input value sits: step and voxel (x fastest, reported as z, y, x).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VoxelIndex {
    pub step: usize,
    pub z: usize,
    pub y: usize,
    pub x: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Error {
    /// Wrong rank, an empty axis, or a buffer whose length does not match its shape.
    Shape(String),
    /// +-Inf in the input (NaN is a missing voxel).
    NonFinite { value: f32, at: VoxelIndex },
    /// A parameter out of its domain; `what` names the object and the parameter.
    Parameter { what: &'static str, message: String },
    /// A time step outside `[0, steps - 1]`.
    StepOutOfRange { step: i64, steps: usize },
    /// A camera that cannot see the volume.
    Camera(String),
    /// A failure of the brick source (a store that cannot be read, a bad chunk).
    Store(String),
    /// A file or store that does not exist.
    NotFound(String),
    /// Work stopped because its cancellation token was set (`cancel::Cancel`).
    Interrupted,
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn parameter(what: &'static str, message: impl Into<String>) -> Self {
        Error::Parameter { what, message: message.into() }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Shape(m) => write!(f, "{m}"),
            Error::NonFinite { value, at } => write!(
                f,
                "input holds {value} at step {}, voxel (z={}, y={}, x={}); \
                 every value must be finite, or NaN for a missing voxel",
                at.step, at.z, at.y, at.x
            ),
            Error::Parameter { what, message } => write!(f, "{what}: {message}"),
            Error::StepOutOfRange { step, steps } => {
                write!(f, "step {step} is out of range: the series has steps 0 to {}", steps - 1)
            }
            Error::Camera(m) => write!(f, "camera: {m}"),
            Error::Store(m) => write!(f, "{m}"),
            Error::NotFound(m) => write!(f, "{m}"),
            Error::Interrupted => write!(f, "interrupted"),
        }
    }
}

impl std::error::Error for Error {}
