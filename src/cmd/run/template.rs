//! The pipette-tip template for the simulated rig (`sim::tip_template`).

/// The template's size (w, h) in pixels, for drawing its rectangle.
pub fn size_px() -> (f64, f64) {
    let (w, h) = sim::TIP_TEMPLATE_SIZE;
    (w as f64, h as f64)
}
