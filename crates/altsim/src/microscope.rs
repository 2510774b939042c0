//! The renderer: a scene's layers drawn once, then any number of frames at
//! any defocus, each with fresh sensor noise, into the caller's buffer.

use crate::optics;
use crate::raster::{self, Layer};
use crate::scene::{Lighting, Pipette, Scene};
use crate::sensor;
use crate::truth::Truth;

/// Why a frame could not be rendered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RenderError {
    /// The output buffer does not hold `width * height` bytes.
    WrongSize {
        /// Bytes given.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
}

impl std::fmt::Display for RenderError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::WrongSize { len, needed } => {
                write!(f, "the frame buffer holds {len} bytes, the scene needs {needed}")
            }
        }
    }
}

impl std::error::Error for RenderError {}

/// Renders frames of one scene; keeps the sharp layers between frames.
#[derive(Debug, Clone)]
pub struct Microscope {
    scene: Scene,
    sample: Layer,
    pipette: Option<Layer>,
    light: Vec<f32>,
    work: Vec<f32>,
    pip: Vec<f32>,
}

impl Pipette {
    /// A template of this pipette as a user cuts one on their rig: the tip
    /// in focus on a clear, evenly lit 200 x 200 field at `um_per_px`
    /// (sensor noise of `seed`), `size` (w, h) px with the apex at `apex`
    /// inside it; `None` when that box does not fit the field around its centre.
    pub fn template(
        &self,
        um_per_px: f64,
        size: (usize, usize),
        apex: (usize, usize),
        seed: u64,
    ) -> Option<Vec<u8>> {
        const SIDE: usize = 200;
        let half = SIDE / 2;
        if apex.0 > half || apex.1 > half || size.0 > half + apex.0 || size.1 > half + apex.1 {
            return None;
        }
        let mut scene = Scene::empty(SIDE, SIDE, seed);
        scene.optics.um_per_px = um_per_px;
        scene.lighting = Lighting {
            level: 190.0,
            ..Lighting::default()
        };
        let mut q = self.clone();
        q.tip_px = (half as f64, half as f64);
        q.height_um = 0.0;
        scene.pipette = Some(q);
        let frame = Microscope::new(scene).render(0.0, 1);
        let (x0, y0) = (half - apex.0, half - apex.1);
        let mut t = Vec::with_capacity(size.0 * size.1);
        for y in y0..y0 + size.1 {
            t.extend_from_slice(&frame[y * SIDE + x0..y * SIDE + x0 + size.0]);
        }
        Some(t)
    }
}

impl Microscope {
    /// A microscope looking at `scene`.
    pub fn new(scene: Scene) -> Self {
        let mut sample = Layer::clear(scene.width, scene.height);
        raster::draw_embryos(&scene, &mut sample);
        let light = sensor::light_field(&scene.lighting, scene.width, scene.height);
        let mut m = Self {
            scene,
            sample,
            pipette: None,
            light,
            work: Vec::new(),
            pip: Vec::new(),
        };
        m.redraw_pipette();
        m
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Moves (or removes) the pipette; the embryos are not redrawn.
    pub fn set_pipette(&mut self, pipette: Option<Pipette>) {
        self.scene.pipette = pipette;
        self.redraw_pipette();
    }

    fn redraw_pipette(&mut self) {
        self.pipette = self.scene.pipette.as_ref().map(|p| {
            let mut layer = Layer::clear(self.scene.width, self.scene.height);
            raster::draw_pipette(p, self.scene.optics.um_per_px, &mut layer);
            layer
        });
    }

    /// The ground truth of the scene.
    pub fn truth(&self) -> Truth {
        self.scene.truth()
    }

    /// Frame number `frame` with the focus drive at `z_um` (the sample is in focus at the
    /// scene's `focus_z_um`), into `out` (`width * height` bytes, row by row).
    ///
    /// # Errors
    /// [`RenderError::WrongSize`] when `out` has the wrong length.
    pub fn render_at_z(&mut self, z_um: f64, frame: u64, out: &mut [u8]) -> Result<(), RenderError> {
        let defocus = z_um - self.scene.focus_z_um;
        self.render_into(defocus, frame, out)
    }

    /// Frame number `frame` at `defocus_um` from the sample's focus, into `out`.
    ///
    /// The pipette is `height_um` further out of focus than the sample. The same scene,
    /// defocus and frame number give the same bytes.
    ///
    /// # Errors
    /// [`RenderError::WrongSize`] when `out` has the wrong length.
    pub fn render_into(&mut self, defocus_um: f64, frame: u64, out: &mut [u8]) -> Result<(), RenderError> {
        let needed = self.scene.width * self.scene.height;
        if out.len() != needed {
            return Err(RenderError::WrongSize {
                len: out.len(),
                needed,
            });
        }
        let optics = &self.scene.optics;
        optics::form(&self.sample, optics, defocus_um, &mut self.work);
        if let (Some(layer), Some(p)) = (&self.pipette, &self.scene.pipette) {
            // Thin objects at two depths: their blurred transmissions multiply.
            optics::form(layer, optics, defocus_um + p.height_um, &mut self.pip);
            for (w, &q) in self.work.iter_mut().zip(&self.pip) {
                *w *= q;
            }
        }
        sensor::expose(&self.scene, &self.light, &self.work, frame, out);
        Ok(())
    }

    /// As [`Microscope::render_into`], into a new buffer.
    pub fn render(&mut self, defocus_um: f64, frame: u64) -> Vec<u8> {
        let mut out = vec![0u8; self.scene.width * self.scene.height];
        // The buffer has the scene's size by construction.
        let _ = self.render_into(defocus_um, frame, &mut out);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{SceneOptions, Side};

    fn brenner(f: &[u8], w: usize) -> u64 {
        f.chunks(w)
            .map(|r| {
                r.windows(3)
                    .map(|t| (t[2] as i64 - t[0] as i64).pow(2) as u64)
                    .sum::<u64>()
            })
            .sum()
    }

    #[test]
    fn same_inputs_same_bytes_and_fresh_noise_per_frame() {
        let opts = SceneOptions {
            width: 320,
            height: 256,
            um_per_px: 5.0,
            embryos: 1,
        };
        let mut scene = Scene::random(3, &opts);
        scene.pipette = Some(Pipette::from_side(Side::Top, (160.0, 120.0), 10.0));
        let mut a = Microscope::new(scene.clone());
        let mut b = Microscope::new(scene);
        assert_eq!(a.render(30.0, 5), b.render(30.0, 5));
        assert_ne!(a.render(30.0, 5), a.render(30.0, 6));
        let mut short = vec![0u8; 10];
        assert!(a.render_into(0.0, 0, &mut short).is_err());
        assert_eq!(a.truth().tip_px, Some((160.0, 120.0)));
    }

    #[test]
    fn brenner_peaks_sharply_at_focus_and_phase_contrast_tilts_it() {
        // Part of one embryo at the rig's 2 um/px.
        let mut scene = Scene::empty(640, 512, 11);
        let mut rng = crate::rng::Stream::new(11, 0);
        scene
            .embryos
            .push(crate::scene::random_embryo(&mut rng, (320.0, 256.0), 2.0));
        scene.optics.phase_gain = 0.0;
        let mut m = Microscope::new(scene.clone());
        let mut score = |dz: f64| brenner(&m.render(dz, 0), 640);
        let focus = score(0.0);
        let far = score(400.0);
        for dz in [-120.0, -60.0, -30.0, -15.0, 15.0, 30.0, 60.0, 120.0] {
            assert!(score(dz) < focus, "dz {dz}");
        }
        // Narrow: more than half the rise above the far curve is gone 60 um out.
        assert!((score(60.0) - far) * 2 < focus - far);
        // Strong phase contrast: a transparent embryo looks sharpest slightly out of focus,
        // on one side only.
        scene.optics.phase_gain = 1.0;
        let mut m = Microscope::new(scene);
        let mut score = |dz: f64| brenner(&m.render(dz, 0), 640);
        let (below, at, above) = (score(-30.0), score(0.0), score(30.0));
        assert!(below > at && below > above, "{below} {at} {above}");
    }
}
