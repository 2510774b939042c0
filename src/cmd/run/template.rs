//! The pipette-tip template for the simulated rig: the synthetic
//! microscope's own pipette, in focus on a blank field, cut around its tip.

use vision::{ImageView, TipFinder, TipTemplate};

/// Template width and height, px.
const W: usize = 72;
const H: usize = 40;
/// The tip inside the template, px.
const TIP: (usize, usize) = (24, 20);

/// The template's size (w, h) in pixels, for drawing its rectangle.
pub fn size_px() -> (f64, f64) {
    (W as f64, H as f64)
}

/// A tip finder for the simulated rig's pipette.
///
/// # Errors
/// When the rendered template is rejected (a bug in the renderer).
pub fn sim_tip_finder() -> anyhow::Result<TipFinder> {
    let (fw, fh) = (160usize, 96usize);
    let tip = (48.0, 48.0);
    let scene = synth::Scene {
        width: fw,
        height: fh,
        um_per_px: rig::sim::UM_PER_PX,
        embryos: vec![],
        illumination: synth::Illumination {
            gradient_ratio: 1.0,
            gradient_angle_deg: 0.0,
            vignetting: 0.0,
            level: 180.0,
        },
        glass_edge: None,
        shadows: vec![],
        noise_sigma: 0.0,
        seed: 0,
        pipette: Some(synth::Pipette::typical(tip, rig::sim::UM_PER_PX)),
    };
    let mut px = Vec::new();
    synth::render(&scene, 0.0, &mut px);
    let view = ImageView::packed(&px, fw, fh)?;
    let cut = view.sub(tip.0 as usize - TIP.0, tip.1 as usize - TIP.1, W, H)?;
    Ok(TipFinder::new(TipTemplate::new(&cut, TIP)?))
}
