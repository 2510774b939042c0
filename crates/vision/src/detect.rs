//! Embryo detection (being written).
use crate::{ImageView, VisionError};
/// Detection settings.
#[derive(Debug, Clone)]
pub struct DetectConfig {}
/// One embryo.
#[derive(Debug, Clone)]
pub struct Embryo {}
/// Detector.
#[derive(Debug, Default)]
pub struct Detector {}
/// Finds embryos.
pub fn detect_embryos(_v: &ImageView, _c: &DetectConfig) -> Result<Vec<Embryo>, VisionError> {
    Ok(vec![])
}
