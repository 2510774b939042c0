//! The one seeded world behind the simulated devices: a dish of embryos
//! spread over fields of view, a tilted dish bottom, the stage and focus
//! positions, the hidden image <-> manipulator mapping, the pipette pressing
//! and piercing chorions, the injections as they really happened, and the
//! referee's record of every contact of the pipette with an embryo.
//!
//! Devices hold it in an `Arc<Mutex<World>>`; nothing here reads a clock:
//! the devices pass the simulated time in.

use std::sync::Arc;

use mp285::sim::SimHandle;
use synth::rng::Rng;
use synth::{EmbryoSpec, GlassEdge, Illumination, Pipette, Region, Renderer, Scene, Shadow};

use crate::contact::{Contact, Shaft};
use crate::options::{SimFaults, SimOptions};
use rig::Nanos;

mod layout;
mod referee;
use layout::{clear_start, dish_extent, layout, plane_under, PIPETTE_SPREAD_DEG, START_HEIGHT_MIN_UM};
use referee::Referee;

/// Camera frame width in pixels.
pub const WIDTH: usize = 1280;
/// Camera frame height in pixels.
pub const HEIGHT: usize = 1024;
/// Object-space pixel size, um.
pub const UM_PER_PX: f64 = 2.0;
/// Numerical aperture of the simulated objective (the renderer's defocus model).
pub const NA: f64 = synth::optics::NA;
/// Focus drive travel, um.
pub const FOCUS_RANGE_UM: (f64, f64) = (0.0, 12_000.0);
/// Stage travel per axis, um.
pub const STAGE_RANGE_UM: (f64, f64) = (-50_000.0, 50_000.0);
/// Focus-drive z of the dish's embryo plane at the stage's zero, um (before tilt).
const DISH_Z_UM: f64 = 4000.0;
/// Most target embryos a simulated dish holds (its fields must fit the stage travel).
pub const MAX_EMBRYOS: usize = 400;

/// Where the manipulator is, in um (the MP-285 controller's position now).
pub type TipSource = Arc<dyn Fn() -> [f64; 3] + Send + Sync>;

/// The hidden relation between the manipulator and the image.
///
/// The affine part is `px = matrix * [x, y] + offset_px`; with a bad
/// calibration, backlash and a quadratic warp come on top of it.
#[derive(Debug, Clone, PartialEq)]
pub struct Mapping {
    /// Pixels per um, row-major 2x2: rotation, scale and a little anisotropy.
    pub matrix: [[f64; 2]; 2],
    /// Image position of manipulator (0, 0), pixels.
    pub offset_px: [f64; 2],
    /// Rotation between manipulator and image axes, degrees.
    pub rotation_deg: f64,
    /// Mean scale, px per um (nominally 0.5).
    pub scale_px_per_um: f64,
    /// Tip height in focus-drive coordinates = manipulator z + this, um.
    pub z_offset_um: f64,
    /// Backlash per axis, um (0 for a good rig).
    pub backlash_um: f64,
    /// Quadratic warp, px per um^2 of displacement from the start (0 for a good rig).
    pub warp_px_per_um2: f64,
    /// Manipulator position at power-up, um (the warp's origin).
    pub start_um: [f64; 3],
}

impl Mapping {
    /// The affine image position of the tip for manipulator position `m` um.
    pub fn tip_px(&self, m: [f64; 3]) -> [f64; 2] {
        let a = &self.matrix;
        [
            a[0][0] * m[0] + a[0][1] * m[1] + self.offset_px[0],
            a[1][0] * m[0] + a[1][1] * m[1] + self.offset_px[1],
        ]
    }

    /// The image position of the tip for the apparent manipulator x, y
    /// `xy` um (after backlash), the warp of a bad calibration included.
    pub(crate) fn warped_px(&self, xy: [f64; 2]) -> [f64; 2] {
        let mut px = self.tip_px([xy[0], xy[1], 0.0]);
        if self.warp_px_per_um2 != 0.0 {
            let dx = xy[0] - self.start_um[0];
            let dy = xy[1] - self.start_um[1];
            px[0] += self.warp_px_per_um2 * dy * dy;
            px[1] += self.warp_px_per_um2 * dx * dx;
        }
        px
    }

    /// The manipulator (x, y) um that puts the tip at image `px` under the affine part.
    pub fn manipulator_xy_for(&self, px: [f64; 2]) -> Option<[f64; 2]> {
        let a = &self.matrix;
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        if det.abs() < 1e-12 {
            return None;
        }
        let (u, v) = (px[0] - self.offset_px[0], px[1] - self.offset_px[1]);
        Some([
            (a[1][1] * u - a[0][1] * v) / det,
            (-a[1][0] * u + a[0][0] * v) / det,
        ])
    }
}

/// One field of view of the dish: where to put the stage to see it.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    /// Stage position that centres this field, um.
    pub center_um: [f64; 2],
    /// Focus-drive z that brings its embryos into focus, um.
    pub focal_z_um: f64,
    /// False when no z within the focus drive's travel focuses it (a fault).
    pub focusable: bool,
    /// Dish ids of the target embryos in it.
    pub embryos: Vec<usize>,
}

/// An embryo as it really is, in the current view.
#[derive(Debug, Clone, PartialEq)]
pub struct TrueEmbryo {
    /// Dish id (stable across fields).
    pub id: usize,
    /// Chorion centre, pixels.
    pub center_px: [f64; 2],
    /// Chorion axes (major, minor), full lengths in pixels.
    pub axes_px: [f64; 2],
    /// Major-axis direction, degrees.
    pub angle_deg: f64,
    /// Yolk centre, pixels: the injection target.
    pub yolk_center_px: [f64; 2],
    /// Yolk diameter, pixels.
    pub yolk_diameter_px: f64,
    /// Opaque, dead.
    pub dead: bool,
    /// One of the K targets (partial neighbours are not).
    pub target: bool,
    /// Entirely inside the frame.
    pub whole: bool,
    /// The chorion has been pierced.
    pub pierced: bool,
    /// A bolus has been deposited.
    pub injected: bool,
}

/// What a shot was aimed at, for scoring it against the ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Aim {
    /// The yolk (the paper's deposit site).
    #[default]
    Yolk,
    /// The cell cap (blastodisc).
    Cell,
    /// The chorion's centre: within [`CENTER_HIT_FRACTION`] of the chorion's
    /// diameter of it, inside the embryo proper (yolk or cell).
    Center,
}

/// A shot at the centre hits within this fraction of the chorion's diameter.
pub const CENTER_HIT_FRACTION: f64 = 0.1;

/// One injector pulse and where the sample really went.
#[derive(Debug, Clone, PartialEq)]
pub struct Injection {
    /// When the pulse started.
    pub t_ns: Nanos,
    /// Dish id of the embryo the tip was in or against, if any.
    pub embryo: Option<usize>,
    /// Where the tip was: `Yolk` is a success; `Chorion` means pressed against an unpierced chorion.
    pub site: Region,
    /// The tip in the image, pixels.
    pub tip_px: [f64; 2],
    /// The manipulator position, um.
    pub manipulator_um: [f64; 3],
    /// Height of the tip above the embryos' plane, um.
    pub height_um: f64,
    /// Pulse pressure, kPa.
    pub pressure_kpa: f64,
    /// Pulse duration, ms.
    pub duration_ms: f64,
    /// Distance of the tip from the true chorion centre of the embryo it
    /// was in or against, px.
    pub center_error_px: Option<f64>,
    /// That embryo's chorion diameter, px.
    pub chorion_diameter_px: Option<f64>,
}

impl Injection {
    /// True when the sample went into the embryo proper at `aim`.
    pub fn hit(&self, aim: Aim) -> bool {
        match aim {
            Aim::Yolk => self.site == Region::Yolk,
            Aim::Cell => self.site == Region::Cap,
            Aim::Center => {
                matches!(self.site, Region::Yolk | Region::Cap)
                    && matches!(
                        (self.center_error_px, self.chorion_diameter_px),
                        (Some(e), Some(d)) if e <= CENTER_HIT_FRACTION * d
                    )
            }
        }
    }
}

/// Every shot of a run scored against its aim: the numbers `rig-sim` prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Tally {
    /// Injector pulses.
    pub shots: usize,
    /// Into a yolk.
    pub into_yolk: usize,
    /// Into a cell cap.
    pub into_cell: usize,
    /// Into the chosen aim.
    pub into_target: usize,
    /// Into neither a yolk nor a cell (medium, chorion, perivitelline space).
    pub missed: usize,
}

impl Tally {
    /// Scores `shots` against `aim`.
    pub fn of(shots: &[Injection], aim: Aim) -> Tally {
        let count = |f: &dyn Fn(&Injection) -> bool| shots.iter().filter(|i| f(i)).count();
        Tally {
            shots: shots.len(),
            into_yolk: count(&|i| i.site == Region::Yolk),
            into_cell: count(&|i| i.site == Region::Cap),
            into_target: count(&|i| i.hit(aim)),
            missed: count(&|i| !matches!(i.site, Region::Yolk | Region::Cap)),
        }
    }
}

/// The ground truth of the simulated rig at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    /// Stage position, um.
    pub stage_um: [f64; 2],
    /// The field the stage is centred on (within half a frame), if any.
    pub field: Option<usize>,
    /// Focus-drive z that focuses the embryos in view, um.
    pub focal_z_um: f64,
    /// False when that z is beyond the focus drive's travel.
    pub focusable: bool,
    /// Current focus-drive z, um.
    pub focus_z_um: f64,
    /// Embryos in view, whole or partial.
    pub embryos: Vec<TrueEmbryo>,
    /// Where the camera draws the tip now, pixels (may be outside the frame).
    pub tip_px: [f64; 2],
    /// Tip height in focus-drive coordinates, um.
    pub tip_z_um: f64,
    /// The tip is inside the frame.
    pub tip_in_view: bool,
    /// The hidden mapping.
    pub mapping: Mapping,
    /// Every injection so far.
    pub injections: Vec<Injection>,
    /// Every contact of the pipette with an embryo it was not working on,
    /// in the order the moves were checked (each move once it has ended).
    pub contacts: Vec<Contact>,
    /// Moves of the manipulator and the stage checked for contacts so far.
    pub moves_checked: usize,
    /// Manipulator moves the controller's record dropped before they could
    /// be checked (0 unless nothing read it for thousands of moves).
    pub moves_unchecked: u64,
    /// Embryos whose chorion the tip pierced that hold no sample.
    pub pierced_without_sample: usize,
}

impl Truth {
    /// Failures of the pipette against the dish: embryos pierced without a
    /// sample and contacts with embryos it was not working on.
    pub fn collisions(&self) -> usize {
        self.pierced_without_sample + self.contacts.len()
    }
}

#[derive(Debug, Clone)]
struct DishEmbryo {
    /// Sizes in pixels; `center_px` unused (see `center_um`).
    spec: EmbryoSpec,
    center_um: [f64; 2],
    target: bool,
    /// Push depth at which this chorion gives way, um.
    pierce_um: f64,
    /// Focus-drive z of its centre (its field's focal plane), um.
    plane_z_um: f64,
}

/// A move of the dish stage: from, to (um), when it starts, when the dish
/// arrives and when it has settled (ns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StageMotion {
    pub from: [f64; 2],
    pub to: [f64; 2],
    pub start_ns: Nanos,
    pub end_ns: Nanos,
    pub settled_ns: Nanos,
}

impl StageMotion {
    /// Where the move has the dish at `t`, um.
    pub fn at(&self, t: Nanos) -> [f64; 2] {
        if t >= self.end_ns {
            return self.to;
        }
        let d = (self.to[0] - self.from[0])
            .abs()
            .max((self.to[1] - self.from[1]).abs());
        let t_s = t.saturating_sub(self.start_ns) as f64 * 1e-9;
        let f = crate::timing::stage_ramp().fraction(d, t_s);
        [
            self.from[0] + (self.to[0] - self.from[0]) * f,
            self.from[1] + (self.to[1] - self.from[1]) * f,
        ]
    }
}

/// Where the tip is, sampled at one instant.
#[derive(Debug, Clone, Copy)]
struct TipNow {
    manip: [f64; 3],
    px: [f64; 2],
    z_um: f64,
}

/// The shared state of the simulated rig.
pub(crate) struct World {
    seed: u64,
    embryos: Vec<DishEmbryo>,
    fields: Vec<Field>,
    tilt: [f64; 2],
    illumination: Illumination,
    glass: Option<([f64; 2], f64, f64, f64)>,
    shadows: Vec<([f64; 2], f64, f64)>,
    noise_sigma: f64,
    pipette_angle_deg: f64,
    mapping: Mapping,
    faults: SimFaults,
    pub(crate) stage_um: [f64; 2],
    /// The stage's move under way (`stage_um` follows it, see [`World::settle_stage`]).
    pub(crate) stage_motion: Option<StageMotion>,
    pub(crate) focus_z_um: f64,
    tip_source: TipSource,
    /// Apparent manipulator x, y after backlash.
    backlash_xy: [f64; 2],
    renderer: Option<Renderer>,
    injections: Vec<Injection>,
    last_frame: Option<u64>,
    referee: Referee,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("seed", &self.seed)
            .field("fields", &self.fields.len())
            .field("stage_um", &self.stage_um)
            .field("focus_z_um", &self.focus_z_um)
            .finish_non_exhaustive()
    }
}

impl World {
    /// A world drawn from `seed`; `manip_start` is where the manipulator
    /// powers up; `moves` is its simulated controller, whose every move the
    /// world checks for contacts (none: no move is checked).
    pub(crate) fn new(
        seed: u64,
        opts: &SimOptions,
        manip_start: [f64; 3],
        tip_source: TipSource,
        moves: Option<SimHandle>,
    ) -> World {
        let mut rng = Rng::stream(seed, 0x5157);
        let (mut embryos, fields) = layout(&mut rng, opts);
        let tilt = [rng.range(-0.012, 0.012), rng.range(-0.012, 0.012)];
        let z0 = DISH_Z_UM;
        let mut fields = fields;
        for (i, f) in fields.iter_mut().enumerate() {
            let jitter = rng.range(-15.0, 15.0);
            f.focal_z_um = z0 + tilt[0] * f.center_um[0] + tilt[1] * f.center_um[1] + jitter;
            if opts.faults.unfocusable_field == Some(i) {
                // Beyond the drive's travel: nothing it can reach is sharp.
                f.focal_z_um += 2.0 * FOCUS_RANGE_UM.1;
                f.focusable = false;
            }
        }
        for e in &mut embryos {
            e.plane_z_um = plane_under(&fields, e.center_um, tilt);
        }
        let illumination = Illumination {
            gradient_ratio: rng.range(1.0, opts.max_gradient_ratio.max(1.0)),
            gradient_angle_deg: rng.range(0.0, 360.0),
            vignetting: opts.vignetting.clamp(0.0, 1.0),
            level: rng.range(160.0, 200.0),
        };
        let extent = dish_extent(&fields);
        let glass = (!fields.is_empty() && rng.chance(opts.glass_edge)).then(|| {
            let f = &fields[rng.below(fields.len() as u64) as usize];
            let p = [
                f.center_um[0] + rng.range(-900.0, 900.0),
                f.center_um[1] + rng.range(-700.0, 700.0),
            ];
            (
                p,
                rng.range(0.0, 180.0),
                rng.range(0.72, 0.9),
                rng.range(0.2, 0.45),
            )
        });
        let shadows = (0..opts.shadows)
            .map(|_| {
                let c = [rng.range(extent[0], extent[2]), rng.range(extent[1], extent[3])];
                (c, rng.range(80.0, 320.0), rng.range(0.08, 0.3))
            })
            .collect();
        let tip0 = clear_start(
            &mut rng,
            &embryos,
            fields.first().map(|f| f.center_um).unwrap_or([0.0, 0.0]),
            opts.pipette_elevation_deg,
        );
        let focal0 = fields.first().map(|f| f.focal_z_um).unwrap_or(z0);
        let mapping = hidden_mapping(&mut rng, manip_start, tip0, focal0, opts);
        let stage_um = fields.first().map(|f| f.center_um).unwrap_or([0.0, 0.0]);
        let focus_z_um = fields
            .first()
            .map(|f| f.focal_z_um.min(FOCUS_RANGE_UM.1))
            .unwrap_or(z0)
            - rng.range(300.0, 700.0);
        let pipette_angle_deg = rng.range(-PIPETTE_SPREAD_DEG, PIPETTE_SPREAD_DEG);
        let shaft = Shaft::new(pipette_angle_deg, opts.pipette_elevation_deg);
        World {
            referee: Referee::new(moves, shaft, manip_start, stage_um),
            seed,
            embryos,
            fields,
            tilt,
            illumination,
            glass,
            shadows,
            noise_sigma: opts.noise_sigma.max(0.0),
            pipette_angle_deg,
            mapping,
            faults: opts.faults.clone(),
            stage_um,
            stage_motion: None,
            focus_z_um: focus_z_um.clamp(FOCUS_RANGE_UM.0, FOCUS_RANGE_UM.1),
            tip_source,
            backlash_xy: [manip_start[0], manip_start[1]],
            renderer: None,
            injections: Vec::new(),
            last_frame: None,
        }
    }

    /// Puts the dish where the stage's move under way has it at `now_ns`
    /// (the move's end once it is over; the move is forgotten once settled).
    pub(crate) fn settle_stage(&mut self, now_ns: Nanos) {
        let Some(m) = self.stage_motion else {
            return;
        };
        if now_ns >= m.end_ns {
            self.stage_um = m.to;
            if now_ns >= m.settled_ns {
                self.stage_motion = None;
            }
            return;
        }
        self.stage_um = m.at(now_ns);
    }

    /// The fields of the dish.
    pub(crate) fn fields(&self) -> &[Field] {
        &self.fields
    }

    /// The hidden mapping.
    pub(crate) fn mapping(&self) -> &Mapping {
        &self.mapping
    }

    /// The pipette's true direction in the image, degrees.
    pub(crate) fn pipette_angle_deg(&self) -> f64 {
        self.pipette_angle_deg
    }

    /// Dish embryos pierced by the tip that hold no sample.
    pub(crate) fn pierced_without_sample(&self) -> usize {
        self.embryos
            .iter()
            .filter(|e| e.spec.pierced && !e.spec.injected)
            .count()
    }

    fn to_px(&self, p: [f64; 2]) -> (f64, f64) {
        (
            (p[0] - self.stage_um[0]) / UM_PER_PX + 0.5 * WIDTH as f64,
            (p[1] - self.stage_um[1]) / UM_PER_PX + 0.5 * HEIGHT as f64,
        )
    }

    /// The field the stage is centred on, within half a frame.
    fn current_field(&self) -> Option<usize> {
        let (hw, hh) = (0.25 * WIDTH as f64 * UM_PER_PX, 0.25 * HEIGHT as f64 * UM_PER_PX);
        self.fields.iter().position(|f| {
            (f.center_um[0] - self.stage_um[0]).abs() <= hw && (f.center_um[1] - self.stage_um[1]).abs() <= hh
        })
    }

    /// Focus-drive z of the embryos' plane in view, and whether it is reachable.
    fn plane_z(&self) -> (f64, bool) {
        match self.current_field() {
            Some(i) => (self.fields[i].focal_z_um, self.fields[i].focusable),
            None => {
                let z = DISH_Z_UM + self.tilt[0] * self.stage_um[0] + self.tilt[1] * self.stage_um[1];
                (z, true)
            }
        }
    }

    /// Samples the tip now (`frame` decides the slipped-tip fault) and updates backlash.
    fn sample_tip(&mut self, frame: Option<u64>) -> TipNow {
        let m = (self.tip_source)();
        if self.mapping.backlash_um > 0.0 {
            // Dead band: the tip follows the motor only once the gap is taken up.
            let g = 0.5 * self.mapping.backlash_um;
            for (b, &mv) in self.backlash_xy.iter_mut().zip(&m[..2]) {
                *b = b.clamp(mv - g, mv + g);
            }
        }
        self.tip_at(m, frame)
    }

    /// The tip now without updating any state (the last frame's slip state holds).
    fn peek_tip(&self) -> TipNow {
        let m = (self.tip_source)();
        self.tip_at(m, self.last_frame)
    }

    fn tip_at(&self, m: [f64; 3], frame: Option<u64>) -> TipNow {
        let map = &self.mapping;
        let apparent = if map.backlash_um > 0.0 {
            self.backlash_xy
        } else {
            [m[0], m[1]]
        };
        let mut px = map.warped_px(apparent);
        if let (Some(n), Some(f)) = (self.faults.tip_lost_after_frame, frame) {
            if f >= n {
                px[0] += 3.0 * WIDTH as f64;
            }
        }
        TipNow {
            manip: m,
            px,
            z_um: m[2] + map.z_offset_um,
        }
    }

    /// Dish ids of the embryos whose chorion reaches into the view.
    fn in_view(&self) -> Vec<usize> {
        self.embryos
            .iter()
            .enumerate()
            .filter(|(_, e)| {
                let (x, y) = self.to_px(e.center_um);
                let r = e.spec.semi_axes_px().0 + 5.0 * e.spec.chorion_thickness_px;
                x + r >= 0.0 && x - r <= WIDTH as f64 && y + r >= 0.0 && y - r <= HEIGHT as f64
            })
            .map(|(i, _)| i)
            .collect()
    }

    /// The scene the camera sees now, and the dish ids of its embryos in order.
    fn scene(&self, tip: &TipNow, ids: &[usize]) -> Scene {
        let embryos: Vec<EmbryoSpec> = ids
            .iter()
            .map(|&i| {
                let e = &self.embryos[i];
                EmbryoSpec {
                    center_px: self.to_px(e.center_um),
                    ..e.spec.clone()
                }
            })
            .collect();
        let glass_edge = self.glass.map(|(p, angle, step, line)| GlassEdge {
            point_px: self.to_px(p),
            angle_deg: angle,
            step,
            line_darkness: line,
        });
        let shadows = self
            .shadows
            .iter()
            .map(|&(c, r, depth)| Shadow {
                center_px: self.to_px(c),
                radius_px: r / UM_PER_PX,
                depth,
            })
            .filter(|s| {
                let m = 4.0 * s.radius_px;
                s.center_px.0 > -m
                    && s.center_px.0 < WIDTH as f64 + m
                    && s.center_px.1 > -m
                    && s.center_px.1 < HEIGHT as f64 + m
            })
            .collect();
        let hidden = self.faults.tip_hidden_inside && {
            let (plane, _) = self.plane_z();
            let h_px = (tip.z_um - plane) / UM_PER_PX;
            embryos_inside(&embryos, (tip.px[0], tip.px[1]), h_px)
        };
        let pipette = (!hidden).then(|| Pipette {
            tip_px: (tip.px[0], tip.px[1]),
            angle_deg: self.pipette_angle_deg,
            tip_diameter_px: 20.0 / UM_PER_PX,
            taper_deg: 3.5,
            defocus_um: self.focus_z_um - tip.z_um,
        });
        Scene {
            width: WIDTH,
            height: HEIGHT,
            um_per_px: UM_PER_PX,
            embryos,
            illumination: self.illumination.clone(),
            glass_edge,
            shadows,
            noise_sigma: self.noise_sigma,
            seed: self.seed,
            pipette,
        }
    }

    /// The scene with the tip where it is now. With `commit`, chorions the tip
    /// has pushed in past their limit give way first (an observation for the
    /// ground truth passes `false`, so looking changes nothing).
    fn settle(&mut self, tip: &TipNow, commit: bool) -> (Scene, Vec<usize>) {
        let ids = self.in_view();
        let mut scene = self.scene(tip, &ids);
        if commit {
            let (plane, _) = self.plane_z();
            let h_px = (tip.z_um - plane) / UM_PER_PX;
            for (k, &id) in ids.iter().enumerate() {
                if scene.embryos[k].pierced {
                    continue;
                }
                let depth = scene.embryos[k].press_depth_px((tip.px[0], tip.px[1]), h_px);
                if depth.is_some_and(|d| d * UM_PER_PX >= self.embryos[id].pierce_um) {
                    self.embryos[id].spec.pierced = true;
                    scene.embryos[k].pierced = true;
                }
            }
        }
        (scene, ids)
    }

    /// Renders the camera's frame number `frame` into `out`.
    pub(crate) fn grab(&mut self, frame: u64, out: &mut Vec<u8>) {
        self.referee();
        self.last_frame = Some(frame);
        let tip = self.sample_tip(Some(frame));
        let (scene, _) = self.settle(&tip, true);
        let (plane, _) = self.plane_z();
        let defocus = self.focus_z_um - plane;
        match self.renderer.as_mut() {
            Some(r) => r.set_scene(scene),
            None => self.renderer = Some(Renderer::new(scene)),
        }
        if let Some(r) = self.renderer.as_mut() {
            r.render(defocus, frame, out);
        }
    }

    /// Fires the injector at time `t_ns`: records where the tip really is and
    /// deposits a bolus when it is inside a pierced embryo.
    pub(crate) fn inject(&mut self, t_ns: Nanos, pressure_kpa: f64, duration_ms: f64) -> Injection {
        self.referee();
        let tip = self.sample_tip(self.last_frame);
        let (scene, ids) = self.settle(&tip, true);
        let (plane, _) = self.plane_z();
        let height_um = tip.z_um - plane;
        let h_px = height_um / UM_PER_PX;
        let p = (tip.px[0], tip.px[1]);
        let mut hit: Option<(usize, Region)> = None;
        for (k, e) in scene.embryos.iter().enumerate() {
            let region = e.region_at(p, h_px);
            if region != Region::Outside {
                hit = Some((ids[k], region));
                break;
            }
        }
        // Pressed against a chorion that held: the sample stays outside it.
        let hit = hit.map(|(id, r)| {
            if self.embryos[id].spec.pierced {
                (id, r)
            } else {
                (id, Region::Chorion)
            }
        });
        if let Some((id, r)) = hit {
            if matches!(r, Region::Yolk | Region::Cap | Region::PerivitellineSpace) && duration_ms > 0.0 {
                let (cx, cy) = self.to_px(self.embryos[id].center_um);
                let e = &mut self.embryos[id];
                let (yx, yy) = (e.spec.yolk_offset_px.0, e.spec.yolk_offset_px.1);
                e.spec.injected = true;
                e.spec.bolus_offset_px = (p.0 - (cx + yx), p.1 - (cy + yy));
            }
        }
        let near = hit.and_then(|(id, _)| ids.iter().position(|&i| i == id).map(|k| &scene.embryos[k]));
        let inj = Injection {
            t_ns,
            center_error_px: near.map(|e| (p.0 - e.center_px.0).hypot(p.1 - e.center_px.1)),
            chorion_diameter_px: near.map(|e| e.chorion_diameter_px),
            embryo: hit.map(|h| h.0),
            site: hit.map(|h| h.1).unwrap_or(Region::Outside),
            tip_px: tip.px,
            manipulator_um: tip.manip,
            height_um,
            pressure_kpa,
            duration_ms,
        };
        self.injections.push(inj.clone());
        inj
    }

    /// The ground truth now.
    pub(crate) fn truth(&mut self) -> Truth {
        self.referee();
        let tip = self.peek_tip();
        let (scene, ids) = self.settle(&tip, false);
        let (focal_z_um, focusable) = self.plane_z();
        let embryos = scene
            .embryos
            .iter()
            .zip(&ids)
            .map(|(e, &id)| {
                let (a, b) = e.semi_axes_px();
                let r = a + 0.5 * e.chorion_thickness_px;
                let (yx, yy) = e.yolk_center_px();
                TrueEmbryo {
                    id,
                    center_px: [e.center_px.0, e.center_px.1],
                    axes_px: [2.0 * a, 2.0 * b],
                    angle_deg: e.angle_deg,
                    yolk_center_px: [yx, yy],
                    yolk_diameter_px: e.yolk_diameter_px,
                    dead: e.dead,
                    target: self.embryos[id].target,
                    whole: e.center_px.0 - r >= 0.0
                        && e.center_px.0 + r <= WIDTH as f64
                        && e.center_px.1 - r >= 0.0
                        && e.center_px.1 + r <= HEIGHT as f64,
                    pierced: e.pierced,
                    injected: e.injected,
                }
            })
            .collect();
        Truth {
            stage_um: self.stage_um,
            field: self.current_field(),
            focal_z_um,
            focusable,
            focus_z_um: self.focus_z_um,
            embryos,
            tip_px: tip.px,
            tip_z_um: tip.z_um,
            tip_in_view: tip.px[0] >= 0.0
                && tip.px[0] < WIDTH as f64
                && tip.px[1] >= 0.0
                && tip.px[1] < HEIGHT as f64,
            mapping: self.mapping.clone(),
            injections: self.injections.clone(),
            contacts: self.referee.contacts.clone(),
            moves_checked: self.referee.moves_checked,
            moves_unchecked: self.referee.moves_dropped,
            pierced_without_sample: self.pierced_without_sample(),
        }
    }
}

/// True when the point `p` at `h_px` above the embryos' plane lies inside one of `embryos`.
fn embryos_inside(embryos: &[EmbryoSpec], p: (f64, f64), h_px: f64) -> bool {
    embryos
        .iter()
        .any(|e| !matches!(e.region_at(p, h_px), Region::Outside | Region::Chorion))
}

/// The hidden mapping: a few degrees of rotation, 0.5 px/um with a few %
/// error, the tip starting on the right of the field, above the embryos.
fn hidden_mapping(
    rng: &mut Rng,
    start: [f64; 3],
    tip0: [f64; 2],
    focal_z: f64,
    opts: &SimOptions,
) -> Mapping {
    let rot = rng.range(2.0, 5.0) * if rng.chance(0.5) { 1.0 } else { -1.0 };
    let scale = (1.0 / UM_PER_PX) * (1.0 + rng.range(-0.04, 0.04));
    let aniso = rng.range(-0.01, 0.01);
    let (c, s) = (rot.to_radians().cos(), rot.to_radians().sin());
    let matrix = [
        [scale * (1.0 + aniso) * c, -scale * (1.0 - aniso) * s],
        [scale * (1.0 + aniso) * s, scale * (1.0 - aniso) * c],
    ];
    let offset_px = [
        tip0[0] - (matrix[0][0] * start[0] + matrix[0][1] * start[1]),
        tip0[1] - (matrix[1][0] * start[0] + matrix[1][1] * start[1]),
    ];
    let tip_z0 = focal_z.min(FOCUS_RANGE_UM.1) + rng.range(START_HEIGHT_MIN_UM, 600.0);
    let (backlash_um, warp) = if opts.faults.bad_calibration {
        (rng.range(25.0, 50.0), rng.range(2.0e-5, 4.0e-5))
    } else {
        (0.0, 0.0)
    };
    Mapping {
        matrix,
        offset_px,
        rotation_deg: rot,
        scale_px_per_um: scale,
        z_offset_um: tip_z0 - start[2],
        backlash_um,
        warp_px_per_um2: warp,
        start_um: start,
    }
}
