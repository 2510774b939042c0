//! The simulated rig's timing model, in one table: every speed,
//! acceleration, settle time, serial rate, camera exposure and readout the
//! simulated devices obey, each with where its figure comes from. A figure
//! marked "assumed" is a typical value for such a device, not a
//! measurement of the paper's rig; change it here and every simulated
//! device follows.

use mp285::sim::Ramp;

/// One entry of the table, for people: the quantity, its value with unit, and its source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Entry {
    /// What it is.
    pub quantity: &'static str,
    /// The value in the unit named by `unit`.
    pub value: f64,
    /// The unit.
    pub unit: &'static str,
    /// Where the figure comes from.
    pub source: &'static str,
}

/// Camera frame period, ns: 25 fps (RIG.md: the sensor's 1280 x 1024 mono8 at 25 fps).
pub const FRAME_NS: u64 = 40_000_000;
/// Exposure of one frame, ns (assumed: bright field at 4x needs a few ms; 10 ms).
pub const EXPOSURE_NS: u64 = 10_000_000;
/// From the end of the exposure until the frame is in memory, ns (assumed:
/// 1.3 MB over USB at about 60 MB/s).
pub const READOUT_NS: u64 = 22_000_000;

// A frame is exposed and read out within its period: 25 fps holds.
const _: () = assert!(EXPOSURE_NS + READOUT_NS <= FRAME_NS);

/// MP-285 top speed used by the job, um/s (RIG.md: 3000-6550 um/s coarse;
/// the audited limit of the rig's moves is 3000 um/s).
pub const MP285_SPEED_UM_S: f64 = 3000.0;
/// MP-285 top speed in fine resolution, um/s (RIG.md: at most about 1310).
pub const MP285_FINE_SPEED_UM_S: f64 = 1310.0;
/// MP-285 acceleration, um/s^2 (assumed: 3000 um/s reached in 0.1 s; the
/// controller ramps its steppers, no figure at hand).
pub const MP285_ACCEL_UM_S2: f64 = 30_000.0;
/// Time on the MP-285's serial line per byte, ns (RIG.md: 9600 baud 8N1, 10 bits a byte).
pub const MP285_BYTE_NS: u64 = 1_041_667;
/// MP-285 time from a command's CR to its first reply byte, ns (assumed: 1 ms).
pub const MP285_LATENCY_NS: u64 = 1_000_000;
/// Gap the host leaves between MP-285 commands, ns (RIG.md quirk: about 2 ms).
pub const MP285_COMMAND_GAP_NS: u64 = 2_000_000;

/// Focus drive top speed, um/s (assumed: a motorised fine focus, 5 mm/s).
pub const FOCUS_SPEED_UM_S: f64 = 5_000.0;
/// Focus drive acceleration, um/s^2 (assumed: 5 mm/s reached in 0.05 s).
pub const FOCUS_ACCEL_UM_S2: f64 = 100_000.0;
/// Focus drive settling after a move, ns (assumed: 10 ms).
pub const FOCUS_SETTLE_NS: u64 = 10_000_000;

/// Dish stage top speed, um/s (assumed: a motorised XY stage, 10 mm/s).
pub const STAGE_SPEED_UM_S: f64 = 10_000.0;
/// Dish stage acceleration, um/s^2 (assumed: 10 mm/s reached in 0.1 s).
pub const STAGE_ACCEL_UM_S2: f64 = 100_000.0;
/// Dish stage settling after a move, ns (assumed: 50 ms for the medium to calm).
pub const STAGE_SETTLE_NS: u64 = 50_000_000;

/// Injector command to its `OK`, ns (the valve box's line protocol at 9600
/// baud: `P <ms>\n` out, `OK\n` back, about 10 bytes with its latency).
pub const INJECTOR_REPLY_NS: u64 = 4_000_000;

/// The MP-285's move profile at `speed_um_s`.
pub fn mp285_ramp(speed_um_s: f64) -> Ramp {
    Ramp::new(speed_um_s, Some(MP285_ACCEL_UM_S2))
}

/// The focus drive's move profile.
pub fn focus_ramp() -> Ramp {
    Ramp::new(FOCUS_SPEED_UM_S, Some(FOCUS_ACCEL_UM_S2))
}

/// The stage's move profile (per axis; the axes move together, the longer one sets the time).
pub fn stage_ramp() -> Ramp {
    Ramp::new(STAGE_SPEED_UM_S, Some(STAGE_ACCEL_UM_S2))
}

/// The simulated MP-285 controller with this table's serial timing and acceleration.
pub fn mp285_config() -> mp285::sim::SimConfig {
    mp285::sim::SimConfig {
        byte_ns: MP285_BYTE_NS,
        latency_ns: MP285_LATENCY_NS,
        accel_um_s2: Some(MP285_ACCEL_UM_S2),
        ..mp285::sim::SimConfig::default()
    }
}

/// The whole table, for the README and the sweep's report.
pub fn table() -> Vec<Entry> {
    let e = |quantity, value, unit, source| Entry {
        quantity,
        value,
        unit,
        source,
    };
    let ms = |ns: u64| ns as f64 * 1e-6;
    vec![
        e("camera frame period", ms(FRAME_NS), "ms", "RIG.md: 25 fps"),
        e(
            "camera exposure",
            ms(EXPOSURE_NS),
            "ms",
            "assumed: bright field at 4x",
        ),
        e(
            "camera readout and transfer",
            ms(READOUT_NS),
            "ms",
            "assumed: 1.3 MB over USB",
        ),
        e(
            "MP-285 top speed",
            MP285_SPEED_UM_S,
            "um/s",
            "RIG.md: 3000-6550 coarse; audited limit 3000",
        ),
        e(
            "MP-285 top speed, fine",
            MP285_FINE_SPEED_UM_S,
            "um/s",
            "RIG.md: about 1310",
        ),
        e(
            "MP-285 acceleration",
            MP285_ACCEL_UM_S2,
            "um/s^2",
            "assumed: 0.1 s to top speed",
        ),
        e(
            "MP-285 serial byte",
            ms(MP285_BYTE_NS),
            "ms",
            "RIG.md: 9600 baud 8N1",
        ),
        e("MP-285 reply latency", ms(MP285_LATENCY_NS), "ms", "assumed"),
        e(
            "MP-285 command gap",
            ms(MP285_COMMAND_GAP_NS),
            "ms",
            "RIG.md: about 2 ms between commands",
        ),
        e(
            "focus drive top speed",
            FOCUS_SPEED_UM_S,
            "um/s",
            "assumed: motorised fine focus",
        ),
        e(
            "focus drive acceleration",
            FOCUS_ACCEL_UM_S2,
            "um/s^2",
            "assumed: 0.05 s to top speed",
        ),
        e("focus drive settle", ms(FOCUS_SETTLE_NS), "ms", "assumed"),
        e(
            "stage top speed",
            STAGE_SPEED_UM_S,
            "um/s",
            "assumed: motorised XY stage",
        ),
        e(
            "stage acceleration",
            STAGE_ACCEL_UM_S2,
            "um/s^2",
            "assumed: 0.1 s to top speed",
        ),
        e(
            "stage settle",
            ms(STAGE_SETTLE_NS),
            "ms",
            "assumed: the medium calms",
        ),
        e(
            "injector command to OK",
            ms(INJECTOR_REPLY_NS),
            "ms",
            "9600 baud line protocol",
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_names_a_source_for_every_figure() {
        let t = table();
        assert!(t.len() >= 16);
        for e in &t {
            assert!(e.value.is_finite() && e.value > 0.0, "{e:?}");
            assert!(!e.source.is_empty() && !e.unit.is_empty(), "{e:?}");
        }
        // Moves ramp: a 3 mm MP-285 move takes longer than at full speed throughout.
        assert!(mp285_ramp(MP285_SPEED_UM_S).duration_s(3000.0) > 1.0);
    }
}
