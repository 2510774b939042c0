//! A camera that plays image files from disk: every image in a directory,
//! or the files a pattern such as `frames/img_*.png` names, in natural order
//! (`img2` before `img10`), at a given frame rate.
//!
//! At a rate above zero it behaves like a live camera: frame `k` is exposed
//! at `k / fps` seconds after the first grab, a grab waits (through the
//! [`Clock`]) for the next frame, and a caller that falls behind gets the
//! newest frame, the ones in between dropped (their numbers show as gaps in
//! [`Frame::seq`]). At rate zero each grab returns the next file at once.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use clock::{Clock, Nanos};
use thiserror::Error;

use crate::imagefile::{load_gray_into, ImageFileError};
use rig::{Camera, ErrorKind, Frame};

/// File name endings the sequence camera plays (what [`crate::imagefile`] decodes).
pub const IMAGE_EXTENSIONS: [&str; 5] = ["png", "jpg", "jpeg", "tif", "tiff"];

/// Why an image sequence could not be opened or played.
#[derive(Debug, Error)]
pub enum SequenceError {
    /// The directory of the sequence could not be listed.
    #[error("{}: cannot list: {source}", dir.display())]
    List {
        /// The directory.
        dir: PathBuf,
        /// The reason from the OS.
        source: std::io::Error,
    },
    /// Nothing matched.
    #[error("{input}: no image files (looked for {})", IMAGE_EXTENSIONS.join(", "))]
    Empty {
        /// The directory or pattern given.
        input: String,
    },
    /// The frame rate is negative, not a number, or above [`crate::MAX_FPS`].
    #[error(
        "image sequence {input}: frame rate {} must be 0 (one file per grab) or above 0 and at most {}",
        numfmt::Num(*fps),
        crate::MAX_FPS
    )]
    BadRate {
        /// The directory or pattern given.
        input: String,
        /// The rate given.
        fps: f64,
    },
    /// A file could not be read or decoded.
    #[error(transparent)]
    Image(#[from] ImageFileError),
    /// A frame has another size than the first.
    #[error("{}: {width}x{height} px, but the sequence is {want_width}x{want_height} px", path.display())]
    SizeChanged {
        /// The file.
        path: PathBuf,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// The first frame's width.
        want_width: usize,
        /// The first frame's height.
        want_height: usize,
    },
    /// Every frame was played and looping is off.
    #[error("image sequence {input}: all {frames} frames played")]
    Ended {
        /// The directory or pattern given.
        input: String,
        /// How many frames it had.
        frames: usize,
    },
}

impl rig::Error for SequenceError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::List { .. } | Self::Ended { .. } => ErrorKind::Disconnected,
            Self::Empty { .. } | Self::BadRate { .. } | Self::SizeChanged { .. } => ErrorKind::InvalidInput,
            Self::Image(e) => e.kind(),
        }
    }
}

/// A camera that plays image files at a frame rate.
#[derive(Debug)]
pub struct SequenceCamera<C: Clock> {
    source: String,
    files: Vec<PathBuf>,
    period_ns: Option<Nanos>,
    looped: bool,
    clock: C,
    start_ns: Option<Nanos>,
    last: Option<u64>,
    size: (usize, usize),
}

impl<C: Clock> SequenceCamera<C> {
    /// Opens a directory or a file pattern (`*` and `?` in the last part), reading
    /// the first frame for the size; `fps = 0` plays one file per grab without waiting.
    ///
    /// # Errors
    /// [`SequenceError::Empty`] when nothing matches, [`SequenceError::BadRate`],
    /// [`SequenceError::List`], or the first file's [`SequenceError::Image`].
    pub fn open(source: &Path, fps: f64, looped: bool, clock: C) -> Result<Self, SequenceError> {
        let shown = source.display().to_string();
        if !(fps.is_finite() && (0.0..=crate::MAX_FPS).contains(&fps)) {
            return Err(SequenceError::BadRate { input: shown, fps });
        }
        let files = list_frames(source)?;
        let Some(first) = files.first() else {
            return Err(SequenceError::Empty { input: shown });
        };
        let mut frame = Frame::new();
        load_gray_into(first, &mut frame)?;
        let period_ns = (fps > 0.0).then(|| (1e9 / fps).round().max(1.0) as Nanos);
        Ok(Self {
            source: shown,
            files,
            period_ns,
            looped,
            clock,
            start_ns: None,
            last: None,
            size: (frame.width, frame.height),
        })
    }

    /// The files it plays, in order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Whether it starts again after the last file.
    pub fn looped(&self) -> bool {
        self.looped
    }

    /// Which frame number the next grab returns, and when it is exposed.
    fn next_due(&mut self) -> (u64, Nanos) {
        let now = self.clock.now_ns();
        let after_last = self.last.map_or(0, |l| l + 1);
        match self.period_ns {
            None => (after_last, now),
            Some(period) => {
                let start = *self.start_ns.get_or_insert(now);
                let newest = now.saturating_sub(start) / period;
                let k = newest.max(after_last);
                (k, start + k * period)
            }
        }
    }
}

impl<C: Clock> Camera for SequenceCamera<C> {
    type Error = SequenceError;

    fn size(&self) -> (usize, usize) {
        self.size
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), SequenceError> {
        let (k, due) = self.next_due();
        let n = self.files.len() as u64;
        if k >= n && !self.looped {
            return Err(SequenceError::Ended {
                input: self.source.clone(),
                frames: self.files.len(),
            });
        }
        let now = self.clock.now_ns();
        if due > now {
            self.clock.sleep_ns(due - now);
        }
        let path = &self.files[(k % n) as usize];
        load_gray_into(path, frame)?;
        if (frame.width, frame.height) != self.size {
            return Err(SequenceError::SizeChanged {
                path: path.clone(),
                width: frame.width,
                height: frame.height,
                want_width: self.size.0,
                want_height: self.size.1,
            });
        }
        frame.t_ns = self.clock.now_ns().max(due);
        frame.seq = k;
        self.last = Some(k);
        Ok(())
    }
}

/// The image files a directory or a pattern names, in natural order.
///
/// # Errors
/// [`SequenceError::List`] when the directory cannot be read.
pub fn list_frames(source: &Path) -> Result<Vec<PathBuf>, SequenceError> {
    let name = source
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let (dir, pattern) = if name.contains(['*', '?']) {
        let parent = source
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        (parent.to_path_buf(), Some(name))
    } else {
        (source.to_path_buf(), None)
    };
    let entries = std::fs::read_dir(&dir).map_err(|e| SequenceError::List {
        dir: dir.clone(),
        source: e,
    })?;
    let mut files = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| SequenceError::List {
            dir: dir.clone(),
            source: e,
        })?;
        let path = entry.path();
        if !path.is_file() {
            continue;
        }
        let file = entry.file_name().to_string_lossy().into_owned();
        let wanted = match &pattern {
            Some(p) => wildcard_match(p.as_bytes(), file.as_bytes()),
            None => is_image_name(&file),
        };
        if wanted {
            files.push(path);
        }
    }
    files.sort_by(|a, b| natural_cmp(&a.to_string_lossy(), &b.to_string_lossy()));
    Ok(files)
}

fn is_image_name(file: &str) -> bool {
    file.rsplit_once('.')
        .is_some_and(|(_, ext)| IMAGE_EXTENSIONS.iter().any(|e| ext.eq_ignore_ascii_case(e)))
}

/// `*` matches any run of bytes, `?` one byte; everything else itself.
fn wildcard_match(pattern: &[u8], name: &[u8]) -> bool {
    let (mut p, mut n) = (0, 0);
    // Where the last `*` was, and the name position it currently covers up to.
    let mut star: Option<(usize, usize)> = None;
    while n < name.len() {
        match pattern.get(p) {
            Some(b'*') => {
                star = Some((p, n));
                p += 1;
            }
            Some(&c) if c == b'?' || c == name[n] => {
                p += 1;
                n += 1;
            }
            _ => match star {
                Some((sp, sn)) => {
                    p = sp + 1;
                    n = sn + 1;
                    star = Some((sp, sn + 1));
                }
                None => return false,
            },
        }
    }
    pattern[p..].iter().all(|&c| c == b'*')
}

/// Compares with runs of digits as numbers, so `f2` sorts before `f10`.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        if a[i].is_ascii_digit() && b[j].is_ascii_digit() {
            let (si, sj) = (i, j);
            while i < a.len() && a[i].is_ascii_digit() {
                i += 1;
            }
            while j < b.len() && b[j].is_ascii_digit() {
                j += 1;
            }
            let (da, db) = (trim_zeros(&a[si..i]), trim_zeros(&b[sj..j]));
            let ord = da.len().cmp(&db.len()).then_with(|| da.cmp(db));
            if ord != Ordering::Equal {
                return ord;
            }
        } else {
            if a[i] != b[j] {
                return a[i].cmp(&b[j]);
            }
            i += 1;
            j += 1;
        }
    }
    (a.len() - i).cmp(&(b.len() - j)).then_with(|| a.cmp(b))
}

fn trim_zeros(digits: &[u8]) -> &[u8] {
    let first = digits.iter().position(|&d| d != b'0').unwrap_or(digits.len());
    &digits[first..]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imagefile::save_gray_png;
    use clock::SimClock;
    use rig::Error as _;
    use vision::ImageView;

    fn dir_with_frames(tag: &str, names: &[&str], size: (usize, usize)) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("rig-seq-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        for (i, name) in names.iter().enumerate() {
            let data = vec![(i * 10) as u8; size.0 * size.1];
            let view = ImageView::packed(&data, size.0, size.1).expect("fits");
            save_gray_png(&dir.join(name), &view).expect("write");
        }
        std::fs::write(dir.join("notes.txt"), "not a frame").expect("write");
        dir
    }

    #[test]
    fn natural_order_and_wildcards() {
        assert_eq!(natural_cmp("f2.png", "f10.png"), Ordering::Less);
        assert_eq!(
            natural_cmp("f010", "f10"),
            Ordering::Less,
            "ties broken bytewise, never Equal"
        );
        assert_eq!(natural_cmp("a", "a1"), Ordering::Less);
        assert!(wildcard_match(b"img_*.png", b"img_0001.png"));
        assert!(wildcard_match(b"*a*b", b"xxaxxb"));
        assert!(!wildcard_match(b"img_*.png", b"img_1.tif"));
        assert!(wildcard_match(b"f?.png", b"f7.png"));
        assert!(!wildcard_match(b"f?.png", b"f17.png"));
    }

    #[test]
    fn plays_a_directory_in_natural_order_at_the_rate() {
        // Written in an order that a plain sort would get wrong.
        let dir = dir_with_frames("rate", &["f1.png", "f2.png", "f10.png"], (4, 3));
        let clock = SimClock::new();
        let mut cam = SequenceCamera::open(&dir, 20.0, false, clock.clone()).expect("open");
        assert_eq!(cam.size(), (4, 3));
        let mut f = Frame::new();
        let mut seen = Vec::new();
        for _ in 0..3 {
            cam.grab(&mut f).expect("grab");
            seen.push((f.data[0], f.seq, f.t_ns));
        }
        assert_eq!(seen, vec![(0, 0, 0), (10, 1, 50_000_000), (20, 2, 100_000_000)]);
        let err = cam.grab(&mut f).expect_err("ended");
        assert!(matches!(err, SequenceError::Ended { frames: 3, .. }), "{err}");
        assert_eq!(err.kind(), ErrorKind::Disconnected);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_late_caller_gets_the_newest_frame_and_loops_when_asked() {
        let dir = dir_with_frames("late", &["a.png", "b.png", "c.png"], (2, 2));
        let clock = SimClock::new();
        let mut cam = SequenceCamera::open(&dir, 10.0, true, clock.clone()).expect("open");
        let mut f = Frame::new();
        cam.grab(&mut f).expect("grab");
        clock.sleep_ns(250_000_000);
        cam.grab(&mut f).expect("grab");
        assert_eq!(
            (f.seq, f.data[0], f.t_ns),
            (2, 20, 250_000_000),
            "frame 2 was exposed at 200 ms"
        );
        cam.grab(&mut f).expect("grab");
        assert_eq!(
            (f.seq, f.data[0], f.t_ns),
            (3, 0, 300_000_000),
            "loops to the first file"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn pattern_rate_zero_and_errors() {
        let dir = dir_with_frames("pat", &["x_1.png", "x_2.png", "y_1.png"], (3, 3));
        let clock = SimClock::new();
        let mut cam = SequenceCamera::open(&dir.join("x_*.png"), 0.0, false, clock.clone()).expect("open");
        assert_eq!(cam.files().len(), 2);
        let mut f = Frame::new();
        cam.grab(&mut f).expect("grab");
        cam.grab(&mut f).expect("grab");
        assert_eq!((f.seq, clock.now_ns()), (1, 0), "rate zero never waits");

        let none = SequenceCamera::open(&dir.join("z_*.png"), 0.0, false, clock.clone()).expect_err("empty");
        assert!(matches!(none, SequenceError::Empty { .. }), "{none}");
        let rate = SequenceCamera::open(&dir, -1.0, false, clock.clone()).expect_err("rate");
        assert!(rate.to_string().contains("-1"), "{rate}");
        for fps in [1e308, 1000.5, f64::NAN] {
            let err = SequenceCamera::open(&dir, fps, false, clock.clone()).expect_err("rate");
            assert!(err.to_string().contains("at most 1000"), "{err}");
            assert!(err.to_string().len() < 120, "{err}");
        }
        let missing =
            SequenceCamera::open(&dir.join("nope"), 1.0, false, clock.clone()).expect_err("missing");
        assert!(missing.to_string().contains("nope"), "{missing}");

        let odd = ImageView::packed(&[1u8; 8], 4, 2).expect("fits");
        save_gray_png(&dir.join("x_3.png"), &odd).expect("write");
        let mut cam = SequenceCamera::open(&dir.join("x_*.png"), 0.0, false, clock).expect("open");
        let mut last = Ok(());
        for _ in 0..3 {
            last = cam.grab(&mut f);
        }
        let err = last.expect_err("size change");
        assert!(err.to_string().contains("x_3.png"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
