//! The typed JSON messages of a run (focus score, positions, servo error,
//! MP-285 wire bytes, injections, events), each with a JSON Schema so that
//! Foxglove lists their fields for plots without any plugin.
//!
//! Field names carry their unit (`z_um`, `dx_px`) because a plot axis shows
//! only the name.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::topics;

/// A JSON message with a fixed schema and a default topic.
pub trait JsonMessage: Serialize + DeserializeOwned {
    /// The schema name written to the log (`microinject.FocusScore`).
    const SCHEMA_NAME: &'static str;
    /// The topic it goes to unless another is given.
    const TOPIC: &'static str;
    /// Its JSON Schema (draft 2020-12), as text.
    const JSON_SCHEMA: &'static str;
}

/// One focus measurement: the score of a frame taken at focus-drive `z_um`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FocusScore {
    /// Focus-drive position in um.
    pub z_um: f64,
    /// The focus metric's value.
    pub score: f64,
    /// Which metric (`brenner`, ...).
    pub metric: String,
    /// Which phase of the search (`coarse`, `fine`, `tip`).
    pub phase: String,
}

impl JsonMessage for FocusScore {
    const SCHEMA_NAME: &'static str = "microinject.FocusScore";
    const TOPIC: &'static str = topics::FOCUS_SCORE;
    const JSON_SCHEMA: &'static str = r#"{"title":"microinject.FocusScore","type":"object","properties":{"z_um":{"type":"number"},"score":{"type":"number"},"metric":{"type":"string"},"phase":{"type":"string"}},"required":["z_um","score","metric","phase"]}"#;
}

/// The manipulator's position in um.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Position {
    /// x in um.
    pub x_um: f64,
    /// y in um.
    pub y_um: f64,
    /// z in um.
    pub z_um: f64,
}

impl JsonMessage for Position {
    const SCHEMA_NAME: &'static str = "microinject.Position";
    const TOPIC: &'static str = topics::MANIPULATOR_POSITION;
    const JSON_SCHEMA: &'static str = r#"{"title":"microinject.Position","type":"object","properties":{"x_um":{"type":"number"},"y_um":{"type":"number"},"z_um":{"type":"number"}},"required":["x_um","y_um","z_um"]}"#;
}

/// How far the tip is from the target in the image, at one servo iteration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ServoError {
    /// Target minus tip, x, in px.
    pub dx_px: f64,
    /// Target minus tip, y, in px.
    pub dy_px: f64,
    /// The distance, in px.
    pub error_px: f64,
    /// The servo iteration, from 0.
    pub iteration: u32,
}

impl ServoError {
    /// The error from its components (the distance is computed).
    pub fn new(dx_px: f64, dy_px: f64, iteration: u32) -> Self {
        ServoError {
            dx_px,
            dy_px,
            error_px: dx_px.hypot(dy_px),
            iteration,
        }
    }
}

impl JsonMessage for ServoError {
    const SCHEMA_NAME: &'static str = "microinject.ServoError";
    const TOPIC: &'static str = topics::SERVO_ERROR;
    const JSON_SCHEMA: &'static str = r#"{"title":"microinject.ServoError","type":"object","properties":{"dx_px":{"type":"number"},"dy_px":{"type":"number"},"error_px":{"type":"number"},"iteration":{"type":"integer"}},"required":["dx_px","dy_px","error_px","iteration"]}"#;
}

/// One byte-level exchange with a device: the raw bytes as hex and a note.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Wire {
    /// Which device (`mp285`, `injector`).
    pub device: String,
    /// `tx` (sent to the device) or `rx` (received from it).
    pub direction: String,
    /// The bytes, lower-case hex, two digits each, no separators.
    pub hex: String,
    /// How many bytes.
    pub len: usize,
    /// A human reading of the bytes ("move 10.0 20.0 30.0 um").
    pub note: String,
}

impl Wire {
    /// The record of `bytes` sent to (`sent`) or received from `device`.
    pub fn new(device: &str, sent: bool, bytes: &[u8], note: &str) -> Self {
        use std::fmt::Write as _;
        let mut hex = String::with_capacity(bytes.len() * 2);
        for b in bytes {
            // ok: writing to a String cannot fail.
            let _ = write!(hex, "{b:02x}");
        }
        Wire {
            device: device.to_owned(),
            direction: if sent { "tx" } else { "rx" }.to_owned(),
            hex,
            len: bytes.len(),
            note: note.to_owned(),
        }
    }

    /// True for bytes sent to the device.
    pub fn sent(&self) -> bool {
        self.direction == "tx"
    }

    /// The raw bytes back from [`Wire::hex`]; `Err` says what is wrong with it.
    pub fn bytes(&self) -> Result<Vec<u8>, String> {
        let h = self.hex.as_bytes();
        if h.len() % 2 != 0 {
            return Err(format!("hex of odd length {}", h.len()));
        }
        let digit = |c: u8, at: usize| -> Result<u8, String> {
            (c as char)
                .to_digit(16)
                .map(|d| d as u8)
                .ok_or_else(|| format!("not a hex digit {:?} at {at}", c as char))
        };
        let out = h
            .chunks_exact(2)
            .enumerate()
            .map(|(i, p)| Ok(digit(p[0], 2 * i)? << 4 | digit(p[1], 2 * i + 1)?))
            .collect::<Result<Vec<u8>, String>>()?;
        if out.len() != self.len {
            return Err(format!("hex holds {} bytes but len says {}", out.len(), self.len));
        }
        Ok(out)
    }
}

impl JsonMessage for Wire {
    const SCHEMA_NAME: &'static str = "microinject.Wire";
    const TOPIC: &'static str = topics::MP285_WIRE;
    const JSON_SCHEMA: &'static str = r#"{"title":"microinject.Wire","type":"object","properties":{"device":{"type":"string"},"direction":{"type":"string","enum":["tx","rx"]},"hex":{"type":"string"},"len":{"type":"integer"},"note":{"type":"string"}},"required":["device","direction","hex","len","note"]}"#;
}

/// One injection pulse into one embryo.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Injection {
    /// Which embryo of the run, from 0.
    pub embryo: u32,
    /// Pulse pressure in kPa.
    pub pressure_kpa: f64,
    /// Pulse length in ms.
    pub duration_ms: f64,
    /// Whether the injector reported the pulse as done.
    pub ok: bool,
}

impl JsonMessage for Injection {
    const SCHEMA_NAME: &'static str = "microinject.Injection";
    const TOPIC: &'static str = topics::INJECTOR;
    const JSON_SCHEMA: &'static str = r#"{"title":"microinject.Injection","type":"object","properties":{"embryo":{"type":"integer"},"pressure_kpa":{"type":"number"},"duration_ms":{"type":"number"},"ok":{"type":"boolean"}},"required":["embryo","pressure_kpa","duration_ms","ok"]}"#;
}

/// A state change or outcome of the sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// What happened, in snake case (`autofocus_done`, `embryo_skipped`).
    pub kind: String,
    /// Which embryo, when it concerns one.
    pub embryo: Option<u32>,
    /// The sequence state it happened in (`autofocus`, `servo`).
    pub state: String,
    /// Free text for a person.
    pub detail: String,
}

impl JsonMessage for Event {
    const SCHEMA_NAME: &'static str = "microinject.Event";
    const TOPIC: &'static str = topics::EVENTS;
    const JSON_SCHEMA: &'static str = r#"{"title":"microinject.Event","type":"object","properties":{"kind":{"type":"string"},"embryo":{"type":["integer","null"]},"state":{"type":"string"},"detail":{"type":"string"}},"required":["kind","embryo","state","detail"]}"#;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn schema_is_valid_json<T: JsonMessage>() {
        let v: serde_json::Value = serde_json::from_str(T::JSON_SCHEMA).expect("schema parses");
        assert_eq!(v["title"], T::SCHEMA_NAME);
        assert_eq!(v["type"], "object");
    }

    #[test]
    fn every_schema_is_json_and_names_itself() {
        schema_is_valid_json::<FocusScore>();
        schema_is_valid_json::<Position>();
        schema_is_valid_json::<ServoError>();
        schema_is_valid_json::<Wire>();
        schema_is_valid_json::<Injection>();
        schema_is_valid_json::<Event>();
    }

    #[test]
    fn schema_properties_match_serialized_fields() {
        let w = Wire::new("mp285", true, b"c\r", "status");
        let v = serde_json::to_value(&w).expect("serializes");
        let s: serde_json::Value = serde_json::from_str(Wire::JSON_SCHEMA).expect("parses");
        let fields: Vec<_> = v.as_object().expect("object").keys().cloned().collect();
        let props: Vec<_> = s["properties"]
            .as_object()
            .expect("object")
            .keys()
            .cloned()
            .collect();
        let (mut a, mut b) = (fields, props);
        a.sort();
        b.sort();
        assert_eq!(a, b);
    }

    #[test]
    fn wire_hex_round_trips_and_rejects_garbage() {
        let w = Wire::new("mp285", false, &[0x00, 0x0d, 0xff, 0x7a], "");
        assert_eq!(w.hex, "000dff7a");
        assert!(!w.sent());
        assert_eq!(w.bytes().expect("valid"), vec![0x00, 0x0d, 0xff, 0x7a]);
        let bad = Wire {
            hex: "0g".into(),
            len: 1,
            ..w.clone()
        };
        assert!(bad
            .bytes()
            .expect_err("must fail")
            .contains("not a hex digit 'g' at 1"));
        let odd = Wire {
            hex: "abc".into(),
            ..w.clone()
        };
        assert!(odd.bytes().is_err());
        let short = Wire { len: 9, ..w };
        assert!(short.bytes().is_err());
    }

    #[test]
    fn servo_error_computes_distance() {
        assert_eq!(ServoError::new(3.0, -4.0, 2).error_px, 5.0);
    }
}
