//! The simulated manipulator keeps the envelope it is given, as the real
//! driver does: a move outside it is refused before a byte is sent.

use super::*;
use rig::{FocusDrive, Manipulator};

#[test]
fn the_configured_envelope_is_the_drivers_and_refuses_moves_beyond_it() {
    let envelope = [(-2000.0, 2000.0), (-2000.0, 2000.0), (0.0, 1.0)];
    let opts = SimOptions {
        envelope_um: envelope,
        ..SimOptions::default()
    };
    let mut rig = SimRig::new(5, &opts).expect("sim");
    assert_eq!(rig.manipulator.envelope_um(), envelope);
    let start = rig.mp285().position_um();
    let sent = rig.mp285().commands().len();
    let err = rig
        .manipulator
        .move_to_um([start[0], start[1], 1093.0])
        .expect_err("z beyond the envelope");
    assert_eq!(rig::Error::kind(&err), rig::ErrorKind::OutOfRange, "{err}");
    assert_eq!(rig.mp285().position_um(), start, "the controller did not move");
    assert_eq!(rig.mp285().commands().len(), sent, "no command was sent");
    rig.manipulator
        .move_to_um([start[0], start[1], 0.5])
        .expect("inside the envelope");
    let z = rig.mp285().position_um()[2];
    assert!((z - 0.5).abs() < 0.05, "at {z} (to the microstep)");
    // The default is the driver's own.
    let plain = SimRig::new(5, &SimOptions::default()).expect("sim");
    assert_eq!(
        plain.manipulator.envelope_um(),
        mp285::Config::default().envelope_um
    );
}

#[test]
fn refusals_echo_numbers_in_a_few_characters() {
    let mut rig = SimRig::new(1, &SimOptions::default()).expect("sim");
    let err = rig.focus.move_z_um(1e300).expect_err("far beyond the drive");
    let text = err.to_string();
    assert!(text.contains("1e300"), "{text}");
    assert!(text.len() < 80, "{} characters: {text}", text.len());
}
