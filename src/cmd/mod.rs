//! One module per subcommand; each has `Args` (clap) and `run(Args)`.

pub mod autofocus;
pub mod detect;
pub mod doctor;
pub mod focus;
pub mod mp285;
pub mod mp285_sim;
pub mod recover;
pub mod replay;
pub mod rig_sim;
pub mod run;
pub mod serve;
pub mod threshold;
pub mod tip;
