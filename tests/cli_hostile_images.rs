//! Hostile image files on the command line: a 389 KB PNG that claims
//! 20000 x 20000 pixels, `/dev/zero`, a FIFO fed without end, and JPEGs and
//! PNGs cut short. Each command finishes within 10 s under a 1 GiB address
//! space (RLIMIT_AS) with one clear line and a non-zero exit, never a panic,
//! an abort or a frame made up from half a file. The peak resident memory
//! of each run is printed (`cargo test --test cli_hostile_images -- --nocapture`).

mod capped;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::{Duration, Instant};

use capped::capped;

/// The address-space cap of every run, MiB.
const CAP_MB: u64 = 1024;
/// The longest any run may take.
const WITHIN: Duration = Duration::from_secs(10);

fn testdata(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("testdata/embryos")
        .join(name)
}

/// Writes a grey PNG of `side` x `side` zeros, deflated by Python's zlib a
/// row at a time (the file is a few hundred KB; the pixels would be 400 MB).
fn huge_png(path: &Path, side: u32) {
    let script = r#"
import struct, sys, zlib
path, side = sys.argv[1], int(sys.argv[2])
def chunk(kind, data):
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
z = zlib.compressobj(6)
row = bytes(side + 1)
idat = b"".join(z.compress(row) for _ in range(side)) + z.flush()
ihdr = struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)
with open(path, "wb") as f:
    f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b""))
"#;
    let o = std::process::Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(path)
        .arg(side.to_string())
        .output()
        .expect("python3 runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Runs the binary capped; checks time, memory, no panic or abort, a non-zero exit.
fn hostile(what: &str, args: &[&str]) -> (Output, String) {
    let start = Instant::now();
    let (o, rss) = capped(args, CAP_MB);
    let took = start.elapsed();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    eprintln!(
        "{what}: {:.2} s, peak RSS {rss:.1} MiB, exit {:?}",
        took.as_secs_f64(),
        o.status.code()
    );
    assert!(took < WITHIN, "{what} took {took:?}");
    assert!(rss < CAP_MB as f64, "{what}: {rss} MiB");
    assert!(
        !stderr.contains("panicked") && !stderr.contains("memory allocation"),
        "{what}: {stderr}"
    );
    assert!(
        o.status.code().is_some_and(|c| c != 0),
        "{what}: {:?}\n{stderr}",
        o.status
    );
    (o, stderr)
}

#[test]
fn a_png_claiming_20000_by_20000_pixels_is_refused_by_detect_tip_and_threshold() {
    let dir = tempfile::tempdir().expect("temp dir");
    let big = dir.path().join("big.png");
    huge_png(&big, 20_000);
    let size = std::fs::metadata(&big).expect("written").len();
    assert!(size < 1 << 20, "{size} bytes");
    let big = big.to_str().expect("utf-8");
    let template = testdata("three.png");
    let template = template.to_str().expect("utf-8");
    let out = dir.path().join("mask.png");
    let runs: [(&str, Vec<&str>); 5] = [
        ("detect", vec!["detect", big]),
        (
            "detect --annotate",
            vec!["detect", big, "--annotate", dir.path().to_str().expect("utf-8")],
        ),
        (
            "tip (image)",
            vec!["tip", big, "--template", template, "--tip-offset", "5,5"],
        ),
        (
            "tip (template)",
            vec!["tip", template, "--template", big, "--tip-offset", "5,5"],
        ),
        (
            "threshold",
            vec![
                "threshold",
                big,
                "--block",
                "31",
                "--param1",
                "5",
                "-o",
                out.to_str().expect("utf-8"),
            ],
        ),
    ];
    for (what, args) in runs {
        let (_, stderr) = hostile(what, &args);
        assert!(
            stderr
                .contains("big.png: cannot decode: 20000x20000 pixels is larger than the 8192x8192 accepted"),
            "{what}: {stderr}"
        );
        assert_eq!(stderr.trim_end().lines().count(), 1, "{what}: one line: {stderr}");
    }
    assert!(!out.exists(), "no mask is written for a refused image");
}

#[test]
fn dev_zero_and_an_endless_fifo_are_refused_without_reading_forever() {
    let (_, stderr) = hostile("detect /dev/zero", &["detect", "/dev/zero"]);
    assert!(
        stderr.contains("/dev/zero: cannot decode: not a PNG, JPEG or TIFF image"),
        "{stderr}"
    );

    // A FIFO that says PNG and then never ends: read up to the file cap, then refused.
    let dir = tempfile::tempdir().expect("temp dir");
    let fifo = dir.path().join("frames.png");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo runs");
    assert!(made.success());
    let writer = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            let Ok(mut f) = std::fs::OpenOptions::new().write(true).open(&fifo) else {
                return 0u64;
            };
            let mut sent = 0u64;
            let mut block = b"\x89PNG\r\n\x1a\n".to_vec();
            block.resize(1 << 16, 0);
            // Until the reader gives up and the pipe breaks.
            while f.write_all(&block).is_ok() {
                sent += block.len() as u64;
                block[..8].fill(0);
            }
            sent
        })
    };
    let (_, stderr) = hostile("detect FIFO", &["detect", fifo.to_str().expect("utf-8")]);
    assert!(
        stderr.contains("frames.png: larger than the 256 MiB allowed"),
        "{stderr}"
    );
    let sent = writer.join().expect("writer");
    assert!(sent > 256 << 20, "{sent} bytes were offered");
}

#[test]
fn a_jpeg_or_png_cut_short_is_an_error_not_a_frame() {
    let dir = tempfile::tempdir().expect("temp dir");
    let frame = devices::imagefile::load_gray(&testdata("three.png")).expect("bundled frame");
    let img = image::GrayImage::from_raw(frame.width as u32, frame.height as u32, frame.data).expect("fits");
    let jpeg = dir.path().join("whole.jpg");
    img.save(&jpeg).expect("jpeg");
    // The whole JPEG is a frame with its embryos.
    // The bundled frames are at 4 um/px.
    let (o, _) = capped(
        &["detect", jpeg.to_str().expect("utf-8"), "--um-per-px", "4"],
        CAP_MB,
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && stdout.contains("3 embryos"), "{stdout}");
    for (name, whole) in [
        ("half.jpg", std::fs::read(&jpeg)),
        ("half.png", std::fs::read(testdata("three.png"))),
    ] {
        let whole = whole.expect("read");
        let cut = dir.path().join(name);
        std::fs::write(&cut, &whole[..whole.len() / 2]).expect("write");
        let (o, stderr) = hostile(
            name,
            &["detect", cut.to_str().expect("utf-8"), "--um-per-px", "4"],
        );
        assert!(
            stderr.contains(&format!("{name}: cannot decode: truncated")),
            "{stderr}"
        );
        assert!(
            o.stdout.is_empty(),
            "no result for half a file: {}",
            String::from_utf8_lossy(&o.stdout)
        );
    }
}
