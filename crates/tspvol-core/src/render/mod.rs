//! Rendering: camera and rays, transfer function, the brick ray caster, partial images and their
//! compositing, the reference renderer, the renderer that ties them to the tree, its cache of
//! bricks and partial images and its read-ahead.

pub mod camera;
pub mod composite;
mod image_cache;
mod prefetch;
pub mod quality;
pub mod raycast;
pub mod reference;
pub mod renderer;
pub mod settings;
#[cfg(target_arch = "x86_64")]
mod simd;
pub mod transfer;

pub use camera::{Camera, Projection, Ray, View};
pub use composite::PartialImage;
pub use quality::Quality;
pub use renderer::{Frame, FrameStats, RenderSettings, Renderer};
pub use settings::Mode;
pub use transfer::{Classifier, Scale, Shading, TransferFunction};
