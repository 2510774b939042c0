//! The typed JSON messages of a run (its configuration, focus score,
//! positions, servo error, detections, MP-285 wire bytes, injections,
//! events), each with a JSON Schema so that Foxglove lists their fields for
//! plots without any plugin.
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
    /// Which embryo of the run, from 1 (as on `/events` and in the table).
    pub embryo: u32,
    /// Pulse pressure in kPa.
    pub pressure_kpa: f64,
    /// Pulse length in ms.
    pub duration_ms: f64,
    /// Whether the injector reported the pulse as done.
    pub ok: bool,
    /// Whether the tip was seen at the target in the frame before the
    /// pulse; only then does the injection count.
    pub tip_seen: bool,
    /// Where the tip was seen then, px (`null`: not seen).
    pub tip_px: Option<[f64; 2]>,
    /// What was aimed at: `yolk`, `cell` or `center`.
    pub target: String,
}

impl JsonMessage for Injection {
    const SCHEMA_NAME: &'static str = "microinject.Injection";
    const TOPIC: &'static str = topics::INJECTOR;
    const JSON_SCHEMA: &'static str = r#"{"title":"microinject.Injection","type":"object","properties":{"embryo":{"type":"integer"},"pressure_kpa":{"type":"number"},"duration_ms":{"type":"number"},"ok":{"type":"boolean"},"tip_seen":{"type":"boolean"},"tip_px":{"type":["array","null"],"items":{"type":"number"}},"target":{"type":"string"}},"required":["embryo","pressure_kpa","duration_ms","ok","tip_seen","tip_px","target"]}"#;
}

/// A state change or outcome of the sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// What happened, in snake case (`state`, `row`, `calibration`).
    pub kind: String,
    /// Which embryo, from 1, when it concerns one.
    pub embryo: Option<u32>,
    /// The sequence state it happened in (`autofocus`, `servo`).
    pub state: String,
    /// What a viewer or a script reads about it: a JSON object whose fields
    /// depend on `kind` (a result row's columns, a calibration's numbers),
    /// `{}` when there is nothing more to say.
    pub detail: serde_json::Value,
}

impl Event {
    /// An event with no detail (`{}`).
    pub fn new(kind: &str, embryo: Option<u32>, state: &str) -> Self {
        Event {
            kind: kind.to_owned(),
            embryo,
            state: state.to_owned(),
            detail: serde_json::Value::Object(serde_json::Map::new()),
        }
    }
}

impl JsonMessage for Event {
    const SCHEMA_NAME: &'static str = "microinject.Event";
    const TOPIC: &'static str = topics::EVENTS;
    const JSON_SCHEMA: &'static str = r#"{"title":"microinject.Event","type":"object","properties":{"kind":{"type":"string"},"embryo":{"type":["integer","null"]},"state":{"type":"string"},"detail":{"type":"object"}},"required":["kind","embryo","state","detail"]}"#;
}

/// One embryo found in a frame, with the numbers `replay` recomputes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Centre (x, y) in px (origin at the centre of the top-left pixel).
    pub center_px: [f64; 2],
    /// Full axis lengths (major, minor) of the membrane ellipse, px.
    pub axes_px: [f64; 2],
    /// Angle of the major axis from +x towards +y, degrees.
    pub angle_deg: f64,
    /// The adaptive-threshold block size that found it, px.
    pub block: u64,
    /// The threshold offset that found it, grey levels.
    pub param1: f64,
    /// The detector's confidence, 0..1.
    pub confidence: f64,
    /// True for an opaque (dead) embryo.
    pub dead: bool,
    /// The yolk's ellipse inside the chorion (`null`: not found, as in a dead embryo).
    #[serde(default)]
    pub yolk: Option<Region>,
    /// The cell cap (blastodisc) at the animal pole (`null`: not found).
    #[serde(default)]
    pub cell: Option<Region>,
}

/// An ellipse inside an embryo (its yolk or its cell cap), px.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Region {
    /// Centre (x, y) px.
    pub center_px: [f64; 2],
    /// Full axis lengths (major, minor), px.
    pub axes_px: [f64; 2],
    /// Angle of the major axis from +x towards +y, degrees.
    pub angle_deg: f64,
}

/// The embryos detected in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detections {
    /// The frame: the MCAP sequence of its `/camera/image` message.
    pub frame_seq: u64,
    /// What was found, in the detector's order.
    pub embryos: Vec<Detection>,
}

impl JsonMessage for Detections {
    const SCHEMA_NAME: &'static str = "microinject.Detections";
    const TOPIC: &'static str = topics::VISION_DETECTIONS;
    const JSON_SCHEMA: &'static str = r#"{"title":"microinject.Detections","type":"object","properties":{"frame_seq":{"type":"integer"},"embryos":{"type":"array","items":{"type":"object","properties":{"center_px":{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2},"axes_px":{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2},"angle_deg":{"type":"number"},"block":{"type":"integer"},"param1":{"type":"number"},"confidence":{"type":"number"},"dead":{"type":"boolean"},"yolk":{"type":["object","null"],"properties":{"center_px":{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2},"axes_px":{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2},"angle_deg":{"type":"number"}},"required":["center_px","axes_px","angle_deg"]},"cell":{"type":["object","null"],"properties":{"center_px":{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2},"axes_px":{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2},"angle_deg":{"type":"number"}},"required":["center_px","axes_px","angle_deg"]}},"required":["center_px","axes_px","angle_deg","block","param1","confidence","dead","yolk","cell"]}}},"required":["frame_seq","embryos"]}"#;
}

/// The simulated dish a run was made on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimDish {
    /// The dish's seed.
    pub seed: u64,
    /// Embryos in the dish.
    pub embryos: u64,
    /// The manipulator envelope a rig file set, (min, max) um per axis in
    /// controller coordinates (absent: the driver's default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub envelope_um: Option<[[f64; 2]; 3]>,
    /// The simulated pipette's elevation above the dish, degrees (absent in
    /// logs written before it was logged: the simulator's default then).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pipette_elevation_deg: Option<f64>,
}

/// The pipette-tip template a run matched.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TipTemplateInfo {
    /// SHA-256 of the template (width and height as u32 LE, the tip offset
    /// as two u32 LE, then the mono8 pixels row by row), lower-case hex.
    pub sha256: String,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Where the tip is in the template (column, row), px.
    pub offset_px: [u32; 2],
    /// Where it came from: `sim` (rendered) or the template file's path.
    pub source: String,
}

/// Everything a run was made with: the first message of every log, so
/// that `replay` can use the run's own settings.
///
/// `job` and `optics` are the binary's settings serialised as they are, so
/// a setting added there is logged with no change here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    /// The version of microinject that wrote the log.
    pub version: String,
    /// The command that wrote it: `run` (one job, which `replay` can run
    /// again) or `serve` (the console's operator actions).
    pub command: String,
    /// `sim` or `real`.
    pub rig: String,
    /// The simulated dish, for a simulated rig.
    pub sim: Option<SimDish>,
    /// The rig file, if one was given.
    pub config_file: Option<String>,
    /// Log time of the rig clock's zero, ns since the Unix epoch (a fixed
    /// date for simulated runs, so their logs stay byte-identical; the start
    /// time for real ones). Every log time is this plus the rig clock.
    pub epoch_ns: u64,
    /// The microscope's optics.
    pub optics: serde_json::Value,
    /// The job's settings: pixel size, detection, autofocus, servo, target.
    pub job: serde_json::Value,
    /// The tip template.
    pub tip_template: TipTemplateInfo,
}

impl JsonMessage for RunConfig {
    const SCHEMA_NAME: &'static str = "microinject.RunConfig";
    const TOPIC: &'static str = topics::RUN_CONFIG;
    const JSON_SCHEMA: &'static str = r#"{"title":"microinject.RunConfig","type":"object","properties":{"version":{"type":"string"},"command":{"type":"string"},"rig":{"type":"string","enum":["sim","real"]},"sim":{"type":["object","null"],"properties":{"seed":{"type":"integer"},"embryos":{"type":"integer"},"envelope_um":{"type":"array","items":{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2},"minItems":3,"maxItems":3}},"required":["seed","embryos"]},"config_file":{"type":["string","null"]},"epoch_ns":{"type":"integer"},"optics":{"type":"object"},"job":{"type":"object"},"tip_template":{"type":"object","properties":{"sha256":{"type":"string"},"width":{"type":"integer"},"height":{"type":"integer"},"offset_px":{"type":"array","items":{"type":"integer"},"minItems":2,"maxItems":2},"source":{"type":"string"}},"required":["sha256","width","height","offset_px","source"]}},"required":["version","command","rig","sim","config_file","epoch_ns","optics","job","tip_template"]}"#;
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
        schema_is_valid_json::<Detections>();
        schema_is_valid_json::<RunConfig>();
    }

    /// The schema's properties (and their required list) name exactly the serialised fields.
    fn fields_match<T: JsonMessage>(msg: &T) {
        let v = serde_json::to_value(msg).expect("serializes");
        let s: serde_json::Value = serde_json::from_str(T::JSON_SCHEMA).expect("parses");
        let mut fields: Vec<_> = v.as_object().expect("object").keys().cloned().collect();
        let mut props: Vec<_> = s["properties"]
            .as_object()
            .expect("object")
            .keys()
            .cloned()
            .collect();
        let mut required: Vec<_> = s["required"]
            .as_array()
            .expect("required")
            .iter()
            .map(|r| r.as_str().expect("name").to_owned())
            .collect();
        fields.sort();
        props.sort();
        required.sort();
        assert_eq!(fields, props, "{}", T::SCHEMA_NAME);
        assert_eq!(fields, required, "{}", T::SCHEMA_NAME);
    }

    /// The keys of a JSON object, sorted.
    fn keys(v: &serde_json::Value) -> Vec<String> {
        let mut k: Vec<String> = v.as_object().expect("an object").keys().cloned().collect();
        k.sort();
        k
    }

    #[test]
    fn schema_properties_match_serialized_fields() {
        fields_match(&Wire::new("mp285", true, b"c\r", "status"));
        fields_match(&Event::new("state", Some(1), "inject"));
        fields_match(&ServoError::new(1.0, 2.0, 3));
        let d = Detection {
            center_px: [1.0, 2.0],
            axes_px: [3.0, 4.0],
            angle_deg: 5.0,
            block: 7,
            param1: 5.0,
            confidence: 0.9,
            dead: false,
            yolk: Some(Region {
                center_px: [1.0, 2.5],
                axes_px: [2.0, 1.5],
                angle_deg: 10.0,
            }),
            cell: None,
        };
        fields_match(&Detections {
            frame_seq: 3,
            embryos: vec![d.clone()],
        });
        let item: serde_json::Value = serde_json::from_str(Detections::JSON_SCHEMA).expect("parses");
        let item_schema = &item["properties"]["embryos"]["items"];
        let d_value = serde_json::to_value(&d).expect("serializes");
        assert_eq!(keys(&item_schema["properties"]), keys(&d_value));
        // The yolk's and the cell's schema name exactly a region's fields, and allow null.
        for key in ["yolk", "cell"] {
            let r = &item_schema["properties"][key];
            assert_eq!(keys(&r["properties"]), keys(&d_value["yolk"]), "{key}");
            assert_eq!(r["type"], serde_json::json!(["object", "null"]), "{key}");
        }
        let back: Detection =
            serde_json::from_value(serde_json::to_value(&d).expect("serializes")).expect("reads back");
        assert_eq!(back, d);
        fields_match(&RunConfig {
            version: "0".into(),
            command: "run".into(),
            rig: "sim".into(),
            sim: Some(SimDish {
                seed: 1,
                embryos: 2,
                envelope_um: None,
                pipette_elevation_deg: Some(30.0),
            }),
            config_file: None,
            epoch_ns: 0,
            optics: serde_json::json!({}),
            job: serde_json::json!({}),
            tip_template: TipTemplateInfo {
                sha256: String::new(),
                width: 1,
                height: 1,
                offset_px: [0, 0],
                source: "sim".into(),
            },
        });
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
