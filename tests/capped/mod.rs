//! Runs the binary with its address space capped (RLIMIT_AS, set by Python
//! in the child before it starts) and reports the child's peak resident
//! memory (getrusage), so a test can hold a command to a memory bound and
//! say what it measured. A child still running after five minutes is killed.

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs `args` of the binary with its address space capped at `cap_mb`
/// MiB; returns its output and its peak resident memory in MiB.
pub fn capped(args: &[&str], cap_mb: u64) -> (Output, f64) {
    let script = r#"
import json, resource, subprocess, sys
cap = int(sys.argv[1]) << 20
def limit():
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
try:
    p = subprocess.run(sys.argv[2:], preexec_fn=limit, capture_output=True, timeout=300)
    code, out, err = p.returncode, p.stdout, p.stderr
except subprocess.TimeoutExpired as e:
    code, out, err = -9, e.stdout or b"", (e.stderr or b"") + b"(killed after 300 s)\n"
sys.stderr.buffer.write(err)
sys.stdout.buffer.write(out)
print(json.dumps({"code": code, "maxrss_kb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss}), file=sys.stderr)
"#;
    let o = Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(cap_mb.to_string())
        .arg(PathBuf::from(env!("CARGO_BIN_EXE_microinject")))
        .args(args)
        .output()
        .expect("python3 runs");
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    let (stderr, last) = stderr
        .trim_end()
        .rsplit_once('\n')
        .unwrap_or(("", stderr.trim_end()));
    let v: serde_json::Value = serde_json::from_str(last).unwrap_or_else(|e| panic!("{e}: {stderr}"));
    let code = v["code"].as_i64().expect("code");
    let rss = v["maxrss_kb"].as_f64().expect("rss") / 1024.0;
    let out = Output {
        status: exit_status(code),
        stdout: stdout.into_bytes(),
        stderr: format!("{stderr}\n").into_bytes(),
    };
    (out, rss)
}

/// A status from Python's return code (negative: killed by that signal).
fn exit_status(code: i64) -> std::process::ExitStatus {
    use std::os::unix::process::ExitStatusExt;
    if code < 0 {
        std::process::ExitStatus::from_raw(-code as i32)
    } else {
        std::process::ExitStatus::from_raw((code as i32) << 8)
    }
}
