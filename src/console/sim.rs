//! TEMP
use std::path::Path;
/// TEMP
#[derive(Debug)]
pub struct SimBackend;
impl SimBackend {
    /// TEMP
    pub fn new(
        _seed: u64,
        _embryos: usize,
        _speed: f64,
        _log: &Path,
    ) -> anyhow::Result<Box<dyn super::backend::Backend>> {
        anyhow::bail!("not yet")
    }
}
