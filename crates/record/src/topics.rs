//! The topic names of a microinjection run, shared by the writer (the run
//! loop), the reader (`microinject replay`) and the checks, so that a typo
//! cannot split one stream into two.

/// Everything the run was made with, its first message (JSON `microinject.RunConfig`).
pub const RUN_CONFIG: &str = "/run/config";
/// Camera frames (`foxglove.RawImage`, mono8).
pub const CAMERA_IMAGE: &str = "/camera/image";
/// What the vision found in the frame of the same time (`foxglove.ImageAnnotations`).
pub const VISION_ANNOTATIONS: &str = "/vision/annotations";
/// The embryos detected in a frame, with the exact numbers (JSON `microinject.Detections`).
pub const VISION_DETECTIONS: &str = "/vision/detections";
/// Focus score against focus-drive z (JSON `microinject.FocusScore`).
pub const FOCUS_SCORE: &str = "/focus/score";
/// Manipulator position in um (JSON `microinject.Position`).
pub const MANIPULATOR_POSITION: &str = "/manipulator/position";
/// Visual-servo error in px (JSON `microinject.ServoError`).
pub const SERVO_ERROR: &str = "/servo/error";
/// Every byte exchange with the MP-285 (JSON `microinject.Wire`).
pub const MP285_WIRE: &str = "/mp285/wire";
/// Injection pulses (JSON `microinject.Injection`).
pub const INJECTOR: &str = "/injector";
/// State changes and outcomes of the sequence (JSON `microinject.Event`).
pub const EVENTS: &str = "/events";
/// Human-readable log lines (`foxglove.Log`).
pub const LOG: &str = "/log";
/// The simulator's ground truth (where each shot really went): only in
/// simulated runs, never mixed into what a device reported.
pub const SIM_TRUTH: &str = "/sim/truth";

/// The wire topic of a device: `/<device>/wire` (so "mp285" gives [`MP285_WIRE`]).
pub fn wire(device: &str) -> String {
    format!("/{device}/wire")
}

#[cfg(test)]
mod tests {
    #[test]
    fn mp285_wire_topic_matches_the_constant() {
        assert_eq!(super::wire("mp285"), super::MP285_WIRE);
        assert_eq!(super::wire("injector"), "/injector/wire");
    }
}
