//! The real serial port: 9600 8N1, no flow control, a short read timeout
//! (the driver's polling slice), then the driver's opening sequence.

use std::time::Duration;

use clock::SystemClock;
use serialport::{ClearBuffer, DataBits, FlowControl, Parity, SerialPort, StopBits};

use crate::driver::{Config, Driver};
use crate::error::Error;

/// The port's read timeout: how often the driver looks at the e-stop flag.
pub const READ_SLICE: Duration = Duration::from_millis(10);

/// A driver on a real serial port.
pub type SerialDriver = Driver<Box<dyn SerialPort>, SystemClock>;

/// Opens `path` at `baud` (9600 for the MP-285) and runs the opening sequence:
/// wait, flush, read status, set absolute mode.
pub fn open(path: &str, baud: u32, cfg: Config) -> Result<SerialDriver, Error> {
    let port = serialport::new(path, baud)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::One)
        .flow_control(FlowControl::None)
        .timeout(READ_SLICE)
        .open()
        .map_err(|source| Error::Open {
            port: path.to_string(),
            source,
        })?;
    let clock = SystemClock::new();
    // Bytes from before we opened (a half-finished reply, line noise) go first;
    // Driver::open drains again after its settling wait.
    port.clear(ClearBuffer::All).map_err(|source| Error::Open {
        port: path.to_string(),
        source,
    })?;
    Driver::open(port, clock, cfg)
}
