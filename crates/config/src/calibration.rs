//! The `[calibration]` table: the image <-> manipulator mapping found by the
//! last calibration, with the UTC time it was written, so `doctor` can say
//! how old it is. [`write_calibration`] rewrites only this table.

use std::path::Path;

use numfmt::Num;
use serde::Deserialize;
use toml::value::{Datetime, Offset};

use super::{ConfigError, RigConfig};

/// The table as written in the file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct CalibrationTable {
    written_at: Datetime,
    #[serde(deserialize_with = "super::exact::matrix2")]
    a: [[f64; 2]; 2],
    #[serde(deserialize_with = "super::exact::array")]
    t: [f64; 2],
    rms_px: f64,
    max_px: f64,
    samples: usize,
}

/// A validated calibration from the file.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationRecord {
    /// When it was written, seconds since 1970 UTC.
    pub written_unix_s: i64,
    /// The mapping `px = a * um + t` (manipulator x, y um to image px).
    pub map: control::calibrate::Affine,
    /// RMS residual of the fit, px.
    pub rms_px: f64,
    /// Largest residual, px.
    pub max_px: f64,
    /// Number of points fitted.
    pub samples: usize,
}

impl CalibrationRecord {
    /// The record of a fresh calibration written at `now_unix_s`.
    pub fn new(cal: &control::calibrate::Calibration, now_unix_s: i64) -> Self {
        Self {
            written_unix_s: now_unix_s,
            map: cal.map,
            rms_px: cal.rms_px,
            max_px: cal.max_px,
            samples: cal.samples,
        }
    }

    /// The calibration for the control sequence.
    pub fn to_control(&self) -> control::calibrate::Calibration {
        control::calibrate::Calibration {
            map: self.map,
            rms_px: self.rms_px,
            max_px: self.max_px,
            samples: self.samples,
        }
    }

    /// Seconds since it was written (negative when the clock went back).
    pub fn age_s(&self, now_unix_s: i64) -> i64 {
        now_unix_s - self.written_unix_s
    }
}

impl CalibrationTable {
    pub(super) fn validate(self, path: &Path) -> Result<CalibrationRecord, ConfigError> {
        let fail = |key: &str, reason: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            line: None,
            key: format!("calibration.{key}"),
            reason,
        };
        let written_unix_s = unix_seconds(&self.written_at).ok_or_else(|| {
            fail(
                "written_at",
                format!(
                    "{}: needs a date, a time and an offset, e.g. 2026-12-14T10:30:00Z",
                    self.written_at
                ),
            )
        })?;
        if self.a.iter().flatten().chain(&self.t).any(|v| !v.is_finite()) {
            return Err(fail(
                "a",
                "the mapping has a value that is not a finite number".into(),
            ));
        }
        let det = self.a[0][0] * self.a[1][1] - self.a[0][1] * self.a[1][0];
        if det.abs() < 1e-9 {
            return Err(fail(
                "a",
                format!(
                    "[[{}, {}], [{}, {}]] is singular: no pixel maps back to a position",
                    Num(self.a[0][0]),
                    Num(self.a[0][1]),
                    Num(self.a[1][0]),
                    Num(self.a[1][1])
                ),
            ));
        }
        for (key, v) in [("rms_px", self.rms_px), ("max_px", self.max_px)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(fail(key, format!("{} must be a number >= 0", Num(v))));
            }
        }
        if self.samples < 3 {
            return Err(fail(
                "samples",
                format!("{}: an affine fit needs at least 3 points", self.samples),
            ));
        }
        Ok(CalibrationRecord {
            written_unix_s,
            map: control::calibrate::Affine { a: self.a, t: self.t },
            rms_px: self.rms_px,
            max_px: self.max_px,
            samples: self.samples,
        })
    }
}

/// Seconds since 1970 UTC from the system clock (the binary's edge).
pub fn now_unix_s() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_secs()).unwrap_or(i64::MAX))
}

/// Days since 1970-01-01 of a proleptic Gregorian date.
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The date of a day count since 1970-01-01.
fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

fn unix_seconds(dt: &Datetime) -> Option<i64> {
    let (date, time, offset) = (dt.date?, dt.time?, dt.offset?);
    let days = days_from_civil(i64::from(date.year), i64::from(date.month), i64::from(date.day));
    let secs =
        i64::from(time.hour) * 3600 + i64::from(time.minute) * 60 + i64::from(time.second.unwrap_or(0));
    let offset_s = match offset {
        Offset::Z => 0,
        Offset::Custom { minutes } => i64::from(minutes) * 60,
    };
    Some(days * 86_400 + secs - offset_s)
}

/// `2026-12-14T10:30:00Z` for seconds since 1970 UTC.
pub fn format_utc(unix_s: i64) -> String {
    let (days, secs) = (unix_s.div_euclid(86_400), unix_s.rem_euclid(86_400));
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        secs / 3600,
        secs % 3600 / 60,
        secs % 60
    )
}

/// Replaces the `[calibration]` table of the rig file at `path` with `rec`,
/// keeping every other line (comments too); the result is validated before
/// it replaces the file, through a temporary file and a rename.
///
/// # Errors
/// [`ConfigError::Read`], [`ConfigError::Write`], or the validation error of
/// the new file (the old one is then left as it was).
pub fn write_calibration(path: &Path, rec: &CalibrationRecord) -> Result<(), ConfigError> {
    let text = super::read_text(path)?;
    let write_err = |reason: String| ConfigError::Write {
        path: path.to_path_buf(),
        reason,
    };
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e: toml_edit::TomlError| {
        write_err(format!("not valid TOML: {}", e.message().replace('\n', " ")))
    })?;
    let when: toml_edit::Datetime = format_utc(rec.written_unix_s)
        .parse()
        .map_err(|e| write_err(format!("time stamp: {e}")))?;
    let pair = |v: [f64; 2]| {
        let mut a = toml_edit::Array::new();
        a.push(v[0]);
        a.push(v[1]);
        a
    };
    let mut rows = toml_edit::Array::new();
    rows.push(pair(rec.map.a[0]));
    rows.push(pair(rec.map.a[1]));
    let mut table = toml_edit::Table::new();
    table.decor_mut().set_prefix(
        "\n# Written by microinject after a calibration; replaced by the next one.\n\
         # px = a * um + t maps manipulator x, y (um) to image pixels.\n",
    );
    table.insert("written_at", toml_edit::value(when));
    table.insert("a", toml_edit::value(rows));
    table.insert("t", toml_edit::value(pair(rec.map.t)));
    table.insert("rms_px", toml_edit::value(rec.rms_px));
    table.insert("max_px", toml_edit::value(rec.max_px));
    table.insert(
        "samples",
        toml_edit::value(i64::try_from(rec.samples).unwrap_or(i64::MAX)),
    );
    if let Some(old) = doc.get("calibration").and_then(|i| i.as_table()) {
        // Keep the comments the user put above the table.
        table
            .decor_mut()
            .set_prefix(old.decor().prefix().cloned().unwrap_or_default());
    }
    doc.insert("calibration", toml_edit::Item::Table(table));
    let new_text = doc.to_string();
    RigConfig::from_toml(&new_text, path)?;
    let tmp = path.with_extension("toml.tmp");
    std::fs::write(&tmp, &new_text).map_err(|e| write_err(format!("{}: {e}", tmp.display())))?;
    std::fs::rename(&tmp, path).map_err(|e| write_err(e.to_string()))
}
