//! The `[tip]` table: the picture of this rig's pipette tip that the tip
//! finder matches, where the tip is inside it, and the lowest match score
//! taken as the tip. The image is read and checked when the file is loaded,
//! so a wrong path or offset is refused before any device is opened.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::ConfigError;

/// The table as written in the file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct TipTable {
    template: PathBuf,
    #[serde(deserialize_with = "super::exact::array")]
    offset: [usize; 2],
    min_score: Option<f64>,
}

/// A validated `[tip]`: the template image, already read and checked.
#[derive(Debug, Clone, PartialEq)]
pub struct TipConfig {
    /// The template file as written in the rig file.
    pub template_path: PathBuf,
    /// Its pixels (grey).
    pub image: rig::Frame,
    /// The tip's pixel inside the template, (column, row).
    pub offset: (usize, usize),
    /// Lowest match score (0..=1) taken as the tip; None keeps the job's default.
    pub min_score: Option<f64>,
}

impl TipConfig {
    /// The template for the tip finder.
    ///
    /// # Errors
    /// [`vision::VisionError`] when the image is empty, flat, or the offset lies outside it
    /// (never for a config that passed validation).
    pub fn template(&self) -> Result<vision::TipTemplate, vision::VisionError> {
        vision::TipTemplate::new(&self.image.view()?, self.offset)
    }
}

impl TipTable {
    /// Reads the template (relative to the directory of `path`) and checks it and the offset.
    pub(super) fn validate(self, path: &Path, from_file: bool) -> Result<TipConfig, ConfigError> {
        let fail = |key: &str, reason: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            line: None,
            key: format!("tip.{key}"),
            reason,
        };
        let resolved = match path.parent() {
            Some(dir) if from_file && self.template.is_relative() => dir.join(&self.template),
            _ => self.template.clone(),
        };
        // The image error names the file already.
        let image = devices::imagefile::load_gray(&resolved).map_err(|e| fail("template", e.to_string()))?;
        let tip = TipConfig {
            template_path: self.template,
            image,
            offset: (self.offset[0], self.offset[1]),
            min_score: self.min_score,
        };
        if let Err(e) = tip.template() {
            let (w, h) = (tip.image.width, tip.image.height);
            let outside = tip.offset.0 >= w || tip.offset.1 >= h;
            return Err(fail(
                if outside { "offset" } else { "template" },
                format!("{}: {e}", resolved.display()),
            ));
        }
        if let Some(s) = tip.min_score {
            if !(s.is_finite() && (0.0..=1.0).contains(&s)) {
                return Err(fail(
                    "min_score",
                    format!("{} must be between 0 and 1", numfmt::Num(s)),
                ));
            }
        }
        Ok(tip)
    }
}
