//! A z-stack on disk as a camera and a focus drive: a directory of images
//! with a `stack.csv` (header `file,z_um`) naming each plane's file and z.
//! The focus drive takes any z; the camera answers with the plane nearest
//! to it, so autofocus code runs unchanged on recorded stacks. Frames are
//! stamped with the job's clock, given to [`ZStack::split`].
//!
//! ```no_run
//! use rig::{Camera, FocusDrive, Frame, SimClock};
//! let stack = devices::zstack::open(std::path::Path::new("stack-dir"))?;
//! let (mut camera, mut focus) = stack.split(SimClock::new());
//! focus.move_z_um(12.0)?;
//! let mut frame = Frame::new();
//! camera.grab(&mut frame)?;
//! # Ok::<(), devices::zstack::ZStackError>(())
//! ```

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use clock::Clock;
use thiserror::Error;

use crate::imagefile::{load_gray, ImageFileError};
use rig::{Camera, ErrorKind, FocusDrive, Frame};

/// Decoded planes kept by default, in bytes: 200 planes of 1280x1024, so a
/// focus search revisits planes without decoding them again, while a deep
/// stack of large frames cannot fill the memory.
pub const CACHE_BYTES: usize = 256 << 20;

/// Largest `stack.csv` read, bytes (tens of thousands of planes).
pub const CSV_MAX_BYTES: u64 = 4 << 20;

/// Why a z-stack could not be read.
#[derive(Debug, Error)]
pub enum ZStackError {
    /// `stack.csv` could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// A line of `stack.csv` is malformed.
    #[error("{}:{line}: {reason}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// `stack.csv` names no plane.
    #[error("{}: the stack has no planes", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// A plane image could not be loaded.
    #[error(transparent)]
    Image(#[from] ImageFileError),
    /// A plane's size differs from the first plane's.
    #[error("{}: {width}x{height} differs from the stack's {expected_width}x{expected_height}", path.display())]
    SizeMismatch {
        /// The plane file.
        path: PathBuf,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// The first plane's width.
        expected_width: usize,
        /// The first plane's height.
        expected_height: usize,
    },
}

impl rig::Error for ZStackError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
                ErrorKind::Disconnected
            }
            Self::Io { .. } => ErrorKind::Other,
            Self::Csv { .. } | Self::Empty { .. } | Self::SizeMismatch { .. } => ErrorKind::InvalidInput,
            Self::Image(e) => rig::Error::kind(e),
        }
    }
}

/// One plane of the stack.
#[derive(Debug, Clone, PartialEq)]
pub struct Plane {
    /// The image file (joined to the stack's directory).
    pub path: PathBuf,
    /// Its z in um.
    pub z_um: f64,
}

/// A z-stack read from a directory; split it into a camera and a focus drive.
#[derive(Debug)]
pub struct ZStack {
    planes: Vec<Plane>,
    size: (usize, usize),
    first: Frame,
}

/// Reads `dir/stack.csv` and the first plane (to learn the frame size).
///
/// # Errors
/// [`ZStackError`] naming the file (and line) that is missing or malformed.
pub fn open(dir: &Path) -> Result<ZStack, ZStackError> {
    let csv = dir.join("stack.csv");
    let io = |source| ZStackError::Io {
        path: csv.clone(),
        source,
    };
    let bytes = crate::bounded::read_file(&csv, CSV_MAX_BYTES).map_err(io)?;
    let text = String::from_utf8(bytes).map_err(|e| {
        io(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            e.utf8_error(),
        ))
    })?;
    let planes = parse_csv(&text, dir, &csv)?;
    let first = load_gray(&planes[0].path)?;
    Ok(ZStack {
        size: (first.width, first.height),
        planes,
        first,
    })
}

/// Parses the text of a `stack.csv`; planes come back sorted by z.
///
/// # Errors
/// [`ZStackError::Csv`] with the line (two planes at one z name both lines),
/// or [`ZStackError::Empty`].
pub fn parse_csv(text: &str, dir: &Path, csv: &Path) -> Result<Vec<Plane>, ZStackError> {
    let bad = |line: usize, reason: String| ZStackError::Csv {
        path: csv.to_path_buf(),
        line,
        reason,
    };
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let header = lines.next().map(|(_, l)| l.trim_start_matches('\u{feff}').trim());
    let fields: Vec<String> = header
        .unwrap_or("")
        .split(',')
        .map(|f| f.trim().to_ascii_lowercase())
        .collect();
    if fields != ["file", "z_um"] {
        return Err(bad(
            1,
            format!("the header must be 'file,z_um', found '{}'", header.unwrap_or("")),
        ));
    }
    let mut planes = Vec::new();
    for (i, line) in lines {
        let n = i + 1;
        let Some((file, z)) = line.rsplit_once(',') else {
            return Err(bad(n, format!("expected 'file,z_um', found '{line}'")));
        };
        let file = file.trim();
        if file.is_empty() {
            return Err(bad(n, "the file name is empty".into()));
        }
        let z_um: f64 = z
            .trim()
            .parse()
            .map_err(|_| bad(n, format!("z_um '{}' is not a number", z.trim())))?;
        if !z_um.is_finite() {
            return Err(bad(n, format!("z_um '{}' is not finite", z.trim())));
        }
        let plane = Plane {
            path: dir.join(file),
            z_um,
        };
        planes.push((n, plane));
    }
    if planes.is_empty() {
        return Err(ZStackError::Empty {
            path: csv.to_path_buf(),
        });
    }
    // -0 and 0 are one position, so compare as numbers, not bit patterns.
    planes.sort_by(|a, b| a.1.z_um.total_cmp(&b.1.z_um).then(a.0.cmp(&b.0)));
    if let Some(w) = planes.windows(2).find(|w| w[0].1.z_um == w[1].1.z_um) {
        let (first, second) = if w[0].0 < w[1].0 {
            (w[0].0, w[1].0)
        } else {
            (w[1].0, w[0].0)
        };
        return Err(bad(
            second,
            format!(
                "z_um {} is also on line {first}: each plane needs its own z",
                numfmt::Num(w[1].1.z_um)
            ),
        ));
    }
    Ok(planes.into_iter().map(|(_, p)| p).collect())
}

impl ZStack {
    /// The planes, sorted by z.
    pub fn planes(&self) -> &[Plane] {
        &self.planes
    }

    /// The lowest and highest plane z in um.
    pub fn z_range(&self) -> (f64, f64) {
        let first = self.planes.first().map_or(0.0, |p| p.z_um);
        let last = self.planes.last().map_or(0.0, |p| p.z_um);
        (first, last)
    }

    /// The frame size of the stack (from its first plane).
    pub fn size(&self) -> (usize, usize) {
        self.size
    }

    /// A camera stamping its frames with `clock` and a focus drive, sharing
    /// the stack; the drive starts at the lowest plane.
    pub fn split<C: Clock>(self, clock: C) -> (ZStackCamera<C>, ZStackFocus) {
        let (z0, _) = self.z_range();
        let z = Arc::new(Mutex::new(z0));
        let mut cache = PlaneCache::new(CACHE_BYTES);
        cache.insert(0, self.first);
        (
            ZStackCamera {
                planes: self.planes,
                size: self.size,
                cache,
                z: Arc::clone(&z),
                seq: 0,
                clock,
            },
            ZStackFocus { z },
        )
    }
}

/// Index of the plane nearest `z` (the lower one on a tie); `planes` sorted by z.
pub fn nearest_plane(planes: &[Plane], z: f64) -> usize {
    let mut best = 0;
    for (i, p) in planes.iter().enumerate() {
        if (p.z_um - z).abs() < (planes[best].z_um - z).abs() {
            best = i;
        }
    }
    best
}

/// Decoded planes, least recently used dropped first beyond a byte budget.
#[derive(Debug)]
struct PlaneCache {
    planes: HashMap<usize, Frame>,
    /// Plane indices, least recently used first.
    order: VecDeque<usize>,
    bytes: usize,
    limit: usize,
}

impl PlaneCache {
    fn new(limit: usize) -> Self {
        Self {
            planes: HashMap::new(),
            order: VecDeque::new(),
            bytes: 0,
            limit,
        }
    }

    fn get(&mut self, i: usize) -> Option<&Frame> {
        if let Some(at) = self.order.iter().position(|&k| k == i) {
            self.order.remove(at);
            self.order.push_back(i);
        }
        self.planes.get(&i)
    }

    fn insert(&mut self, i: usize, f: Frame) {
        // The plane being shown always stays, even alone over the budget.
        while self.bytes + f.data.len() > self.limit {
            let Some(old) = self.order.pop_front() else { break };
            if let Some(gone) = self.planes.remove(&old) {
                self.bytes -= gone.data.len();
            }
        }
        self.bytes += f.data.len();
        self.order.push_back(i);
        self.planes.insert(i, f);
    }

    fn set_limit(&mut self, limit: usize) {
        self.limit = limit;
        while self.bytes > limit && self.order.len() > 1 {
            if let Some(gone) = self.order.pop_front().and_then(|k| self.planes.remove(&k)) {
                self.bytes -= gone.data.len();
            }
        }
    }
}

/// The stack's camera: each grab gives the plane nearest the focus drive's z.
#[derive(Debug)]
pub struct ZStackCamera<C> {
    planes: Vec<Plane>,
    size: (usize, usize),
    cache: PlaneCache,
    z: Arc<Mutex<f64>>,
    seq: u64,
    clock: C,
}

impl<C: Clock> ZStackCamera<C> {
    /// The planes of the stack, sorted by z.
    pub fn planes(&self) -> &[Plane] {
        &self.planes
    }

    /// Keeps at most `bytes` of decoded planes (default [`CACHE_BYTES`]);
    /// the plane last shown is kept whatever its size.
    pub fn with_cache_limit(mut self, bytes: usize) -> Self {
        self.cache.set_limit(bytes);
        self
    }

    /// How many decoded planes are kept now.
    pub fn cached_planes(&self) -> usize {
        self.cache.planes.len()
    }

    /// The plane the next grab will show.
    pub fn current_plane(&self) -> &Plane {
        let z = self.z.lock().map_or(0.0, |z| *z);
        &self.planes[nearest_plane(&self.planes, z)]
    }
}

impl<C: Clock> Camera for ZStackCamera<C> {
    type Error = ZStackError;

    fn size(&self) -> (usize, usize) {
        self.size
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<(), ZStackError> {
        let z = self.z.lock().map_or(0.0, |z| *z);
        let i = nearest_plane(&self.planes, z);
        if self.cache.get(i).is_none() {
            let path = &self.planes[i].path;
            let loaded = load_gray(path)?;
            if (loaded.width, loaded.height) != self.size {
                return Err(ZStackError::SizeMismatch {
                    path: path.clone(),
                    width: loaded.width,
                    height: loaded.height,
                    expected_width: self.size.0,
                    expected_height: self.size.1,
                });
            }
            self.cache.insert(i, loaded);
        }
        if let Some(plane) = self.cache.get(i) {
            frame.reshape(plane.width, plane.height);
            frame.data.copy_from_slice(&plane.data);
        }
        frame.seq = self.seq;
        frame.t_ns = self.clock.now_ns();
        self.seq += 1;
        Ok(())
    }
}

/// The stack's focus drive: any z is accepted, the camera shows the nearest plane.
#[derive(Debug)]
pub struct ZStackFocus {
    z: Arc<Mutex<f64>>,
}

impl FocusDrive for ZStackFocus {
    type Error = ZStackError;

    fn z_um(&mut self) -> Result<f64, ZStackError> {
        Ok(self.z.lock().map_or(0.0, |z| *z))
    }

    fn move_z_um(&mut self, z: f64) -> Result<(), ZStackError> {
        if let Ok(mut cur) = self.z.lock() {
            *cur = z;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imagefile::save_gray_png;
    use vision::ImageView;

    #[test]
    fn csv_is_parsed_sorted_and_bad_lines_are_named() {
        let dir = Path::new("/d");
        let csv = Path::new("/d/stack.csv");
        let planes = parse_csv("file,z_um\nb.png, 20\n\na.png,-5.5\n", dir, csv).expect("valid");
        assert_eq!(
            planes[0],
            Plane {
                path: "/d/a.png".into(),
                z_um: -5.5
            }
        );
        assert_eq!(planes[1].z_um, 20.0);
        let err = parse_csv("file,z\na.png,1\n", dir, csv).expect_err("header");
        assert!(err.to_string().contains("file,z_um"), "{err}");
        let err = parse_csv("file,z_um\na.png,1\nb.png,up\n", dir, csv).expect_err("number");
        assert!(
            err.to_string().contains(":3:") && err.to_string().contains("'up'"),
            "{err}"
        );
        assert!(matches!(
            parse_csv("file,z_um\n", dir, csv),
            Err(ZStackError::Empty { .. })
        ));
        assert!(parse_csv("file,z_um\n,3\n", dir, csv).is_err());
        assert!(parse_csv("file,z_um\nx.png,inf\n", dir, csv).is_err());
        let err = parse_csv("file,z_um\na.png,10\nb.png,20\nc.png,10.0\n", dir, csv).expect_err("twice");
        assert_eq!(
            err.to_string(),
            "/d/stack.csv:4: z_um 10 is also on line 2: each plane needs its own z"
        );
        let err = parse_csv("file,z_um\na.png,0\nb.png,-0\n", dir, csv).expect_err("signed zero");
        assert!(err.to_string().contains("also on line 2"), "{err}");
    }

    #[test]
    fn the_camera_shows_the_nearest_plane() {
        let dir = std::env::temp_dir().join(format!("rig-zstack-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        for (k, name) in ["p0.png", "p1.png", "p2.png"].iter().enumerate() {
            let data = vec![k as u8 * 100; 6];
            save_gray_png(&dir.join(name), &ImageView::packed(&data, 3, 2).expect("fits")).expect("write");
        }
        std::fs::write(
            dir.join("stack.csv"),
            "file,z_um\np0.png,0\np1.png,10\np2.png,20\ngone.png,40\n",
        )
        .expect("csv");
        let stack = open(&dir).expect("opens");
        assert_eq!(stack.z_range(), (0.0, 40.0));
        assert_eq!(stack.size(), (3, 2));
        let clock = rig::SimClock::new();
        let (mut cam, mut focus) = stack.split(clock.clone());
        let mut frame = Frame::new();
        for (z, want) in [
            (0.0, 0u8),
            (4.9, 0),
            (5.1, 100),
            (14.0, 100),
            (29.0, 200),
            (-50.0, 0),
        ] {
            focus.move_z_um(z).expect("moves");
            assert_eq!(focus.z_um().expect("reads"), z);
            clock.sleep_ns(1_000);
            cam.grab(&mut frame).expect("grabs");
            assert_eq!(frame.data, vec![want; 6], "z {z}");
            assert_eq!(frame.t_ns, clock.now_ns(), "stamped on the given clock");
        }
        assert_eq!(frame.seq, 5);
        // A plane whose file is missing is a clear error naming the file.
        focus.move_z_um(41.0).expect("moves");
        let err = cam.grab(&mut frame).expect_err("missing plane");
        assert!(err.to_string().contains("gone.png"), "{err}");
        let missing = open(&dir.join("nope")).expect_err("no csv");
        assert!(missing.to_string().contains("stack.csv"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_plane_cache_keeps_within_its_budget_and_drops_the_least_recent() {
        let dir = std::env::temp_dir().join(format!("rig-zstack-cache-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let mut csv = String::from("file,z_um\n");
        for k in 0..6u8 {
            let data = vec![k * 40; 6];
            let name = format!("p{k}.png");
            save_gray_png(&dir.join(&name), &ImageView::packed(&data, 3, 2).expect("fits")).expect("write");
            csv.push_str(&format!("{name},{}\n", k as f64 * 10.0));
        }
        std::fs::write(dir.join("stack.csv"), csv).expect("csv");
        // Two 6-byte planes fit the budget.
        let (cam, mut focus) = open(&dir).expect("opens").split(clock::SimClock::new());
        let mut cam = cam.with_cache_limit(12);
        let mut frame = Frame::new();
        for (z, want) in [
            (0.0, 0u8),
            (10.0, 40),
            (20.0, 80),
            (50.0, 200),
            (10.0, 40),
            (0.0, 0),
        ] {
            focus.move_z_um(z).expect("moves");
            cam.grab(&mut frame).expect("grabs");
            assert_eq!(frame.data, vec![want; 6], "z {z}");
            assert!(cam.cached_planes() <= 2, "{} planes kept", cam.cached_planes());
        }
        // Planes used last stay: 10 um was shown before 0 um.
        std::fs::remove_file(dir.join("p1.png")).expect("remove");
        focus.move_z_um(10.0).expect("moves");
        cam.grab(&mut frame).expect("plane 1 is still cached");
        assert_eq!(frame.data, vec![40; 6]);
        std::fs::remove_file(dir.join("p3.png")).expect("remove");
        focus.move_z_um(30.0).expect("moves");
        assert!(cam.grab(&mut frame).is_err(), "plane 3 was never kept");
        std::fs::remove_dir_all(&dir).ok();
    }
}
