//! `microinject rig-sim`: the simulated world behind real interfaces, a
//! hardware-in-the-loop rig. The manipulator, the focus drive and the stage
//! are MP-285 controllers on pseudo-terminals, the injector a command box
//! on another, the camera a `stream` camera on 127.0.0.1 (`sim::hil`).
//! Once every device is up it writes a rig file naming them (and the tip
//! template, a crop of the simulated pipette, beside it), so `run --config`
//! and `serve --config` drive it through the real drivers; it serves until
//! SIGTERM or SIGINT and then prints its ground truth as one JSON line.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context as _;
use sim::hil::HilRig;
use sim::SimOptions;

use crate::signal;

/// Most embryos: their fields must fit the MP-285 stage's travel.
const MAX_EMBRYOS: usize = 20;

/// Arguments of `microinject rig-sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Seed of the simulated dish.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Embryos in the dish (1-20).
    #[arg(long, default_value_t = 4)]
    pub embryos: usize,
    /// Write the rig file naming the devices here (and the tip template beside it).
    #[arg(long, value_name = "PATH")]
    pub write_config: PathBuf,
}

/// The rig file of a running HIL rig.
fn rig_file(rig: &HilRig, seed: u64, embryos: usize, template: &str) -> String {
    let fields: Vec<String> = rig
        .fields_um()
        .iter()
        .map(|f| format!("[{:.1}, {:.1}]", f[0], f[1]))
        .collect();
    let (ox, oy) = sim::TIP_OFFSET;
    format!(
        "# Written by `microinject rig-sim --seed {seed} --embryos {embryos}`: a simulated rig\n\
         # behind real interfaces. Valid while that process runs.\n\n\
         [camera]\nkind = \"stream\"\naddress = \"{camera}\"\nwidth = {w}\nheight = {h}\n\n\
         [manipulator]\nkind = \"mp285\"\nport = \"{manip}\"\n\
         envelope_x_um = [-12500.0, 12500.0]\nenvelope_y_um = [-12500.0, 12500.0]\nenvelope_z_um = [-12500.0, 12500.0]\n\n\
         [focus]\nkind = \"mp285\"\nport = \"{focus}\"\naxis = \"z\"\nrange_um = [{flo:.1}, {fhi:.1}]\nspeed_um_s = 3000.0\n\n\
         [stage]\nkind = \"mp285\"\nport = \"{stage}\"\nspeed_um_s = 3000.0\nfields_um = [{fields}]\n\n\
         [injector]\nkind = \"command\"\nport = \"{injector}\"\n\n\
         [optics]\num_per_px = {um_per_px:.1}\nna = {na}\n\n\
         [tip]\ntemplate = \"{template}\"\noffset = [{ox}, {oy}]\n",
        camera = rig.camera_address(),
        w = sim::WIDTH,
        h = sim::HEIGHT,
        manip = rig.manipulator_port(),
        focus = rig.focus_port(),
        flo = sim::FOCUS_RANGE_UM.0,
        fhi = sim::FOCUS_RANGE_UM.1,
        stage = rig.stage_port(),
        fields = fields.join(", "),
        injector = rig.injector_port(),
        um_per_px = sim::UM_PER_PX,
        na = sim::NA,
    )
}

/// Writes `text` to `path` whole: a reader never sees half a file.
fn write_whole(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if !(1..=MAX_EMBRYOS).contains(&args.embryos) {
        anyhow::bail!("--embryos {}: must be between 1 and {MAX_EMBRYOS}", args.embryos);
    }
    let watch = signal::watch().context("cannot watch SIGINT and SIGTERM")?;
    let opts = SimOptions {
        embryos: args.embryos,
        ..SimOptions::default()
    };
    let rig = HilRig::start(args.seed, &opts).context("cannot start the simulated devices")?;
    let path = &args.write_config;
    let stem = path
        .file_stem()
        .map_or("rig".into(), |s| s.to_string_lossy().into_owned());
    let template_name = format!("{stem}-tip.png");
    let template_path = path.with_file_name(&template_name);
    let template = sim::tip_template()?;
    devices::imagefile::save_gray_png(&template_path, &template.view())
        .with_context(|| format!("cannot write the tip template {}", template_path.display()))?;
    let text = rig_file(&rig, args.seed, args.embryos, &template_name);
    write_whole(path, text.as_bytes())?;
    eprintln!(
        "rig-sim: seed {}, {} embryos; manipulator {}, focus {}, stage {}, injector {}, camera {}; \
         rig file {}; stop with Ctrl-C or SIGTERM",
        args.seed,
        args.embryos,
        rig.manipulator_port(),
        rig.focus_port(),
        rig.stage_port(),
        rig.injector_port(),
        rig.camera_address(),
        path.display()
    );
    while watch.caught().is_none() {
        std::thread::sleep(Duration::from_millis(50));
    }
    let truth = rig.finish();
    let mut out = std::io::stdout().lock();
    writeln!(out, "{}", truth.json_line())?;
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}
