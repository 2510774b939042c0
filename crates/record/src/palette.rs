//! The colours of what a run draws over its frames, one name per meaning,
//! so the log, the README and the pictures cannot drift apart: the paper's
//! green membrane ellipse and red centre (the injection target), the red
//! template rectangle and green tip dot, and cyan for an embryo judged dead.

use crate::Rgba;

/// A live embryo's membrane ellipse.
pub const EMBRYO: Rgba = Rgba::GREEN;
/// An opaque (dead) embryo's ellipse: it will not be injected.
pub const DEAD_EMBRYO: Rgba = Rgba::CYAN;
/// An embryo's centre: the injection target.
pub const TARGET: Rgba = Rgba::RED;
/// The rectangle of the matched tip template.
pub const TEMPLATE: Rgba = Rgba::RED;
/// The pipette tip found by the template.
pub const TIP: Rgba = Rgba::GREEN;

/// Every colour with the name the README's table gives it.
pub const ALL: [(&str, Rgba); 5] = [
    ("embryo outline", EMBRYO),
    ("dead embryo outline", DEAD_EMBRYO),
    ("embryo centre (target)", TARGET),
    ("tip template rectangle", TEMPLATE),
    ("pipette tip", TIP),
];

/// A colour as the README writes it: `r, g, b, a` in 0..1.
pub fn rgba_text(c: Rgba) -> String {
    format!("{}, {}, {}, {}", c.r, c.g, c.b, c.a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_readme_names_every_colour_as_the_code_draws_it() {
        let readme = include_str!("../README.md");
        for (name, colour) in ALL {
            let row = readme
                .lines()
                .find(|l| l.starts_with(&format!("| {name} |")))
                .unwrap_or_else(|| panic!("the README has no colour row for {name:?}"));
            assert!(
                row.contains(&format!("| {} |", rgba_text(colour))),
                "README row {row:?} does not give {name} as {}",
                rgba_text(colour)
            );
        }
    }
}
