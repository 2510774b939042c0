//! Writes the pipette-tip test scenes (from the independent `altsim` model)
//! as binary PGM files, with `cases.txt` describing them, for the OpenCV
//! golden script:
//!
//! ```sh
//! cargo run -p vision --example tip_frames -- /tmp/tip_frames
//! python3 testdata/golden/make_tip.py /tmp/tip_frames
//! ```

#[path = "../tests/tip_scenes/mod.rs"]
mod tip_scenes;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

fn write_pgm(path: &Path, data: &[u8], w: usize, h: usize) -> std::io::Result<()> {
    let mut f = std::fs::File::create(path)?;
    write!(f, "P5\n{w} {h}\n255\n")?;
    f.write_all(data)
}

fn main() -> ExitCode {
    let Some(dir) = std::env::args_os().nth(1).map(PathBuf::from) else {
        eprintln!("usage: tip_frames DIR");
        return ExitCode::from(2);
    };
    let run = || -> std::io::Result<()> {
        std::fs::create_dir_all(&dir)?;
        let mut list = String::from("# name kind w h tw th off_x off_y tip_x tip_y frame_fnv templ_fnv\n");
        for c in tip_scenes::cases() {
            write_pgm(&dir.join(format!("{}.pgm", c.name)), &c.frame, c.w, c.h)?;
            write_pgm(&dir.join(format!("{}_t.pgm", c.name)), &c.templ, c.tw, c.th)?;
            list.push_str(&format!(
                "{} {} {} {} {} {} {} {} {} {} {:016x} {:016x}\n",
                c.name,
                c.kind,
                c.w,
                c.h,
                c.tw,
                c.th,
                c.offset.0,
                c.offset.1,
                c.tip.0,
                c.tip.1,
                tip_scenes::fnv(&c.frame),
                tip_scenes::fnv(&c.templ)
            ));
        }
        std::fs::write(dir.join("cases.txt"), list)
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tip_frames: {}: {e}", dir.display());
            ExitCode::FAILURE
        }
    }
}
