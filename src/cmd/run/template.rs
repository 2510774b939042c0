//! The pipette-tip template for the simulated rig (`sim::tip_template`).

use vision::TipFinder;

/// The template's size (w, h) in pixels, for drawing its rectangle.
pub fn size_px() -> (f64, f64) {
    let (w, h) = sim::TIP_TEMPLATE_SIZE;
    (w as f64, h as f64)
}

/// A tip finder for the simulated rig's pipette.
///
/// # Errors
/// When the rendered template is rejected (a bug in the renderer).
pub fn sim_tip_finder() -> anyhow::Result<TipFinder> {
    Ok(TipFinder::new(sim::tip_template()?))
}
