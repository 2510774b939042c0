//! The dish beyond the view: how the image moves when the stage moves
//! ([`StageMap`]), the embryos seen in every field kept in the dish's frame
//! ([`DishMemory`]), and a field order that sees the pipette's side of a
//! field before the field is worked on ([`pipette_side_first`]).
//!
//! A pipette's shaft rises out of the view on its own side, low enough over
//! the first millimetre to press an embryo there that the camera has not
//! seen. Visiting the fields on the shaft's side first, and keeping every
//! embryo seen there, turns such an embryo into a known obstacle.
//!
//! Pure logic: no I/O, no time.

use nalgebra::{Matrix2, Vector2};

use crate::geometry::Body;

/// The image's shift (um in the image's axes) for a stage move (stage um):
/// `image_shift = M * stage_move`. Stage axes at right angles are assumed,
/// so the measured matrix is replaced by the nearest rotation (or
/// reflection) times a scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageMap {
    m: Matrix2<f64>,
    /// The fit's RMS residual per um of stage move: how far off a place
    /// carried over a stage move of 1 um may be (at least 0.2 %).
    error_per_um: f64,
}

/// The least a stage map is trusted to carry a place over a stage move, per um.
const MIN_ERROR_PER_UM: f64 = 0.002;

/// A stage map whose scale is further than this from 1 is refused: the
/// optics' um per pixel or the stage's units are then wrong.
pub const MAX_SCALE_ERROR: f64 = 0.1;

impl StageMap {
    /// The map from stage moves and the image shifts they caused
    /// (`(stage_move_um, image_shift_um)`), least squares.
    ///
    /// # Errors
    /// A sentence saying why: fewer than two independent moves, or a scale
    /// off by more than 10 % (the optics' um per pixel or the stage's units).
    pub fn fit(moves: &[([f64; 2], [f64; 2])]) -> Result<StageMap, String> {
        // M = (sum i s^T) (sum s s^T)^-1
        let (mut is, mut ss) = (Matrix2::zeros(), Matrix2::zeros());
        for (s, i) in moves {
            let (s, i) = (Vector2::new(s[0], s[1]), Vector2::new(i[0], i[1]));
            is += i * s.transpose();
            ss += s * s.transpose();
        }
        let inv = ss
            .try_inverse()
            .filter(|_| ss.determinant().abs() > 1e-6 * ss.norm_squared().max(1e-12))
            .ok_or_else(|| "the stage moves measured do not span two directions".to_string())?;
        let raw = is * inv;
        let svd = raw.svd(true, true);
        let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
            return Err("the stage map could not be decomposed".into());
        };
        let scale = 0.5 * (svd.singular_values[0] + svd.singular_values[1]);
        let spread = (svd.singular_values[0] - svd.singular_values[1]).abs() / scale.max(1e-12);
        if (scale - 1.0).abs() > MAX_SCALE_ERROR || spread > MAX_SCALE_ERROR {
            return Err(format!(
                "the image moved {:.3} and {:.3} um per stage um along its two axes, not 1: \
                 the optics' um per pixel or the stage's units are off",
                svd.singular_values[0], svd.singular_values[1]
            ));
        }
        let m = u * v_t * scale;
        let (mut sq, mut len) = (0.0, 0.0);
        for (s, i) in moves {
            let (s, i) = (Vector2::new(s[0], s[1]), Vector2::new(i[0], i[1]));
            sq += (m * s - i).norm_squared();
            len += s.norm_squared();
        }
        Ok(StageMap {
            m,
            error_per_um: (sq / len.max(1e-12)).sqrt().max(MIN_ERROR_PER_UM),
        })
    }

    /// The map of a rig whose image axes are the stage's, reversed: moving
    /// the dish +x moves what the camera sees -x (the simulator's).
    pub fn reversed() -> StageMap {
        StageMap {
            m: -Matrix2::identity(),
            error_per_um: MIN_ERROR_PER_UM,
        }
    }

    /// The image's shift, um, for a stage move of `d` um.
    pub fn image_shift(&self, d: [f64; 2]) -> [f64; 2] {
        let v = self.m * Vector2::new(d[0], d[1]);
        [v[0], v[1]]
    }

    /// The stage direction (unit) that moves the image along `image_dir`.
    pub fn stage_dir(&self, image_dir: (f64, f64)) -> Option<[f64; 2]> {
        let v = self.m.try_inverse()? * Vector2::new(image_dir.0, image_dir.1);
        let n = v.norm();
        (n > 1e-12).then(|| [v[0] / n, v[1] / n])
    }

    /// The angle of the image's x axis against the stage's, degrees, and
    /// whether one of the axes is mirrored: for the log.
    pub fn describe(&self) -> String {
        let deg = self.m[(1, 0)].atan2(self.m[(0, 0)]).to_degrees();
        let mirrored = self.m.determinant() < 0.0;
        format!(
            "the image's x axis at {deg:.1} deg to the stage's{}, {:.3} um of image per stage um",
            if mirrored { ", one axis mirrored" } else { "" },
            self.m.determinant().abs().sqrt()
        )
    }
}

/// The shift (um) of the embryos between `before` and `after` (centres,
/// um): each embryo of `before` matched to the one of `after` that moved
/// between 0.6 and 1.4 times `probe_um`; the mean of the matches, or `None`
/// when nothing matched or the matches disagree by more than `tol_um`.
pub fn matched_shift(
    before: &[(f64, f64)],
    after: &[(f64, f64)],
    probe_um: f64,
    tol_um: f64,
) -> Option<[f64; 2]> {
    let shifts: Vec<[f64; 2]> = before
        .iter()
        .filter_map(|b| {
            let near: Vec<[f64; 2]> = after
                .iter()
                .map(|a| [a.0 - b.0, a.1 - b.1])
                .filter(|d| (0.6 * probe_um..=1.4 * probe_um).contains(&d[0].hypot(d[1])))
                .collect();
            // Two candidates for one embryo: it cannot say which moved where.
            (near.len() == 1).then(|| near[0])
        })
        .collect();
    let n = shifts.len() as f64;
    if shifts.is_empty() {
        return None;
    }
    let mean = [
        shifts.iter().map(|s| s[0]).sum::<f64>() / n,
        shifts.iter().map(|s| s[1]).sum::<f64>() / n,
    ];
    let agree = shifts
        .iter()
        .all(|s| (s[0] - mean[0]).hypot(s[1] - mean[1]) <= tol_um);
    agree.then_some(mean)
}

/// An embryo seen in some field, kept where it lies in the dish.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Remembered {
    /// The field it was seen in (index into the dish plan).
    field: usize,
    /// Its ball as it would lie in the image's um with the stage at zero.
    at_zero: Body,
    /// The stage position it was seen from, um.
    seen_from: [f64; 2],
    /// The focus z of its field (its embryos' plane), um.
    plane_z: f64,
}

/// An embryo of another field lying beyond the current view
/// ([`DishMemory::beyond_view`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unseen {
    /// The field it was seen in (index into the dish plan).
    pub field: usize,
    /// Its ball in the current view's um, grown by what is not known of it there.
    pub body: Body,
}

/// The part of the current view's plane that another field's view showed
/// ([`DishMemory::views_beyond`]): a rectangle in the current view's um.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeenArea {
    /// The field whose view it was (index into the dish plan).
    pub field: usize,
    /// Its corner of least x and y, um.
    pub lo: (f64, f64),
    /// Its corner of most x and y, um.
    pub hi: (f64, f64),
}

/// The embryos seen so far, whole and cut by the border, in every field,
/// and where each field's view lay.
#[derive(Debug, Clone)]
pub struct DishMemory {
    map: StageMap,
    seen: Vec<Remembered>,
    /// Each field remembered and the stage position it was seen from.
    views: Vec<(usize, [f64; 2])>,
}

impl DishMemory {
    /// Nothing seen yet, on a rig with stage map `map`.
    pub fn new(map: StageMap) -> DishMemory {
        DishMemory {
            map,
            seen: Vec::new(),
            views: Vec::new(),
        }
    }

    /// Keeps `bodies` (um in the image's axes) seen in `field` with the
    /// stage at `stage_um` and the focus at `plane_z`, in place of anything
    /// kept for that field before.
    pub fn remember(&mut self, field: usize, stage_um: [f64; 2], plane_z: f64, bodies: &[Body]) {
        self.seen.retain(|r| r.field != field);
        self.views.retain(|v| v.0 != field);
        self.views.push((field, stage_um));
        let shift = self.map.image_shift(stage_um);
        self.seen.extend(bodies.iter().map(|b| Remembered {
            field,
            at_zero: Body {
                center: (b.center.0 - shift[0], b.center.1 - shift[1]),
                radius: b.radius,
            },
            seen_from: stage_um,
            plane_z,
        }));
    }

    /// The embryos seen in other fields whose centres lie outside the view
    /// (`view_um`, width and height from the image's origin) with the stage
    /// at `stage_um` and the focus at `plane_z`, placed in this view's um:
    /// what the camera cannot see now but the pipette's shaft can reach.
    /// Each ball grows by what is not known of it here: the stage map's
    /// error over the stage move between, and the height between its
    /// field's plane and this one (a ball that high is inside the grown
    /// ball in this plane). Those inside the view are seen again by the
    /// detector.
    pub fn beyond_view(
        &self,
        field: usize,
        stage_um: [f64; 2],
        view_um: (f64, f64),
        plane_z: f64,
    ) -> Vec<Unseen> {
        let shift = self.map.image_shift(stage_um);
        self.seen
            .iter()
            .filter(|r| r.field != field)
            .map(|r| {
                let moved = (stage_um[0] - r.seen_from[0]).hypot(stage_um[1] - r.seen_from[1]);
                let unknown = self.map.error_per_um * moved + (r.plane_z - plane_z).abs();
                Unseen {
                    field: r.field,
                    body: Body {
                        center: (r.at_zero.center.0 + shift[0], r.at_zero.center.1 + shift[1]),
                        radius: r.at_zero.radius + unknown,
                    },
                }
            })
            .filter(|u| {
                let (x, y) = u.body.center;
                !(0.0..=view_um.0).contains(&x) || !(0.0..=view_um.1).contains(&y)
            })
            .collect()
    }

    /// The views of the fields other than `field` (the one under way, with
    /// the stage at `stage_um`) placed in this view's um, each shrunk on
    /// every side by the stage map's error over the stage move between and
    /// by `margin_um`, then this view itself: ground the detector has
    /// looked at, so that every embryo showing there, whole or cut by that
    /// view's border, is known. Views that shrink to nothing are left out.
    pub fn views_beyond(
        &self,
        field: usize,
        stage_um: [f64; 2],
        view_um: (f64, f64),
        margin_um: f64,
    ) -> Vec<SeenArea> {
        let now = self.map.image_shift(stage_um);
        self.views
            .iter()
            .filter(|v| v.0 != field)
            .filter_map(|&(f, from)| {
                let then = self.map.image_shift(from);
                let d = (now[0] - then[0], now[1] - then[1]);
                let moved = (stage_um[0] - from[0]).hypot(stage_um[1] - from[1]);
                let m = self.map.error_per_um * moved + margin_um;
                let area = SeenArea {
                    field: f,
                    lo: (d.0 + m, d.1 + m),
                    hi: (d.0 + view_um.0 - m, d.1 + view_um.1 - m),
                };
                (area.lo.0 < area.hi.0 && area.lo.1 < area.hi.1).then_some(area)
            })
            .chain(std::iter::once(SeenArea {
                field,
                lo: (0.0, 0.0),
                hi: view_um,
            }))
            .collect()
    }
}

/// Directions round a point, and rings out from it, at which [`unlooked`]
/// places the centres of the chorions it tries.
const HIDE_ANGLES: usize = 48;
const HIDE_RINGS: usize = 8;

/// Whether a chorion of radius `r_min` um or more could reach `p` (um in
/// the current view's axes) and still show nowhere in `areas` (the ground
/// the detector has looked at): no area holds `show` um or more of it, the
/// depth a chorion cut by a view's border must reach into the view for the
/// detector to report it. Centres are tried over the disc of radius
/// `r_min` round `p` (a larger chorion reaching `p` holds one of that size
/// that does), on [`HIDE_RINGS`] rings and [`HIDE_ANGLES`] directions; each
/// must come within `r_min - show` of an area, less the farthest any
/// centre lies from one tried, so that none in between can hide either.
pub fn unlooked(areas: &[SeenArea], p: (f64, f64), r_min: f64, show: f64) -> bool {
    let rings = HIDE_RINGS as f64;
    let spacing = (0.5 / rings).hypot(std::f64::consts::PI / HIDE_ANGLES as f64) * r_min;
    let reach = r_min - show - spacing;
    if reach <= 0.0 {
        return true;
    }
    let near = |c: (f64, f64)| {
        areas.iter().any(|a| {
            let dx = (a.lo.0 - c.0).max(c.0 - a.hi.0).max(0.0);
            let dy = (a.lo.1 - c.1).max(c.1 - a.hi.1).max(0.0);
            dx.hypot(dy) <= reach
        })
    };
    !(0..=HIDE_RINGS).all(|k| {
        let rho = k as f64 / rings * r_min;
        let turns = if k == 0 { 1 } else { HIDE_ANGLES };
        (0..turns).all(|j| {
            let a = std::f64::consts::TAU * j as f64 / turns as f64;
            near((p.0 + rho * a.cos(), p.1 + rho * a.sin()))
        })
    })
}

/// The fields in an order that visits, before each field, every field lying
/// on its `shaft` side (the stage direction, unit, from the tip back up the
/// pipette's shaft): the fields are banded across that direction, bands
/// `band_um` wide (fields whose positions along it differ by less share a
/// band), the band furthest along it first; within a band they go along
/// it, back and forth, starting at the end nearer `from`.
pub fn pipette_side_first(
    fields_um: &[[f64; 2]],
    shaft: [f64; 2],
    band_um: f64,
    from: [f64; 2],
) -> Vec<usize> {
    let along = |p: [f64; 2]| p[0] * shaft[0] + p[1] * shaft[1];
    let across = |p: [f64; 2]| -p[0] * shaft[1] + p[1] * shaft[0];
    let mut by_along: Vec<usize> = (0..fields_um.len()).collect();
    by_along.sort_by(|&a, &b| {
        along(fields_um[b])
            .total_cmp(&along(fields_um[a]))
            .then(a.cmp(&b))
    });
    let mut bands: Vec<Vec<usize>> = Vec::new();
    for i in by_along {
        match bands.last_mut() {
            Some(band) if along(fields_um[band[0]]) - along(fields_um[i]) < band_um => band.push(i),
            _ => bands.push(vec![i]),
        }
    }
    let mut order = Vec::with_capacity(fields_um.len());
    let mut at = across(from);
    for mut band in bands {
        band.sort_by(|&a, &b| {
            across(fields_um[a])
                .total_cmp(&across(fields_um[b]))
                .then(a.cmp(&b))
        });
        let (lo, hi) = (
            across(fields_um[band[0]]),
            across(fields_um[band[band.len() - 1]]),
        );
        if (hi - at).abs() < (lo - at).abs() {
            band.reverse();
        }
        if let Some(&last) = band.last() {
            at = across(fields_um[last]);
        }
        order.extend(band);
    }
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body(x: f64, y: f64, r: f64) -> Body {
        Body {
            center: (x, y),
            radius: r,
        }
    }

    fn rotated(deg: f64, mirror: bool, scale: f64) -> impl Fn([f64; 2]) -> [f64; 2] {
        let (s, c) = deg.to_radians().sin_cos();
        move |d: [f64; 2]| {
            let y = if mirror { -d[1] } else { d[1] };
            [scale * (c * d[0] - s * y), scale * (s * d[0] + c * y)]
        }
    }

    #[test]
    fn a_rotated_mirrored_stage_is_recovered_from_two_noisy_moves() {
        let truth = rotated(-172.0, true, 1.02);
        let moves = [[250.0, 0.0], [0.0, 250.0]];
        let noise = [[0.8, -0.5], [-0.6, 0.9]];
        let pairs: Vec<_> = moves
            .iter()
            .zip(noise)
            .map(|(&s, n)| {
                let i = truth(s);
                (s, [i[0] + n[0], i[1] + n[1]])
            })
            .collect();
        let map = StageMap::fit(&pairs).expect("fits");
        for d in [[3000.0, 0.0], [0.0, -2600.0], [3000.0, 2600.0]] {
            let (got, want) = (map.image_shift(d), truth(d));
            let err = (got[0] - want[0]).hypot(got[1] - want[1]);
            assert!(err < 25.0, "{d:?}: {got:?} against {want:?}");
        }
        assert!(map.describe().contains("mirrored"), "{}", map.describe());
        // The direction back: the stage move that shifts the image along x.
        let s = map.stage_dir((1.0, 0.0)).expect("invertible");
        let i = truth(s);
        assert!((i[0] / 1.02 - 1.0).abs() < 0.01 && i[1].abs() < 0.01, "{i:?}");
    }

    #[test]
    fn one_direction_or_a_wrong_scale_is_refused() {
        let along_x = [([250.0, 0.0], [-250.0, 0.0]), ([-300.0, 0.0], [300.0, 0.0])];
        assert!(StageMap::fit(&along_x)
            .expect_err("one direction")
            .contains("two directions"));
        let wrong = rotated(0.0, false, 0.5);
        let pairs = [
            ([250.0, 0.0], wrong([250.0, 0.0])),
            ([0.0, 250.0], wrong([0.0, 250.0])),
        ];
        assert!(StageMap::fit(&pairs)
            .expect_err("half scale")
            .contains("um per pixel"));
        assert!(StageMap::fit(&[]).is_err());
    }

    #[test]
    fn an_embryo_seen_in_one_field_is_placed_in_the_next_view_and_dropped_inside_it() {
        let map = StageMap::reversed();
        let mut dish = DishMemory::new(map);
        // Seen in field 2 (stage at 6000, 0) 700 um from the view's left edge.
        dish.remember(2, [6000.0, 0.0], 4010.0, &[body(700.0, 1000.0, 600.0)]);
        let view = (2560.0, 2048.0);
        // From field 1 (stage 3000, 0) it lies 3000 um further along +x: beyond the view.
        let seen = dish.beyond_view(1, [3000.0, 0.0], view, 4000.0);
        assert_eq!(seen.len(), 1);
        assert_eq!(seen[0].field, 2);
        let c = seen[0].body.center;
        assert!(
            (c.0 - 3700.0).abs() < 1e-9 && (c.1 - 1000.0).abs() < 1e-9,
            "{c:?}"
        );
        // Grown by the map's error over 3000 um and the 10 um between the planes.
        let r = seen[0].body.radius;
        assert!((r - (600.0 + 0.002 * 3000.0 + 10.0)).abs() < 1e-9, "{r}"); // In its own field, or from a stage position that has it in view, it is not returned.
        assert!(dish.beyond_view(2, [6000.0, 0.0], view, 4000.0).is_empty());
        assert!(dish.beyond_view(5, [5000.0, 0.0], view, 4000.0).is_empty());
        // Remembering a field again replaces what was kept for it.
        dish.remember(2, [6000.0, 0.0], 4010.0, &[]);
        assert!(dish.beyond_view(1, [3000.0, 0.0], view, 4000.0).is_empty());
    }

    #[test]
    fn another_field_s_view_is_placed_in_this_one_shrunk_by_what_is_not_known_of_it() {
        let mut dish = DishMemory::new(StageMap::reversed());
        let view = (2560.0, 2048.0);
        dish.remember(2, [6000.0, 0.0], 4010.0, &[]);
        dish.remember(1, [3000.0, 0.0], 4000.0, &[]);
        let areas = dish.views_beyond(1, [3000.0, 0.0], view, 20.0);
        // Field 2's view begins 3000 um along +x, less the map's error over
        // 3000 um and the margin on every side; this view comes last.
        let m = 0.002 * 3000.0 + 20.0;
        let want = [
            SeenArea {
                field: 2,
                lo: (3000.0 + m, m),
                hi: (3000.0 + 2560.0 - m, 2048.0 - m),
            },
            SeenArea {
                field: 1,
                lo: (0.0, 0.0),
                hi: view,
            },
        ];
        assert_eq!(areas.len(), 2, "{areas:?}");
        for (got, want) in areas.iter().zip(&want) {
            assert_eq!(got.field, want.field);
            let err = [
                got.lo.0 - want.lo.0,
                got.lo.1 - want.lo.1,
                got.hi.0 - want.hi.0,
                got.hi.1 - want.hi.1,
            ];
            assert!(err.iter().all(|e| e.abs() < 1e-9), "{got:?} against {want:?}");
        }
        // A view whose place is known to less than half its height is left out.
        let kept = dish.views_beyond(1, [6000.0, 400_000.0], view, 20.0);
        assert_eq!(kept.len(), 2, "{kept:?}");
        let far = dish.views_beyond(1, [6000.0, 520_000.0], view, 20.0);
        assert_eq!(far.len(), 1, "{far:?}");
        assert_eq!(far[0].field, 1);
    }

    fn area(x0: f64, y0: f64, x1: f64, y1: f64) -> SeenArea {
        SeenArea {
            field: 0,
            lo: (x0, y0),
            hi: (x1, y1),
        }
    }

    #[test]
    fn a_gap_between_views_narrower_than_a_chorion_hides_none_and_a_wide_one_does() {
        let (r, show) = (500.0, 75.0);
        let row = [area(0.0, 0.0, 2560.0, 2048.0), area(3000.0, 0.0, 5560.0, 2048.0)];
        // 440 um between the views: a chorion there shows in one or both.
        assert!(!unlooked(&row, (2780.0, 1000.0), r, show));
        assert!(!unlooked(&row, (2600.0, 200.0), r, show));
        // Above the row nothing was looked at.
        assert!(unlooked(&row, (2780.0, -200.0), r, show));
        assert!(unlooked(&row, (1000.0, 2300.0), r, show));
        // 1200 um between them: a whole chorion fits there unseen.
        let wide = [area(0.0, 0.0, 2560.0, 2048.0), area(3760.0, 0.0, 6320.0, 2048.0)];
        assert!(unlooked(&wide, (3160.0, 1000.0), r, show));
        assert!(unlooked(&[], (0.0, 0.0), r, show));
    }

    #[test]
    fn no_chorion_reaching_a_point_called_looked_at_misses_every_view() {
        // Grids of views with random gaps, and points among them; for each
        // point `unlooked` calls looked at, chorions of random size reaching
        // it are tried by brute force: each must show `show` deep in a view.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (r_min, show) = (500.0, 75.0);
        let (mut looked, mut tried) = (0, 0);
        for _ in 0..40 {
            let gap = (200.0 + 900.0 * next(), 200.0 + 900.0 * next());
            let areas: Vec<SeenArea> = (0..3)
                .flat_map(|i| (0..3).map(move |j| (i, j)))
                .map(|(i, j)| {
                    let (x, y) = (f64::from(i) * (2560.0 + gap.0), f64::from(j) * (2048.0 + gap.1));
                    area(x, y, x + 2560.0, y + 2048.0)
                })
                .collect();
            for _ in 0..40 {
                let p = (next() * 3.0 * (2560.0 + gap.0), next() * 3.0 * (2048.0 + gap.1));
                tried += 1;
                if unlooked(&areas, p, r_min, show) {
                    continue;
                }
                looked += 1;
                for _ in 0..400 {
                    let r = r_min * (1.0 + 0.5 * next());
                    let (rho, a) = (r * next().sqrt(), std::f64::consts::TAU * next());
                    let c = (p.0 + rho * a.cos(), p.1 + rho * a.sin());
                    let shows = areas.iter().any(|a| {
                        let dx = (a.lo.0 - c.0).max(c.0 - a.hi.0).max(0.0);
                        let dy = (a.lo.1 - c.1).max(c.1 - a.hi.1).max(0.0);
                        dx.hypot(dy) <= r - show
                    });
                    assert!(
                        shows,
                        "a chorion of radius {r:.0} at {c:?} reaches {p:?} unseen in {areas:?}"
                    );
                }
            }
        }
        // Most points lie in a view or a narrow gap: the test says something.
        assert!(looked * 2 > tried, "{looked} of {tried} called looked at");
    }

    /// Whether every field's neighbour on the shaft's side (within `reach`
    /// um along it, and overlapping across it) comes earlier in `order`.
    fn shaft_side_seen_first(fields: &[[f64; 2]], order: &[usize], shaft: [f64; 2], reach: f64) -> bool {
        let along = |p: [f64; 2]| p[0] * shaft[0] + p[1] * shaft[1];
        let across = |p: [f64; 2]| -p[0] * shaft[1] + p[1] * shaft[0];
        let rank = |i: usize| order.iter().position(|&k| k == i);
        (0..fields.len()).all(|i| {
            (0..fields.len()).all(|j| {
                let ahead = along(fields[j]) - along(fields[i]);
                let side = (across(fields[j]) - across(fields[i])).abs();
                !(ahead > 1.0 && ahead <= reach && side < 1.0) || rank(j) < rank(i)
            })
        })
    }

    #[test]
    fn every_field_comes_after_its_neighbour_on_the_shaft_side() {
        let grid: Vec<[f64; 2]> = (0..12)
            .map(|i| [f64::from(i % 5) * 3000.0, f64::from(i / 5) * 2600.0])
            .collect();
        for (shaft, start) in [
            ([1.0, 0.0], 0),
            ([-1.0, 0.0], 4),
            ([0.0, 1.0], 0),
            ([0.0, -1.0], 11),
        ] {
            let order = pipette_side_first(&grid, shaft, 1280.0, grid[start]);
            let mut sorted = order.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..12).collect::<Vec<_>>(), "{shaft:?}: every field once");
            assert!(
                shaft_side_seen_first(&grid, &order, shaft, 3000.0),
                "{shaft:?}: {order:?}"
            );
        }
        // The sim's plan with the pipette on +x: the right column first, then back and forth.
        let order = pipette_side_first(&grid, [1.0, 0.0], 1280.0, grid[0]);
        assert_eq!(order, vec![4, 9, 8, 3, 2, 7, 1, 6, 11, 10, 5, 0]);
        // The plain order on a grid breaks the rule: the test above can fail.
        let plain: Vec<usize> = (0..12).collect();
        assert!(!shaft_side_seen_first(&grid, &plain, [1.0, 0.0], 3000.0));
    }

    #[test]
    fn the_shift_is_the_embryos_common_move_and_ambiguity_gives_none() {
        let before = [(1000.0, 800.0), (2000.0, 900.0)];
        let after = [(751.0, 801.0), (1749.0, 899.0), (40.0, 40.0)];
        let s = matched_shift(&before, &after, 250.0, 6.0).expect("both matched");
        assert!((s[0] + 250.0).abs() < 1.0 && s[1].abs() < 1.0, "{s:?}");
        // Nothing moved by about the probe: no shift.
        assert!(matched_shift(&before, &before, 250.0, 6.0).is_none());
        // Two embryos that moved differently: refused.
        let torn = [(750.0, 800.0), (2000.0, 1150.0)];
        assert!(matched_shift(&before, &torn, 250.0, 6.0).is_none());
        // Two candidates within reach of one embryo: that embryo says nothing.
        let twins = [(750.0, 800.0), (1000.0, 1050.0)];
        assert!(matched_shift(&before[..1], &twins, 250.0, 6.0).is_none());
    }
}
