//! The pipette-tip template for the simulated rig: the synthetic
//! microscope's own pipette, in focus on a blank field, cut around its tip.
//! One definition for the run, the console, the tests and the benchmarks.

use vision::{ImageView, TipTemplate, VisionError};

use super::UM_PER_PX;

/// Template width and height, px.
pub const TIP_TEMPLATE_SIZE: (usize, usize) = (72, 40);
/// The tip inside the template, px.
pub const TIP_OFFSET: (usize, usize) = (24, 20);

/// The simulated pipette's tip template, with its tip offset.
///
/// # Errors
/// When the rendered template is rejected (a bug in the renderer).
pub fn tip_template() -> Result<TipTemplate, VisionError> {
    let (fw, fh) = (160usize, 96usize);
    let tip = (48usize, 48usize);
    let scene = synth::Scene {
        width: fw,
        height: fh,
        um_per_px: UM_PER_PX,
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
        pipette: Some(synth::Pipette::typical((tip.0 as f64, tip.1 as f64), UM_PER_PX)),
    };
    let mut px = Vec::new();
    synth::render(&scene, 0.0, &mut px);
    let view = ImageView::packed(&px, fw, fh)?;
    let (w, h) = TIP_TEMPLATE_SIZE;
    let cut = view.sub(tip.0 - TIP_OFFSET.0, tip.1 - TIP_OFFSET.1, w, h)?;
    TipTemplate::new(&cut, TIP_OFFSET)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_template_holds_the_dark_tip_at_its_offset() {
        let t = tip_template().expect("renders");
        assert_eq!((t.width(), t.height()), TIP_TEMPLATE_SIZE);
        let v = t.view();
        let at_tip = v.get(TIP_OFFSET.0 + 2, TIP_OFFSET.1).expect("inside");
        let left_of_tip = v.get(2, TIP_OFFSET.1).expect("inside");
        assert!(
            at_tip + 20 < left_of_tip,
            "needle {at_tip} should be darker than the medium {left_of_tip}"
        );
    }
}
