//! The rig-file parser, fuzzed within `cargo test` (a few seconds): every
//! file under `testdata/fuzz/rigfile/` is replayed, then mutations of it and
//! of `rig.example.toml`. No input may panic; a refusal is one line naming
//! the file and never echoes a number hundreds of digits long; a file that
//! is taken makes a job that validates, with an envelope inside the MP-285's
//! travel and a fine step within its range.

use std::path::Path;

use config::{ConfigError, RigConfig, MP285_TRAVEL_UM};

const FILE: &str = "/nonexistent-fuzz/rig.toml";

/// Only relative templates (nowhere under the made-up directory) or
/// `/dev/zero` are read: a mutation must not open a terminal or a serial port.
fn reads_only_harmless_files(text: &str) -> bool {
    let Ok(doc) = text.parse::<toml::Table>() else {
        return true;
    };
    match doc
        .get("tip")
        .and_then(|t| t.get("template"))
        .and_then(|v| v.as_str())
    {
        Some(t) => t == "/dev/zero" || (Path::new(t).is_relative() && !t.contains("..")),
        None => true,
    }
}

/// The longest run of digits in `s`.
fn longest_digits(s: &str) -> usize {
    s.split(|c: char| !c.is_ascii_digit())
        .map(str::len)
        .max()
        .unwrap_or(0)
}

fn harness(bytes: &[u8]) -> fuzzkit::Verdict {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return Ok(false);
    };
    if !reads_only_harmless_files(text) {
        return Ok(false);
    }
    match RigConfig::from_toml(text, Path::new(FILE)) {
        Ok(cfg) => {
            cfg.job_config()
                .validate()
                .map_err(|e| format!("a file that was taken makes an invalid job: {e}"))?;
            for (lo, hi) in cfg.manipulator.envelope_um() {
                if !(lo < hi && lo >= -MP285_TRAVEL_UM && hi <= MP285_TRAVEL_UM) {
                    return Err(format!("envelope [{lo}, {hi}] taken"));
                }
            }
            let a = &cfg.autofocus;
            if !(a.fine_um >= 0.1 && a.fine_um < cfg.optics.depth_of_field_um() && a.fine_um <= a.coarse_um) {
                return Err(format!("fine step {} taken", a.fine_um));
            }
            Ok(true)
        }
        Err(e) => {
            let line = e.to_string();
            if line.contains('\n') {
                return Err(format!("a refusal on two lines: {line:?}"));
            }
            if !line.starts_with(FILE) {
                return Err(format!("a refusal that does not name the file: {line}"));
            }
            // Digits the input did not hold came from printing a number in full.
            if longest_digits(&line) > 24 && longest_digits(&line) > longest_digits(text) {
                return Err(format!("a number printed in full: {line}"));
            }
            if matches!(e, ConfigError::Read { .. } | ConfigError::Write { .. }) {
                return Err(format!("parsing text reported file I/O: {line}"));
            }
            Ok(false)
        }
    }
}

#[test]
fn the_rig_file_parser_survives_its_corpus_and_mutations_of_it() {
    let seeds = vec![include_bytes!("../../../rig.example.toml").to_vec()];
    let tokens: &[&[u8]] = &[
        b"[",
        b"]",
        b"=",
        b",",
        b"\n",
        b"\"",
        b"#",
        b"[camera]\n",
        b"[tip]\n",
        b"[calibration]\n",
        b"1e308",
        b"-1e-300",
        b"nan",
        b"inf",
        b"-0.0",
        b"0",
        b"18446744073709551616",
        b"[0.0, 1.0, 2.0]",
        b"kind = \"mp285\"\n",
        b"kind = \"zstack\"\n",
        b"\xc3\xa9",
    ];
    let campaign = fuzzkit::Campaign::new("rigfile").max_len(8192).tokens(tokens);
    let n = 150_000;
    let out = campaign.run(harness, n, seeds);
    let m = out.mutations;
    eprintln!(
        "rigfile: {} corpus files, {} of {m} mutations parsed",
        out.corpus, out.productive
    );
    // Mutations of valid files must often still get through, or the run tests only the first check.
    assert!(
        out.productive > m / 20,
        "only {} of {m} mutations parsed",
        out.productive
    );
}
