//! The focus map on a second, independent microscope model (`altsim`: a
//! pillbox defocus with a diffraction core, phase contrast, shot noise;
//! none of the simulator's optics): a tilted dish of fields, each a scene
//! of its own with its own focus, focused field after field as the job
//! does it (the plane's prediction checked with 3 frames, the two-phase
//! search when there is no prediction or the check fails).

use altsim::{Microscope, Scene, SceneOptions};
use control::autofocus::{AutofocusConfig, AutofocusSearch};
use control::focus_map::{CheckOutcome, FocusCheck, FocusMap};
use vision::{brenner, ImageView};

const STEP_UM: f64 = 50.0;
const RANGE_UM: (f64, f64) = (0.0, 12_000.0);

/// One field of the dish: a scene and the focus-drive z that focuses it.
struct Field {
    stage_um: [f64; 2],
    focus_um: f64,
    scope: Microscope,
    frames: u64,
    buf: Vec<u8>,
}

impl Field {
    fn score(&mut self, z: f64) -> f64 {
        self.frames += 1;
        let defocus = z - self.focus_um;
        self.scope
            .render_into(defocus, self.frames, &mut self.buf)
            .expect("sized for the scene");
        let (w, h) = (self.scope.scene().width, self.scope.scene().height);
        let view = ImageView::new(&self.buf, w, h, w).expect("a whole frame");
        brenner(&view) as f64
    }
}

/// A 4 x 3 dish tilted by `tilt` (dz/dx, dz/dy), with a step of `step_um`
/// in its bottom under the fields of the last column, and +/-8 um of
/// unevenness from field to field.
fn dish(tilt: [f64; 2], step_um: f64) -> Vec<Field> {
    let opts = SceneOptions {
        width: 640,
        height: 512,
        um_per_px: 4.0,
        embryos: 2,
    };
    let mut fields = Vec::new();
    for j in 0..3 {
        for i in 0..4 {
            let p = [3000.0 * i as f64, 2600.0 * j as f64];
            let k = fields.len() as u64;
            let uneven = [-8.0, 3.0, 8.0, -4.0, 6.0, -7.0, 1.0][k as usize % 7];
            let lip = if i == 3 { step_um } else { 0.0 };
            let scene = Scene::random(900 + k, &opts);
            fields.push(Field {
                stage_um: p,
                focus_um: 4000.0 + tilt[0] * p[0] + tilt[1] * p[1] + uneven + lip,
                scope: Microscope::new(scene),
                frames: 0,
                buf: vec![0; opts.width * opts.height],
            });
        }
    }
    fields
}

#[derive(Debug, PartialEq)]
enum By {
    Search,
    Map,
    SearchAfterCheck,
}

/// Focuses every field in order, the check allowed to climb `climb` fine
/// steps; returns, per field, how and where, and the frames taken.
fn focus_dish(fields: &mut [Field], climb: usize) -> Vec<(By, f64, u64)> {
    let mut map = FocusMap::with_outliers_beyond(STEP_UM);
    let mut last: Option<f64> = None;
    let mut out = Vec::new();
    for f in fields.iter_mut() {
        let mut by = By::Search;
        let predicted = map.predict(f.stage_um);
        let mut z = None;
        if let Some(p) = predicted {
            let mut check = FocusCheck::new(p, STEP_UM, RANGE_UM, 0.05)
                .expect("inside the range")
                .with_climb(climb);
            while let Some(t) = check.next_z() {
                let s = f.score(t);
                check.feed(s);
            }
            match check.outcome() {
                Some(CheckOutcome::Confirmed { z_um }) => {
                    by = By::Map;
                    z = Some(*z_um);
                }
                _ => by = By::SearchAfterCheck,
            }
        }
        if z.is_none() {
            let mut cfg = AutofocusConfig::new(RANGE_UM.0, RANGE_UM.1);
            cfg.fine_um = STEP_UM;
            cfg.start_um = predicted.or(last).map_or(3500.0, |z| z - 400.0);
            let mut search = AutofocusSearch::new(cfg).expect("valid");
            while let Some(t) = search.next_z() {
                let s = f.score(t);
                search.feed(s);
            }
            z = search.outcome().and_then(|o| o.z_um());
        }
        let z = z.expect("every field of this dish focuses");
        map.add(f.stage_um, z);
        last = Some(z);
        out.push((by, z, f.frames));
    }
    out
}

/// Every field within a quarter of the depth of field (63 um at NA 0.1) of its focus.
fn assert_in_focus(fields: &[Field], got: &[(By, f64, u64)]) {
    for (f, (by, z, _)) in fields.iter().zip(got) {
        let err = (z - f.focus_um).abs();
        assert!(
            err < 16.0,
            "{by:?} at {:?}: z {z:.1} vs {:.1}",
            f.stage_um,
            f.focus_um
        );
    }
}

#[test]
fn on_a_tilted_dish_the_map_replaces_the_search_and_stays_in_focus() {
    let mut fields = dish([0.008, -0.006], 0.0);
    let got = focus_dish(&mut fields, 0);
    let by_map = got.iter().filter(|g| g.0 == By::Map).count();
    assert_eq!(got[0].0, By::Search, "nothing to predict from on the first field");
    assert!(
        by_map >= 8,
        "the plane should carry most of the 12 fields: {got:?}"
    );
    assert_in_focus(&fields, &got);
    for (by, _, frames) in &got {
        if *by == By::Map {
            assert_eq!(*frames, 3, "a confirmed prediction costs 3 frames");
        }
    }
    let frames: u64 = got.iter().map(|g| g.2).sum();
    let searched: u64 = got[0].2;
    assert!(
        frames < 12 * searched / 2,
        "the map should take less than half the frames of a search in every field: {frames} vs {searched} x 12"
    );
}

#[test]
fn a_step_in_the_dish_fails_the_check_and_the_search_finds_it() {
    // The last column sits 150 um higher: the plane cannot know it.
    let mut fields = dish([0.008, -0.006], 150.0);
    let got = focus_dish(&mut fields, 0);
    for (k, g) in got.iter().enumerate().skip(2) {
        // The plane of the level fields predicts the others; a field on the step fails its check.
        let want = if k % 4 == 3 { By::SearchAfterCheck } else { By::Map };
        assert_eq!(g.0, want, "field {k}: {got:?}");
    }
    assert_in_focus(&fields, &got);
}

#[test]
fn a_check_that_climbs_finds_a_step_in_the_dish_in_a_few_frames_more() {
    // The same step, 3 fine steps high: the check climbs onto it.
    let mut fields = dish([0.008, -0.006], 150.0);
    let got = focus_dish(&mut fields, 3);
    for (k, g) in got.iter().enumerate().skip(2) {
        assert_eq!(g.0, By::Map, "field {k}: {got:?}");
        // At most 3 frames and 3 climbed (the step is 3 fine steps high,
        // less what the plane's fit already leans towards it).
        assert!(g.2 <= 6, "field {k}: {got:?}");
    }
    assert_in_focus(&fields, &got);
    let mut without = dish([0.008, -0.006], 150.0);
    let searched = focus_dish(&mut without, 0);
    let frames = |g: &[(By, f64, u64)]| g.iter().map(|f| f.2).sum::<u64>();
    assert!(
        frames(&got) < frames(&searched),
        "climbing {} frames, searching after the check {}",
        frames(&got),
        frames(&searched)
    );
}
