//! The console in a real browser: Debian's chromium, headless, driven over
//! WebDriver by chromedriver, against `microinject serve --sim`. Each of the
//! paper's buttons is clicked and what the page shows afterwards is checked;
//! a screenshot after Image Process goes to `target/console-screenshots/`.
//!
//! This test is never skipped: without chromium and chromedriver it fails
//! and says how to install them (`.ci/run` does).

mod console_support;

use std::path::{Path, PathBuf};
use std::time::Duration;

use console_support::{numbers, wait_for, Browser, Console};

const TOKEN: &str = "browser-test-token-42";
const LONG: Duration = Duration::from_secs(240);

fn tool(env: &str, default: &str) -> PathBuf {
    let p = std::env::var_os(env)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(default));
    assert!(
        p.exists(),
        "{} not found: install Debian's chromium and chromium-driver (apt-get install -y chromium chromium-driver) \
         or set {env}",
        p.display()
    );
    p
}

fn screenshot_dir() -> PathBuf {
    // CARGO_TARGET_TMPDIR is <target>/tmp; the screenshots sit beside it.
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
    tmp.parent().unwrap_or(tmp).join("console-screenshots")
}

fn num(v: &serde_json::Value) -> i64 {
    v.as_i64().unwrap_or(-1)
}

#[test]
fn every_button_in_a_real_browser() {
    let chromium = tool("CHROMIUM", "/usr/bin/chromium");
    let chromedriver = tool("CHROMEDRIVER", "/usr/bin/chromedriver");
    let mut console = Console::start(&["--token", TOKEN, "--seed", "3", "--embryos", "2", "--speed", "2"]);
    let b = Browser::start(&chromium, &chromedriver);
    b.goto(&console.url);
    wait_for(LONG, "the page to show the state", || {
        let t = b.text("#status");
        (!t.is_empty() && t != "connecting…").then_some(())
    });
    // Read-only until control is taken: the buttons are disabled.
    assert_eq!(
        b.js("return document.getElementById('btn-start-live').disabled"),
        true
    );
    assert_eq!(
        b.js("return document.getElementById('btn-stop').disabled"),
        false,
        "Stop is always enabled"
    );
    b.click("#claim");
    wait_for(LONG, "control", || {
        (b.text("#operator-text") == "you have control").then_some(())
    });

    // Start Live: frames arrive and change.
    assert_eq!(
        b.js("return document.getElementById('btn-stop-live').disabled"),
        true,
        "not live yet"
    );
    b.click("#btn-start-live");
    let seq_of = || {
        num(&b.js("const i = document.getElementById('live-img'); return i.dataset.seq ? Number(i.dataset.seq) : -1"))
    };
    let first = wait_for(LONG, "a first live frame", || Some(seq_of()).filter(|s| *s >= 0));
    wait_for(LONG, "a newer live frame", || (seq_of() > first).then_some(()));
    // The width is read once the browser has the image's size (its load
    // event and the size reaching the DOM are not one step in every browser).
    wait_for(LONG, "a full 1280 px camera frame shown", || {
        let w = num(&b.js("return document.getElementById('live-img').naturalWidth"));
        (w == 1280).then_some(())
    });
    assert_eq!(b.text("#view-badge"), "LIVE");

    // Stop Live: the image stays and stops changing.
    b.click("#btn-stop-live");
    wait_for(LONG, "the frozen badge", || {
        (b.text("#view-badge") == "FROZEN").then_some(())
    });
    std::thread::sleep(Duration::from_millis(400));
    let frozen = seq_of();
    std::thread::sleep(Duration::from_millis(1200));
    assert_eq!(seq_of(), frozen, "the frame changed after Stop Live");
    assert!(frozen >= 0, "the last image is kept");

    // Save Image: a lossless PNG and its metadata in the run directory, and the page says where.
    b.click("#btn-save-image");
    let listed = wait_for(LONG, "the saved file in the list", || {
        let t = b.text("#files");
        t.contains(".png").then_some(t)
    });
    let png = std::fs::read_dir(&console.run_dir)
        .expect("run dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "png"))
        .expect("a PNG in the run directory");
    assert!(
        listed.contains(&png.display().to_string()),
        "{listed} should name {}",
        png.display()
    );
    let img = image::open(&png).expect("the PNG decodes");
    assert_eq!((img.width(), img.height()), (1280, 1024));
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(png.with_extension("json")).expect("metadata")).expect("JSON");
    for key in ["t_ns", "z_um", "manipulator_um", "um_per_px"] {
        assert!(!meta[key].is_null(), "metadata lacks {key}: {meta}");
    }

    // Cell Autofocus: the curve grows sample by sample, then names the best z.
    b.click("#btn-autofocus");
    let count = || num(&b.js("return document.querySelectorAll('#focus-curve circle.sample').length"));
    let mut seen = Vec::new();
    let best = wait_for(LONG, "the autofocus to finish", || {
        let n = count();
        if seen.last() != Some(&n) {
            seen.push(n);
        }
        let t = b.text("#focus-text");
        (t.contains("best z") && b.js("return document.getElementById('btn-autofocus').disabled") == false)
            .then_some(t)
    });
    let final_n = count();
    assert!(final_n >= 5, "{final_n} focus samples");
    assert!(
        seen.iter().any(|&n| n > 0 && n < final_n),
        "the curve was never seen growing: counts {seen:?}"
    );
    assert!(numbers(&best).len() >= 2, "{best}");

    // Image Process: embryos and the tip drawn and the info blocks filled.
    b.click("#btn-image-process");
    wait_for(LONG, "detections", || {
        let t = b.text("#emb-count");
        (t.contains("embryo")
            && b.js("return document.getElementById('btn-image-process').disabled") == false)
            .then_some(())
    });
    let centre = numbers(&b.text("#emb-center"));
    assert!(
        centre.len() >= 2 && centre.iter().all(|v| *v > 0.0),
        "centre {centre:?}"
    );
    let axes = numbers(&b.text("#emb-axes"));
    assert!(
        axes.len() >= 2 && axes[0] >= axes[1] && axes[1] > 100.0,
        "axes {axes:?}"
    );
    assert_eq!(numbers(&b.text("#emb-bp")).len(), 2, "(b, param1)");
    assert!(!numbers(&b.text("#emb-time")).is_empty(), "detection time");
    let tip = numbers(&b.text("#tip-pos"));
    assert!(tip.len() >= 2, "tip {tip:?}");
    assert!(!numbers(&b.text("#tip-score")).is_empty());
    // Drawn once the processed frame itself is shown.
    wait_for(LONG, "the overlays on the processed frame", || {
        (num(&b.js("return document.querySelectorAll('#overlay ellipse.embryo').length")) >= 1).then_some(())
    });
    assert_eq!(
        num(&b.js("return document.querySelectorAll('#overlay circle.tip').length")),
        1
    );
    // The same state with the overlays put on another frame draws none of them.
    let moved = b.js(
        "const s = Object.assign({}, last, { embryos_frame_seq: shownSeq + 1, target_frame_seq: shownSeq + 1, \
         tip: Object.assign({}, last.tip, { frame_seq: shownSeq + 1 }) }); drawOverlay(s); \
         const n = document.querySelectorAll('#overlay ellipse, #overlay circle, #overlay rect, #overlay line').length; \
         drawOverlay(last); return n",
    );
    assert_eq!(num(&moved), 0, "overlays of another frame were drawn");
    let dir = screenshot_dir();
    std::fs::create_dir_all(&dir).expect("screenshot dir");
    let shot = dir.join("image-process.png");
    std::fs::write(&shot, b.screenshot()).expect("write the screenshot");
    let decoded = image::open(&shot).expect("the screenshot is a PNG");
    assert!(decoded.width() >= 800);
    eprintln!("screenshot: {}", shot.display());

    // Cell Auto Microinject: progress, then the results table fills.
    b.click("#btn-microinject");
    wait_for(LONG, "progress", || {
        (b.js("return document.getElementById('progress').hidden") == false).then_some(())
    });
    assert_eq!(
        b.js("return document.getElementById('btn-microinject').disabled"),
        true,
        "no second run"
    );
    // Every overlay drawn sits on the frame it was computed from, at every look during the run.
    let mut looks = 0;
    wait_for(LONG, "the run to finish", || {
        let v = b.js(
            "return [document.querySelectorAll('#overlay ellipse.embryo').length, \
             document.querySelectorAll('#overlay circle.tip').length, \
             last.embryos_frame_seq, last.tip ? last.tip.frame_seq : null, shownSeq]",
        );
        let (ellipses, tips, shown) = (num(&v[0]), num(&v[1]), num(&v[4]));
        if ellipses > 0 {
            assert_eq!(num(&v[2]), shown, "ellipses drawn on frame {shown}, found in {v}");
        }
        if tips > 0 {
            assert_eq!(num(&v[3]), shown, "a tip drawn on frame {shown}, found in {v}");
        }
        looks += 1;
        (b.js("return document.getElementById('btn-microinject').disabled") == false).then_some(())
    });
    assert!(looks > 3, "the run was looked at {looks} times");
    let rows = num(&b.js("return document.querySelectorAll('#results tbody tr').length"));
    assert!(rows >= 1, "no results rows");
    let cells: Vec<String> = serde_json::from_value(b.js(
        "return Array.from(document.querySelectorAll('#results tbody tr:first-child td')).map(td => td.textContent)",
    ))
    .expect("cells");
    assert_eq!(cells.len(), 12, "{cells:?}");
    assert_eq!(cells[6], "yolk", "aim column: {cells:?}");
    assert_eq!(cells[1], "yes", "autofocus column: {cells:?}");
    assert!(numbers(&cells[2])[0] > 100.0, "major axis: {cells:?}");
    assert_eq!(cells[9], "yes", "injected: {cells:?}");
    std::fs::write(dir.join("after-microinject.png"), b.screenshot()).expect("write the screenshot");

    // Exit: the page says it closed, the process ends cleanly, the MCAP is whole.
    b.click("#btn-exit");
    wait_for(LONG, "the closed notice", || {
        (b.js("return document.getElementById('closed').hidden") == false).then_some(())
    });
    let status = console
        .wait_exit(Duration::from_secs(60))
        .expect("serve exits after Exit");
    assert!(status.success(), "serve exit status {status:?}");
    let log = console.run_dir.join("console.mcap");
    let reader = record::LogReader::open(&log).expect("the MCAP opens");
    assert!(reader.is_complete(), "the MCAP was closed cleanly");
    let summary = reader.summary();
    assert!(
        summary.count(record::topics::CAMERA_IMAGE) > 0,
        "frames were logged: {summary:?}"
    );
    assert!(
        console.run_dir.join("report.json").exists(),
        "the report was saved"
    );
}
