//! The states of the injection sequence, in the order a run visits them.

/// One state of the sequence; the job moves through them explicitly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum State {
    /// Setting the manipulator speed and reading where everything is.
    Prepare,
    /// Moving the dish to the next field of view.
    MoveStage,
    /// The two-phase autofocus on the field.
    Autofocus,
    /// Bringing the pipette tip into the focal plane.
    TipToFocus,
    /// Fitting the image <-> manipulator map.
    Calibrate,
    /// Detecting the embryos in the field.
    Detect,
    /// Finding the tip and re-checking the map's offset before an embryo.
    LocateTip,
    /// Driving the tip to the approach point beside the embryo.
    Approach,
    /// Pushing through the chorion to the yolk target, with visual correction.
    Penetrate,
    /// Firing the injector.
    Inject,
    /// Pulling the tip back out of the embryo.
    Withdraw,
    /// Every field done.
    Done,
    /// Stopped early because going on was unsafe.
    SafeStop,
}

impl State {
    /// The state's name as shown in progress lines and logs.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Prepare => "prepare",
            Self::MoveStage => "move-stage",
            Self::Autofocus => "autofocus",
            Self::TipToFocus => "tip-to-focus",
            Self::Calibrate => "calibrate",
            Self::Detect => "detect",
            Self::LocateTip => "locate-tip",
            Self::Approach => "approach",
            Self::Penetrate => "penetrate",
            Self::Inject => "inject",
            Self::Withdraw => "withdraw",
            Self::Done => "done",
            Self::SafeStop => "safe-stop",
        }
    }
}
