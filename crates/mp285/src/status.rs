//! The 32-byte status block returned by `s`, as named fields.
//!
//! Layout (little-endian, byte offsets): 0 FLAGS, 1-3 UDIRX/Y/Z, 4 ROE_VARI,
//! 6 UOFFSET, 8 URANGE, 10 PULSE, 12 USPEED, 14 INDEVICE (u8), 15 FLAGS_2 (u8),
//! 16 JUMPSPD, 18 HIGHSPD, 20 DEAD, 22 WATCH_DOG, 24 STEP_DIV, 26 STEP_MUL,
//! 28 XSPEED, 30 VERSION.

/// Length of the status block without its CR.
pub const STATUS_LEN: usize = 32;

/// The controller's status block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status {
    /// FLAGS: bit 5 relative (1) / absolute (0) mode, bit 6 continuous / pulse.
    pub flags: u8,
    /// UDIRX: direction of the x axis.
    pub udirx: u8,
    /// UDIRY: direction of the y axis.
    pub udiry: u8,
    /// UDIRZ: direction of the z axis.
    pub udirz: u8,
    /// ROE_VARI: hand-wheel (ROE) sensitivity.
    pub roe_vari: u16,
    /// UOFFSET.
    pub uoffset: u16,
    /// URANGE.
    pub urange: u16,
    /// PULSE.
    pub pulse: u16,
    /// USPEED.
    pub uspeed: u16,
    /// INDEVICE: the input device (ROE type).
    pub indevice: u8,
    /// FLAGS_2: bit 2 step mode 50 (fine).
    pub flags_2: u8,
    /// JUMPSPD.
    pub jumpspd: u16,
    /// HIGHSPD.
    pub highspd: u16,
    /// DEAD: dead zone.
    pub dead: u16,
    /// WATCH_DOG.
    pub watch_dog: u16,
    /// STEP_DIV: microsteps per micrometre (25 on known units).
    pub step_div: u16,
    /// STEP_MUL.
    pub step_mul: u16,
    /// XSPEED: the velocity word last set with `V` (bit 15 fine resolution).
    pub xspeed: u16,
    /// VERSION: firmware version times 100 (340 is v3.40).
    pub version: u16,
}

impl Status {
    /// FLAGS bit for relative mode.
    pub const FLAG_RELATIVE: u8 = 1 << 5;

    /// Parses the 32-byte block; `None` if `b` is not exactly 32 bytes.
    pub fn parse(b: &[u8]) -> Option<Status> {
        if b.len() != STATUS_LEN {
            return None;
        }
        let w = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        Some(Status {
            flags: b[0],
            udirx: b[1],
            udiry: b[2],
            udirz: b[3],
            roe_vari: w(4),
            uoffset: w(6),
            urange: w(8),
            pulse: w(10),
            uspeed: w(12),
            indevice: b[14],
            flags_2: b[15],
            jumpspd: w(16),
            highspd: w(18),
            dead: w(20),
            watch_dog: w(22),
            step_div: w(24),
            step_mul: w(26),
            xspeed: w(28),
            version: w(30),
        })
    }

    /// The 32-byte block (inverse of [`Status::parse`]).
    pub fn to_bytes(&self) -> [u8; STATUS_LEN] {
        let mut b = [0u8; STATUS_LEN];
        b[0] = self.flags;
        b[1] = self.udirx;
        b[2] = self.udiry;
        b[3] = self.udirz;
        let words = [
            (4, self.roe_vari),
            (6, self.uoffset),
            (8, self.urange),
            (10, self.pulse),
            (12, self.uspeed),
            (16, self.jumpspd),
            (18, self.highspd),
            (20, self.dead),
            (22, self.watch_dog),
            (24, self.step_div),
            (26, self.step_mul),
            (28, self.xspeed),
            (30, self.version),
        ];
        for (i, v) in words {
            b[i..i + 2].copy_from_slice(&v.to_le_bytes());
        }
        b[14] = self.indevice;
        b[15] = self.flags_2;
        b
    }

    /// True when the controller is in relative mode.
    pub fn is_relative(&self) -> bool {
        self.flags & Self::FLAG_RELATIVE != 0
    }

    /// The firmware version as text ("3.40").
    pub fn version_string(&self) -> String {
        format!("{}.{:02}", self.version / 100, self.version % 100)
    }

    /// The status block of the one real unit on record: STEP_DIV 25,
    /// STEP_MUL 4, XSPEED 200, VERSION 340, absolute mode.
    pub fn typical() -> Status {
        Status {
            flags: 0,
            udirx: 0,
            udiry: 0,
            udirz: 0,
            roe_vari: 1,
            uoffset: 0,
            urange: 0,
            pulse: 1,
            uspeed: 200,
            indevice: 0,
            flags_2: 0,
            jumpspd: 1000,
            highspd: 3000,
            dead: 0,
            watch_dog: 0,
            step_div: 25,
            step_mul: 4,
            xspeed: 200,
            version: 340,
        }
    }
}
